//! Adding what the motion needs: a bone whose elements the fit cannot follow (a limb whose
//! elbow the medial skeleton missed because the rest pose holds it straight) is split in
//! two by a new joint on its segment. The split keeps every skinned position, so the fit
//! that follows starts where the unsplit one ended, and the caller keeps it only when the
//! error falls (SSDR's bone insertion, on the RigGS hierarchy).

use super::fit::{Bones, Fit, Pose};
use glam::{DQuat, DVec3};

/// Bone `j` split at fraction `t` of its segment (pivot -> joint): a new joint `m` takes
/// index `j` (the old bone and everything after it move up by one), with the old bone's
/// parent; the old bone now hangs from `m`. Elements of the old bone whose projection on
/// the segment falls before `t` go to the new upper bone. Poses carry over exactly: the
/// upper bone takes the old local rotation, the lower one starts at identity. `None` for a
/// root, a zero-length bone or `t` outside (0, 1).
pub fn split(b: &Bones, st: &Fit, j: usize, t: f64) -> Option<(Bones, Fit)> {
    let p = b.parents.get(j).copied().flatten()?;
    let (a, e) = b.segment(j);
    let d = e - a;
    let len2 = d.length_squared();
    if !(len2 > 0.0 && t > 0.0 && t < 1.0) {
        return None;
    }
    let up = |k: usize| if k >= j { k + 1 } else { k };
    let mut parents: Vec<Option<usize>> = Vec::with_capacity(b.len() + 1);
    let mut joints: Vec<DVec3> = Vec::with_capacity(b.len() + 1);
    for k in 0..b.len() {
        if k == j {
            parents.push(Some(p));
            joints.push(a + d * t);
        }
        parents.push(if k == j {
            Some(j)
        } else {
            b.parents[k].map(up)
        });
        joints.push(b.joints[k]);
    }
    // The upper half keeps the bone's slide; the new lower bone only turns.
    let mut sliding = b.sliding.clone();
    sliding.resize(b.len(), false);
    sliding.insert(j + 1, false);
    let nb = Bones {
        parents,
        joints,
        sliding,
    };
    let poses: Vec<Pose> = st
        .poses
        .iter()
        .map(|ps| {
            let mut local = ps.local.clone();
            local.insert(j + 1, DQuat::IDENTITY);
            let mut slide = ps.slide.clone();
            slide.insert(j + 1, DVec3::ZERO);
            Pose {
                local,
                tau: ps.tau,
                slide,
            }
        })
        .collect();
    let mut w = st.w.clone();
    for i in 0..w.len() {
        let before = (st.rest[i] - a).dot(d) / len2 < t;
        for s in 0..w.k {
            let slot = i * w.k + s;
            let k = w.bone[slot] as usize;
            w.bone[slot] = if k == j && before { j } else { up(k) } as u32;
        }
    }
    Some((
        nb,
        Fit {
            w,
            poses,
            rest: st.rest.clone(),
        },
    ))
}

/// Squared error per bone (elements counted on their dominant bone) and element counts.
pub fn bone_errors(errors: &[f64], st: &Fit, bones: usize) -> Vec<(f64, usize)> {
    let mut per = vec![(0.0, 0usize); bones];
    for (i, e) in errors.iter().enumerate() {
        let d = st.w.dominant(i);
        per[d].0 += e;
        per[d].1 += 1;
    }
    per
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::fit::{self, Weights};

    #[test]
    fn a_split_keeps_every_skinned_position_and_the_hierarchy_order() {
        // Root -> a -> b along x; bone 1 (root -> a) gets split halfway.
        let b = Bones::new(
            vec![None, Some(0), Some(1)],
            vec![DVec3::ZERO, DVec3::X, DVec3::X * 2.0],
        );
        let rest: Vec<DVec3> = (0..20)
            .map(|i| DVec3::new(i as f64 * 0.1, 0.05, 0.0))
            .collect();
        let w = Weights {
            k: 1,
            bone: rest.iter().map(|u| if u.x < 1.0 { 1 } else { 2 }).collect(),
            w: vec![1.0; rest.len()],
        };
        let pose = Pose::new(
            vec![
                DQuat::from_rotation_z(0.3),
                DQuat::from_rotation_z(0.7),
                DQuat::from_rotation_y(-0.4),
            ],
            DVec3::new(0.1, 0.2, 0.3),
        );
        let st = Fit {
            w,
            poses: vec![pose],
            rest: rest.clone(),
        };
        let (nb, s2) = split(&b, &st, 1, 0.5).unwrap();
        assert_eq!(nb.parents, vec![None, Some(0), Some(1), Some(2)]);
        assert!((nb.joints[1] - DVec3::X * 0.5).length() < 1e-12);
        let g0 = fit::globals(&b, &st.poses[0]);
        let g1 = fit::globals(&nb, &s2.poses[0]);
        for (i, u) in rest.iter().enumerate() {
            let x0 = st.w.skin(i, *u, &g0);
            let x1 = s2.w.skin(i, *u, &g1);
            assert!((x0 - x1).length() < 1e-12, "element {i}");
        }
        // Elements on the first half of the old bone moved to the new upper bone.
        assert_eq!(s2.w.bone[2], 1);
        assert_eq!(s2.w.bone[7], 2);
        assert_eq!(s2.w.bone[15], 3);
        assert!(
            split(&b, &st, 0, 0.5).is_none(),
            "a root has no segment to split"
        );
    }
}
