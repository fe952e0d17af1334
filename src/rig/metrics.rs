//! Skeleton comparison metrics of RigNet: chamfer distances between joint sets (J2J),
//! joints and bones (J2B), and bones (B2B).

use super::math::segment_distance;
use glam::DVec3;

/// A skeleton as points and bone segments.
pub struct Shape {
    /// Joint positions.
    pub joints: Vec<DVec3>,
    /// Bones as segments (a single point when the skeleton has one joint).
    pub bones: Vec<(DVec3, DVec3)>,
    /// Bone heads: the joints some bone turns about (roots and every joint with a child),
    /// without the tips of the leaf bones.
    pub heads: Vec<DVec3>,
}

impl Shape {
    /// Joints and parent-child segments.
    pub fn new(joints: Vec<DVec3>, parents: &[Option<usize>]) -> Shape {
        let mut bones: Vec<(DVec3, DVec3)> = parents
            .iter()
            .enumerate()
            .filter_map(|(j, p)| p.map(|p| (joints[p], joints[j])))
            .collect();
        if bones.is_empty() {
            bones = joints.iter().map(|j| (*j, *j)).collect();
        }
        let mut head = vec![false; joints.len()];
        for (j, p) in parents.iter().enumerate() {
            head[p.unwrap_or(j)] = true;
        }
        let heads = joints
            .iter()
            .zip(&head)
            .filter(|(_, h)| **h)
            .map(|(x, _)| *x)
            .collect();
        Shape {
            joints,
            bones,
            heads,
        }
    }
    /// Points spread along the bones (20 per bone, ends included).
    fn bone_samples(&self) -> Vec<DVec3> {
        self.bones
            .iter()
            .flat_map(|(a, b)| (0..20).map(move |s| a.lerp(*b, s as f64 / 19.0)))
            .collect()
    }
}

fn to_points(p: &[DVec3], q: &[DVec3]) -> f64 {
    if p.is_empty() || q.is_empty() {
        return f64::NAN;
    }
    p.iter()
        .map(|a| {
            q.iter()
                .map(|b| (*a - *b).length())
                .fold(f64::INFINITY, f64::min)
        })
        .sum::<f64>()
        / p.len() as f64
}

fn to_bones(p: &[DVec3], bones: &[(DVec3, DVec3)]) -> f64 {
    if p.is_empty() || bones.is_empty() {
        return f64::NAN;
    }
    p.iter()
        .map(|a| {
            bones
                .iter()
                .map(|(s, e)| segment_distance(*a, *s, *e))
                .fold(f64::INFINITY, f64::min)
        })
        .sum::<f64>()
        / p.len() as f64
}

/// Symmetric joint-to-joint chamfer distance.
pub fn cd_j2j(a: &Shape, b: &Shape) -> f64 {
    0.5 * (to_points(&a.joints, &b.joints) + to_points(&b.joints, &a.joints))
}

/// Symmetric joint-to-joint chamfer distance between the bone heads of `a` (a RigGS rig,
/// whose leaf bones end in tip joints) and every joint of `b` (a ground truth whose joints
/// are all heads, as in glTF skins): [`cd_j2j`] without the tips that `b` has no joint for.
pub fn cd_j2j_heads(a: &Shape, b: &Shape) -> f64 {
    0.5 * (to_points(&a.heads, &b.joints) + to_points(&b.joints, &a.heads))
}

/// Symmetric joint-to-bone chamfer distance.
pub fn cd_j2b(a: &Shape, b: &Shape) -> f64 {
    0.5 * (to_bones(&a.joints, &b.bones) + to_bones(&b.joints, &a.bones))
}

/// Symmetric bone-to-bone chamfer distance (bones sampled densely, measured to segments).
pub fn cd_b2b(a: &Shape, b: &Shape) -> f64 {
    0.5 * (to_bones(&a.bone_samples(), &b.bones) + to_bones(&b.bone_samples(), &a.bones))
}

/// Mean distance of points to the nearest bone of a skeleton.
pub fn mean_distance_to_bones(points: &[DVec3], s: &Shape) -> f64 {
    to_bones(points, &s.bones)
}

/// Leaf joints reached: the share of (leaf, frame) pairs whose ground-truth leaf joint (a
/// joint without children) has a rig joint within `radius`, and the largest over the leaves
/// of a leaf's mean distance to its nearest rig joint. `rig[f]` and `truth[f]` are the joints
/// of frame f. None without leaves or frames.
pub fn leaf_reach(
    rig: &[Vec<DVec3>],
    truth: &[Vec<DVec3>],
    truth_parents: &[Option<usize>],
    radius: f64,
) -> Option<(f64, f64)> {
    let leaves: Vec<usize> = (0..truth_parents.len())
        .filter(|&j| !truth_parents.contains(&Some(j)))
        .collect();
    let frames = rig.len().min(truth.len());
    if leaves.is_empty() || frames == 0 {
        return None;
    }
    let (mut hits, mut worst) = (0usize, 0.0f64);
    for &l in &leaves {
        let mut sum = 0.0;
        for f in 0..frames {
            let d = rig[f]
                .iter()
                .map(|r| r.distance(truth[f][l]))
                .fold(f64::INFINITY, f64::min);
            if d <= radius {
                hits += 1;
            }
            sum += d;
        }
        worst = worst.max(sum / frames as f64);
    }
    Some((hits as f64 / (leaves.len() * frames) as f64, worst))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leaves_are_reached_when_a_rig_joint_is_near_them() {
        // A chain 0 -> 1 -> 2 with two leaves below 1; the rig reaches one of them.
        let parents = [None, Some(0), Some(1), Some(1)];
        let truth = vec![
            vec![
                DVec3::ZERO,
                DVec3::Y,
                DVec3::new(1.0, 1.0, 0.0),
                DVec3::new(-1.0, 1.0, 0.0)
            ];
            2
        ];
        let rig = vec![vec![DVec3::ZERO, DVec3::new(1.0, 1.05, 0.0)]; 2];
        let (recall, worst) = leaf_reach(&rig, &truth, &parents, 0.1).unwrap();
        assert!((recall - 0.5).abs() < 1e-12, "{recall}");
        // The missed leaf (-1, 1, 0) is sqrt(2) from the origin.
        assert!((worst - 2f64.sqrt()).abs() < 1e-9, "{worst}");
        assert!(leaf_reach(&[], &truth, &parents, 0.1).is_none());
    }

    #[test]
    fn identical_skeletons_have_zero_distance_and_offsets_measure() {
        let j = vec![DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0)];
        let p = [None, Some(0), Some(1)];
        let a = Shape::new(j.clone(), &p);
        assert!(cd_j2j(&a, &a) < 1e-12 && cd_j2b(&a, &a) < 1e-12 && cd_b2b(&a, &a) < 1e-12);
        let b = Shape::new(j.iter().map(|x| *x + DVec3::Z * 0.5).collect(), &p);
        assert!((cd_j2j(&a, &b) - 0.5).abs() < 1e-12);
        assert!((cd_b2b(&a, &b) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn heads_leave_out_the_tips_of_leaf_bones() {
        // A root with two children, one of which has a child: the tips are joints 2 and 3.
        let j = vec![DVec3::ZERO, DVec3::X, DVec3::new(2.0, 0.0, 0.0), DVec3::Y];
        let a = Shape::new(j.clone(), &[None, Some(0), Some(1), Some(0)]);
        assert_eq!(a.heads, vec![DVec3::ZERO, DVec3::X]);
        // Against the heads alone the tips cost nothing; every joint counts them.
        let g = Shape::new(j[..2].to_vec(), &[None, Some(0)]);
        assert!(cd_j2j_heads(&a, &g) < 1e-12);
        assert!((cd_j2j(&a, &g) - 0.25).abs() < 1e-12);
        // A single joint is its own head.
        let one = Shape::new(vec![DVec3::Z], &[None]);
        assert_eq!(one.heads, vec![DVec3::Z]);
    }
}
