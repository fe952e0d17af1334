use crate::scene::{Animation, Gaussians, Skeleton, SparseWeights};

/// A fitted rig in the RigGS form. Bones are indexed by their child joint j and rotate
/// about their parent joint p: `A_j = [R_j | J_p - R_j J_p]`, `G_j = G_p A_j`; the root
/// bone rotates about the root joint, and `tau` (the root translation) is added last:
/// `x' = sum_j w_ij G_j x_i + tau`.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    /// Joints at rest (world positions) and parents.
    pub skeleton: Skeleton,
    /// Weights of each element over the bones (indexed by child joint).
    pub weights: SparseWeights,
    /// Per-frame bone rotations R_j (x, y, z, w) and root translation tau, at the input's frame times.
    pub animation: Animation,
    /// Element positions in the rest pose.
    pub rest_points: Vec<[f32; 3]>,
    /// Triangles when the elements are a mesh's vertices.
    pub faces: Vec<[u32; 3]>,
    /// The rest-pose Gaussians when the elements are Gaussians.
    pub gaussians: Option<Gaussians>,
}
