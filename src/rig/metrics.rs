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
        Shape { joints, bones }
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
