//! Modelling only what the motion needs: bones that never move relative to their parent
//! are merged away, so a static capture ends as one root and a rigid body as one joint.
//!
//! A bone is static when, over all frames, its local rotation angle times its reach (the
//! farthest of its elements from its pivot) stays under `tol`. Merges that keep the RigGS
//! pivot convention exact: a static leaf joint is removed (its elements go to the parent
//! bone); a static bone whose parent bone has it as only child absorbs the parent (the
//! parent joint goes, the bone now pivots at the grandparent); a root with a single child
//! hands the root role to that child when the child is static or the root bone carries no
//! weight (its motion is then the child's).

use super::fit::{Bones, Pose, Weights};
use glam::DVec3;

/// Per-bone maximal displacement (angle x reach) caused by its local rotation.
pub fn bone_motion(b: &Bones, rest: &[DVec3], w: &Weights, poses: &[Pose]) -> Vec<f64> {
    let mut reach = vec![0.0f64; b.len()];
    for (i, u) in rest.iter().enumerate() {
        for s in 0..w.k {
            if w.w[i * w.k + s] > 0.0 {
                let j = w.bone[i * w.k + s] as usize;
                reach[j] = reach[j].max((*u - b.pivot(j)).length());
            }
        }
    }
    // Children's pivots hang on the bone too.
    for j in 0..b.len() {
        if let Some(p) = b.parents[j] {
            reach[p] = reach[p].max((b.joints[j] - b.pivot(p)).length());
        }
    }
    (0..b.len())
        .map(|j| {
            let ang = poses
                .iter()
                .map(|p| p.local[j].angle_between(poses[0].local[j]))
                .fold(0.0f64, f64::max);
            ang * reach[j]
        })
        .collect()
}

/// Total weight per bone.
fn bone_mass(b: &Bones, w: &Weights) -> Vec<f64> {
    let mut m = vec![0.0; b.len()];
    for (bj, wv) in w.bone.iter().zip(&w.w) {
        m[*bj as usize] += wv;
    }
    m
}

/// One merge step: returns the new skeleton, for each old bone the new bone its elements
/// go to, and the removed joint; None when nothing can be merged.
pub fn merge_once(
    b: &Bones,
    rest: &[DVec3],
    w: &Weights,
    poses: &[Pose],
    tol: f64,
) -> Option<(Bones, Vec<usize>, usize)> {
    let n = b.len();
    if n <= 1 {
        return None;
    }
    let motion = bone_motion(b, rest, w, poses);
    let mass = bone_mass(b, w);
    let children = {
        let mut c = vec![Vec::new(); n];
        for (j, p) in b.parents.iter().enumerate() {
            if let Some(p) = p {
                c[*p].push(j);
            }
        }
        c
    };
    let is_static = |j: usize| motion[j] < tol;
    // Candidates in order of least motion first, so the most certain merges happen first.
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &c| motion[a].total_cmp(&motion[c]));
    for j in order {
        let mut removed = None; // (joint removed, bone its elements go to, reparent)
        match b.parents[j] {
            Some(p) => {
                if !is_static(j) {
                    continue;
                }
                if children[j].is_empty() {
                    removed = Some((j, p, None));
                } else if b.parents[p].is_some() && children[p].len() == 1 {
                    removed = Some((p, j, Some((j, b.parents[p]))));
                }
            }
            None => {
                if children[j].len() == 1 {
                    let c = children[j][0];
                    if is_static(c) || mass[j] < 1e-9 {
                        removed = Some((j, c, Some((c, None))));
                    }
                }
            }
        }
        let Some((gone, heir, reparent)) = removed else {
            continue;
        };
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
        let mut order: Vec<usize> = keep.clone();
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
            continue;
        }
        let joints = order.iter().map(|&k| b.joints[k]).collect();
        let mut map: Vec<usize> = (0..n).map(|k| new_index[k]).collect();
        map[gone] = new_index[heir];
        return Some((
            Bones {
                parents: new_parents,
                joints,
            },
            map,
            gone,
        ));
    }
    None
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
