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
