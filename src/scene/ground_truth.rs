use super::{Sequence, Skeleton, SparseWeights};

/// A deforming capture with a known rig: what synthetic creatures and sampled
/// skinned glTF assets provide so every later stage can be measured.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruth {
    /// Rest-pose skeleton.
    pub skeleton: Skeleton,
    /// World joint positions per frame: joint_positions[t * joints + j].
    pub joint_positions: Vec<[f32; 3]>,
    /// Skinning matrix (world x inverse bind, column-major) per frame per joint.
    pub joint_transforms: Vec<[f32; 16]>,
    /// Skinning weights of the surface points over the joints.
    pub weights: SparseWeights,
    /// Surface points (with faces when they form a mesh) over the frames.
    pub sequence: Sequence,
}

impl GroundTruth {
    /// The same truth in riggs' world: every position, rest joint and skinning matrix
    /// turned by `world`'s rotation (a no-op when it is the identity, so Y-up data stays
    /// bit for bit).
    pub fn turn(&mut self, world: &super::up::WorldUp) {
        if !world.is_identity() {
            self.map(|p| world.point(p), |m| world.world_map(m));
        }
    }

    /// The same truth in the dataset's normalised world (`placement` moved its cameras there
    /// on load): points moved, skinning transforms conjugated by the similarity.
    pub fn place(&mut self, placement: &crate::io::placement::Similarity) {
        if !placement.is_identity() {
            self.map(|p| placement.point_f32(p), |m| placement.world_map(m));
        }
    }

    /// Every position and rest joint through `point`, every skinning matrix through `map`.
    fn map(
        &mut self,
        point: impl Fn([f32; 3]) -> [f32; 3],
        map: impl Fn(glam::Mat4) -> glam::Mat4,
    ) {
        for p in self
            .sequence
            .positions
            .iter_mut()
            .chain(&mut self.joint_positions)
            .chain(&mut self.skeleton.rest)
        {
            *p = point(*p);
        }
        for m in &mut self.joint_transforms {
            *m = map(glam::Mat4::from_cols_array(m)).to_cols_array();
        }
    }

    /// Joints whose skinning transform changes relative to their parent's over the capture
    /// (the root counts when it moves at all): the joints a rig needs.
    pub fn moving_joints(&self, tol: f32) -> usize {
        let j = self.skeleton.len();
        let t = self.sequence.frames();
        if j == 0 || t == 0 || self.joint_transforms.len() != j * t {
            return 0;
        }
        let m = |f: usize, k: usize| glam::Mat4::from_cols_array(&self.joint_transforms[f * j + k]);
        (0..j)
            .filter(|&k| {
                (1..t).any(|f| {
                    let (a, b) = match self.skeleton.parents[k] {
                        Some(p) => (m(0, p).inverse() * m(0, k), m(f, p).inverse() * m(f, k)),
                        None => (m(0, k), m(f, k)),
                    };
                    !a.abs_diff_eq(b, tol)
                })
            })
            .count()
    }
}
