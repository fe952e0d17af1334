//! Modelling only what the motion needs: bones that never move relative to their parent
//! are merged away, so a static capture ends as one root and a rigid body as one joint.
//!
//! The structural merges (`merges_at`) keep the RigGS pivot convention exact: a leaf joint
//! is removed (its elements go to the parent bone, or to a sibling bone, which shares its
//! pivot); an only child absorbs its parent bone
//! (the parent joint goes, the bone now pivots at the grandparent); a root with a single
//! child hands the root role to that child. Which merges to make is decided by the caller
//! from the fitting error (`rig_motion` merges greedily while the RMSE stays within a
//! tolerance of the unmerged fit, refining the pivots when a short refit alone misses it),
//! so bones that move with their parent plus fitting noise merge too.

use super::fit::{Bones, Weights};

/// A merge: the new skeleton, for each old bone the new bone its elements go to, and the
/// removed joint.
pub type Merge = (Bones, Vec<usize>, usize);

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
        .filter_map(|(gone, heir, reparent)| apply(b, gone, heir, reparent))
        .collect()
}

/// Removes joint `gone`, hands its elements to `heir` and reparents one bone.
fn apply(
    b: &Bones,
    gone: usize,
    heir: usize,
    reparent: Option<(usize, Option<usize>)>,
) -> Option<Merge> {
    let n = b.len();
    let mut parents = b.parents.clone();
    if let Some((c, np)) = reparent {
        parents[c] = np;
    }
    // Children of a removed leaf: none; of a removed parent: only the reparented one.
    let keep: Vec<usize> = (0..n).filter(|&k| k != gone).collect();
    let mut new_index = vec![usize::MAX; n];
    for (ni, &k) in keep.iter().enumerate() {
        new_index[k] = ni;
    }
    // A new root must come first: rotate the order if the heir became the root.
    let mut order: Vec<usize> = keep;
    if parents[heir].is_none() {
        order.retain(|&k| k != heir);
        order.insert(0, heir);
        for (ni, &k) in order.iter().enumerate() {
            new_index[k] = ni;
        }
    }
    let new_parents: Vec<Option<usize>> = order
        .iter()
        .map(|&k| parents[k].map(|p| new_index[p]))
        .collect();
    // Parents must still precede children; holds because removed joints only shorten
    // chains and a new root moves to the front.
    if new_parents
        .iter()
        .enumerate()
        .any(|(i, p)| p.is_some_and(|p| p >= i))
    {
        return None;
    }
    let joints = order.iter().map(|&k| b.joints[k]).collect();
    let mut map: Vec<usize> = (0..n).map(|k| new_index[k]).collect();
    map[gone] = new_index[heir];
    Some((
        Bones {
            parents: new_parents,
            joints,
        },
        map,
        gone,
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
