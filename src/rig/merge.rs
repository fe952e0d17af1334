//! Modelling only what the motion needs: bones that never move relative to their parent
//! are merged away, so a static capture ends as one root and a rigid body as one joint.
//!
//! The structural merges (`merges_at`) keep the RigGS pivot convention exact: a leaf joint
//! is removed (its elements go to the parent bone, or to a sibling bone, which shares its
//! pivot); an only child absorbs its parent bone
//! (the parent joint goes, the bone now pivots at the grandparent); a root with a single
//! child hands the root role to that child. One move goes beyond single bones
//! (`reattach`): a part hung below a chain of nearly empty bones moves to another bone and
//! the chain goes. Which merges to make is decided by the caller
//! from the fitting error (`rig_motion` merges greedily while the RMSE stays within a
//! tolerance of the unmerged fit, refining the pivots when a short refit alone misses it),
//! so bones that move with their parent plus fitting noise merge too.

use super::fit::{Bones, Weights};

/// A merge: the new skeleton, for each old bone the new bone its elements go to, and the
/// removed joints.
pub type Merge = (Bones, Vec<usize>, Vec<usize>);

/// The merges that bone `j` allows, whatever its motion: a leaf joins its parent or a
/// sibling (a bone with the same pivot), an only child absorbs its (non-root) parent, a
/// root with one child hands the root role to it. Empty when the structure allows none.
pub fn merges_at(b: &Bones, j: usize) -> Vec<Merge> {
    let n = b.len();
    if n <= 1 || j >= n {
        return Vec::new();
    }
    let children = b.children();
    // (joint removed, bone its elements go to, reparent)
    let plans: Vec<(usize, usize, Option<(usize, Option<usize>)>)> = match b.parents[j] {
        Some(p) if children[j].is_empty() => std::iter::once(p)
            .chain(children[p].iter().copied().filter(|&s| s != j))
            .map(|heir| (j, heir, None))
            .collect(),
        Some(p) if b.parents[p].is_some() && children[p].len() == 1 => {
            vec![(p, j, Some((j, b.parents[p])))]
        }
        Some(_) => Vec::new(),
        None if children[j].len() == 1 => {
            let c = children[j][0];
            vec![(j, c, Some((c, None)))]
        }
        None => Vec::new(),
    };
    plans
        .into_iter()
        .filter_map(|(gone, heir, reparent)| apply(b, &[gone], heir, reparent))
        .collect()
}

/// Bone `j` moved from its parent to `target` (any bone outside j's subtree), with the
/// bones on the old path above it that `weak` marks and that carry no other child removed
/// (their elements go to the first bone kept above them). Such a chain of nearly empty bones
/// holds a part on the wrong branch (a torso hung from an arm through bones that undo the
/// arm's swing); the part belongs where it turns. `None` when no bone would go or `target`
/// lies below `j`.
pub fn reattach(b: &Bones, j: usize, target: usize, weak: &[bool]) -> Option<Merge> {
    let mut up = Some(target);
    while let Some(x) = up {
        if x == j {
            return None;
        }
        up = b.parents[x];
    }
    let children = b.children();
    let mut gone = Vec::new();
    let mut c = b.parents.get(j).copied().flatten()?;
    while c != target && weak[c] && children[c].len() == 1 {
        gone.push(c);
        c = b.parents[c]?;
    }
    if gone.is_empty() {
        return None;
    }
    apply(b, &gone, c, Some((j, Some(target))))
}

/// [`reattach`] with bone `j` sliding against `target`: a part hung below nearly empty
/// bones that emulate a prismatic joint (each turning a little so that together they
/// translate) becomes one sliding bone.
pub fn reattach_sliding(b: &Bones, j: usize, target: usize, weak: &[bool]) -> Option<Merge> {
    let (mut nb, map, gone) = reattach(b, j, target, weak)?;
    nb.sliding[map[j]] = true;
    Some((nb, map, gone))
}

/// Leaf `j` folded into `target` (a bone on another branch that moves with it), with the
/// bones above j that `weak` marks and that carry no other child: a part split over two
/// branches of nearly empty bones becomes one bone again. `None` unless j is a leaf below a
/// weak bone and `target` is neither j nor on that chain.
pub fn fold(b: &Bones, j: usize, target: usize, weak: &[bool]) -> Option<Merge> {
    let children = b.children();
    if j == target || !children.get(j)?.is_empty() {
        return None;
    }
    let mut gone = vec![j];
    let mut c = b.parents[j]?;
    while weak[c] && children[c].len() == 1 && b.parents[c].is_some() {
        gone.push(c);
        c = b.parents[c]?;
    }
    if gone.len() == 1 || gone.contains(&target) {
        return None;
    }
    apply(b, &gone, target, None)
}

/// Removes the joints `gone`, hands their elements to `heir` and reparents one bone.
fn apply(
    b: &Bones,
    gone: &[usize],
    heir: usize,
    reparent: Option<(usize, Option<usize>)>,
) -> Option<Merge> {
    let n = b.len();
    let mut parents = b.parents.clone();
    if let Some((c, np)) = reparent {
        parents[c] = np;
    }
    // Parents first, otherwise the old order (a reattached bone may now hang from a bone
    // that came after it; a new root moves to the front).
    let keep: Vec<usize> = (0..n).filter(|k| !gone.contains(k)).collect();
    let mut placed = vec![false; n];
    let mut order: Vec<usize> = Vec::with_capacity(keep.len());
    while order.len() < keep.len() {
        let before = order.len();
        for &k in &keep {
            if !placed[k] && parents[k].is_none_or(|p| placed[p]) {
                placed[k] = true;
                order.push(k);
            }
        }
        if order.len() == before {
            return None; // a removed joint still had a child, or a cycle
        }
    }
    let mut new_index = vec![usize::MAX; n];
    for (ni, &k) in order.iter().enumerate() {
        new_index[k] = ni;
    }
    let new_parents: Vec<Option<usize>> = order
        .iter()
        .map(|&k| parents[k].map(|p| new_index[p]))
        .collect();
    let joints = order.iter().map(|&k| b.joints[k]).collect();
    // A bone hung in place of a removed sliding one takes over its slide.
    let slid_away = gone.iter().any(|&g| b.slides(g));
    let sliding = order
        .iter()
        .map(|&k| b.slides(k) || (slid_away && reparent.is_some_and(|(c, _)| c == k)))
        .collect();
    let mut map: Vec<usize> = (0..n).map(|k| new_index[k]).collect();
    for &g in gone {
        map[g] = new_index[heir];
    }
    Some((
        Bones {
            parents: new_parents,
            joints,
            sliding,
        },
        map,
        gone.to_vec(),
    ))
}

/// Moves weights onto merged bones (summing slots that now share a bone).
pub fn remap_weights(w: &Weights, map: &[usize]) -> Weights {
    let mut out = w.clone();
    for i in 0..w.len() {
        let mut slots: Vec<(u32, f64)> = Vec::with_capacity(w.k);
        for s in 0..w.k {
            let wv = w.w[i * w.k + s];
            if wv <= 0.0 {
                continue;
            }
            let nb = map[w.bone[i * w.k + s] as usize] as u32;
            match slots.iter_mut().find(|(b, _)| *b == nb) {
                Some(e) => e.1 += wv,
                None => slots.push((nb, wv)),
            }
        }
        for s in 0..w.k {
            let (b, wv) = slots.get(s).copied().unwrap_or((0, 0.0));
            out.bone[i * w.k + s] = b;
            out.w[i * w.k + s] = wv;
        }
    }
    out
}
