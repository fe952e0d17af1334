//! Tip joints past the ends of the leaf bones. A bone turns about its parent joint and ends at
//! its own, and from video a leaf bone ends where the limb's last control node was, often short
//! of the hand or the toes its Gaussians show (the exporter's end joint sits at that same
//! point). The tip is where the bone's own elements end: the mean rest position of the
//! farthest tenth of the elements it moves most, measured from the leaf joint. Tips carry no
//! weights and do not turn, so the skinning and the fit are unchanged.

use super::fit::{Bones, Pose, Weights};
use glam::{DQuat, DVec3};

/// A leaf's elements below this count give no tip (too few to say where the part ends).
const MIN_ELEMENTS: usize = 8;
/// The share of a leaf's elements, farthest from its pivot, whose mean is the tip.
const FAR_SHARE: f64 = 0.1;

/// The tip of every leaf bone whose elements end at least `min_len` past its pivot:
/// (leaf joint, tip rest position).
pub fn leaf_tips(bones: &Bones, w: &Weights, rest: &[DVec3], min_len: f64) -> Vec<(usize, DVec3)> {
    let n = bones.len();
    let mut has_child = vec![false; n];
    for p in bones.parents.iter().flatten() {
        has_child[*p] = true;
    }
    // The elements each bone moves most.
    let mut own: Vec<Vec<f64>> = vec![Vec::new(); n];
    let mut own_pts: Vec<Vec<DVec3>> = vec![Vec::new(); n];
    for (i, p) in rest.iter().enumerate() {
        let slots = i * w.k..(i + 1) * w.k;
        let Some(s) = slots.max_by(|&a, &b| w.w[a].total_cmp(&w.w[b])) else {
            continue;
        };
        let b = w.bone[s] as usize;
        if b < n && w.w[s] > 0.0 && !has_child[b] && bones.parents[b].is_some() {
            own[b].push(p.distance(bones.joints[b]));
            own_pts[b].push(*p);
        }
    }
    let mut tips = Vec::new();
    for b in 0..n {
        let d = &own[b];
        if d.len() < MIN_ELEMENTS {
            continue;
        }
        let mut order: Vec<usize> = (0..d.len()).collect();
        order.sort_by(|&x, &y| d[y].total_cmp(&d[x]));
        let far = ((d.len() as f64 * FAR_SHARE).ceil() as usize).max(1);
        let tip = order[..far].iter().map(|&i| own_pts[b][i]).sum::<DVec3>() / far as f64;
        if tip.distance(bones.joints[b]) >= min_len {
            tips.push((b, tip));
        }
    }
    tips
}

/// Adds `tips` as child joints that neither turn nor slide, in every pose.
pub fn add_tips(bones: &mut Bones, poses: &mut [Pose], tips: &[(usize, DVec3)]) {
    for &(leaf, at) in tips {
        bones.parents.push(Some(leaf));
        bones.joints.push(at);
        bones.sliding.push(false);
        for p in poses.iter_mut() {
            p.local.push(DQuat::IDENTITY);
            p.slide.push(DVec3::ZERO);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::fit::globals;

    /// A root bone at the origin with a leaf pivot at (1, 0, 0) whose elements run on to x = 2.
    fn arm() -> (Bones, Weights, Vec<DVec3>) {
        let bones = Bones::new(vec![None, Some(0)], vec![DVec3::ZERO, DVec3::X]);
        let rest: Vec<DVec3> = (0..=40)
            .map(|i| DVec3::new(i as f64 * 0.05, 0.0, 0.0))
            .collect();
        let w = Weights {
            k: 1,
            bone: rest.iter().map(|p| u32::from(p.x > 1.0)).collect(),
            w: vec![1.0; rest.len()],
        };
        (bones, w, rest)
    }

    #[test]
    fn the_tip_lies_where_the_leaf_s_elements_end() {
        let (bones, w, rest) = arm();
        let tips = leaf_tips(&bones, &w, &rest, 0.1);
        assert_eq!(tips.len(), 1);
        let (leaf, at) = tips[0];
        assert_eq!(leaf, 1);
        // The farthest tenth of x in (1, 2] (20 elements: 2 of them) averages 1.975.
        assert!((at - DVec3::new(1.975, 0.0, 0.0)).length() < 1e-9, "{at}");
        // A tip closer than the minimum length, or with too few elements, is not added.
        assert!(leaf_tips(&bones, &w, &rest, 1.5).is_empty());
        let few: Vec<DVec3> = rest.iter().copied().filter(|p| p.x < 1.3).collect();
        let wf = Weights {
            k: 1,
            bone: few.iter().map(|p| u32::from(p.x > 1.0)).collect(),
            w: vec![1.0; few.len()],
        };
        assert!(leaf_tips(&bones, &wf, &few, 0.0).is_empty());
    }

    #[test]
    fn tips_follow_their_leaf_and_change_no_skinning() {
        let (mut bones, w, rest) = arm();
        let turn = Pose {
            local: vec![DQuat::IDENTITY, DQuat::from_rotation_z(0.7)],
            tau: DVec3::new(0.0, 0.5, 0.0),
            slide: vec![DVec3::ZERO; 2],
        };
        let mut poses = vec![turn.clone()];
        let g0 = globals(&bones, &turn);
        let before: Vec<DVec3> = (0..rest.len()).map(|i| w.skin(i, rest[i], &g0)).collect();
        let tips = leaf_tips(&bones, &w, &rest, 0.1);
        add_tips(&mut bones, &mut poses, &tips);
        assert_eq!(
            (bones.len(), poses[0].local.len(), poses[0].slide.len()),
            (3, 3, 3)
        );
        let g = globals(&bones, &poses[0]);
        for (i, p) in rest.iter().enumerate() {
            assert!((w.skin(i, *p, &g) - before[i]).length() < 1e-12);
        }
        // The tip moves rigidly with its leaf: it stays at the same distance from the pivot.
        let pivot = g[1].apply(bones.joints[1]);
        let tip = g[2].apply(bones.joints[2]);
        assert!((pivot.distance(tip) - bones.joints[1].distance(bones.joints[2])).abs() < 1e-12);
    }
}
