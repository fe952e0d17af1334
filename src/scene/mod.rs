//! Plain data types shared by every stage: Gaussians, tracked sequences, cameras,
//! skeletons, sparse skinning weights and animations. No I/O, no algorithms beyond
//! small helpers that keep the types consistent.

mod animation;
mod camera;
mod gaussians;
mod ground_truth;
mod sequence;
mod skeleton;
mod skinning;
pub mod up;

pub use animation::Animation;
pub use camera::Camera;
pub use gaussians::{Gaussians, Scales};
pub use ground_truth::GroundTruth;
pub use sequence::Sequence;
pub use skeleton::Skeleton;
pub use skinning::SparseWeights;

/// Errors raised when a scene value breaks its own invariants.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// A structural rule (sizes, ordering, ranges) does not hold.
    #[error("{0}")]
    Invalid(String),
}

/// Length of the diagonal of the axis-aligned box around `points` (0 for none).
pub fn bbox_diagonal(points: &[[f32; 3]]) -> f32 {
    let (lo, hi) = bbox(points);
    if points.is_empty() {
        return 0.0;
    }
    let d = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    ((d[0] as f64).powi(2) + (d[1] as f64).powi(2) + (d[2] as f64).powi(2)).sqrt() as f32
}

/// Axis-aligned bounds (min, max) of `points`; (inf, -inf) for none.
pub fn bbox(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skeleton_refuses_a_parent_after_its_child() {
        let mut s = Skeleton {
            names: vec!["a".into(), "b".into(), "c".into()],
            parents: vec![None, Some(0), Some(1)],
            rest: vec![[0.0; 3]; 3],
        };
        s.validate().unwrap();
        assert_eq!((s.max_depth(), s.children()[0].clone()), (2, vec![1]));
        s.parents[1] = Some(2);
        assert!(s.validate().unwrap_err().to_string().contains("joint 1"));
    }

    #[test]
    fn animation_slides_are_all_or_nothing_finite_and_name_their_joints() {
        let mut a = Animation {
            times: vec![0.0, 1.0],
            joints: 2,
            rotations: vec![[0.0, 0.0, 0.0, 1.0]; 4],
            root_translation: vec![[0.0; 3]; 2],
            slides: Vec::new(),
        };
        a.validate().unwrap();
        assert_eq!((a.sliding(), a.slide(1, 1)), (vec![false, false], [0.0; 3]));
        a.slides = vec![[0.0; 3], [0.0; 3], [0.0; 3], [0.5, 0.0, 0.0]];
        a.validate().unwrap();
        assert_eq!(
            (a.sliding(), a.slide(1, 1)),
            (vec![false, true], [0.5, 0.0, 0.0])
        );
        a.slides[3][1] = f32::NAN;
        let e = a.validate().unwrap_err().to_string();
        assert!(e.contains("joint 1 at frame 1"), "{e}");
        a.slides.truncate(3);
        assert!(a
            .validate()
            .unwrap_err()
            .to_string()
            .contains("frames x joints"));
    }

    #[test]
    fn sequence_refuses_ragged_frames_nan_unsorted_times_and_stray_faces() {
        let f = |z: f32| vec![[0.0, 0.0, z], [1.0, 0.0, z], [0.0, 1.0, z]];
        let s =
            Sequence::from_frames(vec![0.0, 0.5], vec![f(0.0), f(1.0)], vec![[0, 1, 2]]).unwrap();
        assert_eq!((s.frames(), s.frame(1)[0][2]), (2, 1.0));
        let err = |t: Vec<f32>, fr: Vec<Vec<[f32; 3]>>, faces: Vec<[u32; 3]>| {
            Sequence::from_frames(t, fr, faces).unwrap_err().to_string()
        };
        assert!(err(vec![0.0], vec![f(0.0), f(1.0)], vec![]).contains("2 frames but 1 times"));
        assert!(
            err(vec![0.0, 1.0], vec![f(0.0), f(1.0)[..2].to_vec()], vec![]).contains("frame 1")
        );
        assert!(err(vec![0.0, 1.0], vec![f(0.0), f(f32::NAN)], vec![]).contains("NaN"));
        assert!(err(vec![0.5, 0.5], vec![f(0.0), f(1.0)], vec![]).contains("strictly increasing"));
        assert!(err(vec![0.0, 1.0], vec![f(0.0), f(1.0)], vec![[0, 1, 3]]).contains("face 0"));
    }

    #[test]
    fn sparse_weights_keep_the_largest_and_renormalise() {
        let w = SparseWeights::from_dense(&[0.1, 0.6, 0.3, 1.0, 0.0, 0.0], 3, 2);
        w.validate(3).unwrap();
        let d = w.to_dense(3);
        assert!(
            (d[1] - 0.6 / 0.9).abs() < 1e-6 && d[0] == 0.0 && d[3] == 1.0,
            "{d:?}"
        );
        assert!(w.validate(1).unwrap_err().to_string().contains("joint"));
        let mut bad = w.clone();
        bad.weights[0] = 0.2;
        assert!(bad.validate(3).unwrap_err().to_string().contains("sum"));
    }

    #[test]
    fn camera_projects_the_target_to_the_centre_in_front() {
        let c = Camera::look_at(
            200,
            100,
            0.7,
            glam::Vec3::new(0.0, 0.0, 4.0),
            glam::Vec3::ZERO,
            glam::Vec3::Y,
        );
        let (px, depth) = c.project(glam::Vec3::ZERO);
        assert!((px - glam::Vec2::new(100.0, 50.0)).length() < 1e-4 && (depth - 4.0).abs() < 1e-5);
        // +Y in the world is up in the image (smaller row).
        assert!(c.project(glam::Vec3::Y).0.y < 50.0);
        assert_eq!(c.cam_to_world.row(3), glam::Vec4::W);
    }

    #[test]
    fn bbox_of_nothing_is_zero() {
        assert_eq!(bbox_diagonal(&[]), 0.0);
        assert!((bbox_diagonal(&[[0.0; 3], [3.0, 4.0, 0.0]]) - 5.0).abs() < 1e-6);
    }
}
