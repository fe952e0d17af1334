//! A parametric creature: a skeleton, a body mesh bound to it with known weights, and a
//! motion over normalised clip time u in [0, 1]. Posing is linear blend skinning from
//! per-joint transforms `G_j = G_parent * T(J_j + slide_j) * R_j * T(-J_j)` (the root adds
//! its translation last), so the skinning matrix is G_j itself (bind = rest = identity).

use super::mesh::{Binding, BodyMesh};
use super::SynthError;
use crate::scene::{GroundTruth, Sequence, Skeleton, SparseWeights};
use glam::{Mat4, Quat, Vec3};
use rayon::prelude::*;

/// Influences kept per vertex in the ground truth (glTF's usual four).
pub const K: usize = 4;

/// A pose: per-joint local rotation about the joint's rest position, per-joint slide
/// (translation in the parent's frame, for prismatic joints) and the root translation.
#[derive(Clone, Debug, PartialEq)]
pub struct Pose {
    /// Local rotations, one per joint.
    pub rotations: Vec<Quat>,
    /// Local slides, one per joint (zero for revolute joints).
    pub slides: Vec<Vec3>,
    /// Translation added after everything else.
    pub root: Vec3,
}

impl Pose {
    /// The rest pose of `joints` joints.
    pub fn rest(joints: usize) -> Pose {
        Pose {
            rotations: vec![Quat::IDENTITY; joints],
            slides: vec![Vec3::ZERO; joints],
            root: Vec3::ZERO,
        }
    }
}

/// The motion of a creature: a pose for every normalised time in [0, 1].
pub type Motion = Box<dyn Fn(f32) -> Pose + Send + Sync>;

/// A creature of the zoo, ready to be posed and rendered.
pub struct Creature {
    /// Zoo name.
    pub name: String,
    /// Rest skeleton.
    pub skeleton: Skeleton,
    /// Rest mesh with colours; its vertices are the ground-truth surface points.
    pub mesh: BodyMesh,
    /// Ground-truth weights of the mesh vertices.
    pub weights: SparseWeights,
    /// Clip length in seconds (u = 1 is this many seconds).
    pub duration: f32,
    /// Joints that by design never move relative to their parent (or, for a root, at all).
    pub static_joints: Vec<usize>,
    /// Joints that slide instead of rotate.
    pub prismatic_joints: Vec<usize>,
    /// The motion.
    pub motion: Motion,
}

impl Creature {
    /// Assembles a creature, turning the mesh's influences into top-K weights.
    pub fn new(
        name: &str,
        skeleton: Skeleton,
        mesh: BodyMesh,
        duration: f32,
        motion: Motion,
    ) -> Result<Creature, SynthError> {
        skeleton.validate()?;
        let mut weights = SparseWeights {
            k: K,
            joints: vec![0; mesh.len() * K],
            weights: vec![0.0; mesh.len() * K],
        };
        for (i, inf) in mesh.influences.iter().enumerate() {
            let mut inf = inf.clone();
            inf.sort_by(|a, b| b.1.total_cmp(&a.1));
            let sum: f32 = inf.iter().take(K).map(|x| x.1).sum();
            for (s, &(j, w)) in inf.iter().take(K).enumerate() {
                weights.joints[i * K + s] = j as u32;
                weights.weights[i * K + s] = w / sum;
            }
        }
        weights.validate(skeleton.len())?;
        Ok(Creature {
            name: name.to_string(),
            skeleton,
            mesh,
            weights,
            duration,
            static_joints: Vec::new(),
            prismatic_joints: Vec::new(),
            motion,
        })
    }

    /// The pose at normalised time `u`.
    pub fn pose(&self, u: f32) -> Pose {
        (self.motion)(u)
    }

    /// Skinning matrices (world x inverse bind) of a pose.
    pub fn transforms(&self, pose: &Pose) -> Vec<Mat4> {
        let s = &self.skeleton;
        let mut g: Vec<Mat4> = Vec::with_capacity(s.len());
        for j in 0..s.len() {
            let rest = Vec3::from(s.rest[j]);
            let local = Mat4::from_translation(rest + pose.slides[j])
                * Mat4::from_quat(pose.rotations[j])
                * Mat4::from_translation(-rest);
            g.push(match s.parents[j] {
                Some(p) => g[p] * local,
                None => Mat4::from_translation(pose.root) * local,
            });
        }
        g
    }

    /// World joint positions under skinning matrices `g`.
    pub fn joint_positions(&self, g: &[Mat4]) -> Vec<Vec3> {
        self.skeleton
            .rest
            .iter()
            .zip(g)
            .map(|(r, m)| m.transform_point3(Vec3::from(*r)))
            .collect()
    }

    /// Mesh vertices posed by linear blend skinning with matrices `g`.
    pub fn skin(&self, g: &[Mat4]) -> Vec<Vec3> {
        self.mesh
            .vertices
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                let mut m = Mat4::ZERO;
                for s in 0..K {
                    let w = self.weights.weights[i * K + s];
                    if w > 0.0 {
                        m += g[self.weights.joints[i * K + s] as usize] * w;
                    }
                }
                m.transform_point3(v)
            })
            .collect()
    }

    /// Posed vertices at normalised time `u`.
    pub fn vertices_at(&self, u: f32) -> Vec<Vec3> {
        self.skin(&self.transforms(&self.pose(u)))
    }

    /// The ground truth over `frames` evenly spaced times u = i / (frames - 1), times in seconds.
    pub fn ground_truth(&self, frames: usize) -> Result<GroundTruth, SynthError> {
        let us = train_times(frames);
        let per: Vec<(Vec<Mat4>, Vec<Vec3>)> = us
            .par_iter()
            .map(|&u| {
                let g = self.transforms(&self.pose(u));
                let v = self.skin(&g);
                (g, v)
            })
            .collect();
        let mut joint_positions = Vec::with_capacity(frames * self.skeleton.len());
        let mut joint_transforms = Vec::with_capacity(frames * self.skeleton.len());
        let mut points = Vec::with_capacity(frames * self.mesh.len());
        for (g, v) in per {
            joint_positions.extend(self.joint_positions(&g).iter().map(|p| p.to_array()));
            joint_transforms.extend(g.iter().map(|m| m.to_cols_array()));
            points.extend(v.iter().map(|p| p.to_array()));
        }
        let sequence = Sequence {
            times: us.iter().map(|u| u * self.duration).collect(),
            positions: points,
            n: self.mesh.len(),
            faces: self.mesh.faces.clone(),
        };
        sequence.validate()?;
        Ok(GroundTruth {
            skeleton: self.skeleton.clone(),
            joint_positions,
            joint_transforms,
            weights: self.weights.clone(),
            sequence,
        })
    }
}

/// The normalised times of `frames` training frames: i / (frames - 1).
pub fn train_times(frames: usize) -> Vec<f32> {
    (0..frames)
        .map(|i| i as f32 / (frames.max(2) - 1) as f32)
        .collect()
}

/// Builds a skeleton and a body part by part.
#[derive(Default)]
pub struct Builder {
    names: Vec<String>,
    parents: Vec<Option<usize>>,
    rest: Vec<Vec3>,
    /// The body mesh so far.
    pub mesh: BodyMesh,
}

impl Builder {
    /// Adds a joint at rest position `at`; parents must be added first.
    pub fn joint(&mut self, name: &str, parent: Option<usize>, at: Vec3) -> usize {
        self.names.push(name.to_string());
        self.parents.push(parent);
        self.rest.push(at);
        self.names.len() - 1
    }
    /// Rest position of joint `j`.
    pub fn at(&self, j: usize) -> Vec3 {
        self.rest[j]
    }
    /// A capsule from joint `j` to `to` bound to `j`, blended with j's parent near j
    /// (over one radius) when `blend` and j has a parent, rigid otherwise.
    pub fn limb(&mut self, j: usize, to: Vec3, r: f32, color: [f32; 3], blend: bool) {
        let from = self.rest[j];
        let bind = self.binding(j, from, to - from, r, blend);
        self.mesh.capsule(from, to, r, color, bind);
    }
    /// A capsule between arbitrary points bound to `j` (blended around j's position when asked).
    pub fn capsule(&mut self, j: usize, a: Vec3, b: Vec3, r: f32, color: [f32; 3], blend: bool) {
        let bind = self.binding(j, self.rest[j], b - a, r, blend);
        self.mesh.capsule(a, b, r, color, bind);
    }
    /// An axis-aligned ellipsoid bound rigidly to `j`.
    pub fn blob(&mut self, j: usize, centre: Vec3, radii: Vec3, color: [f32; 3]) {
        self.mesh.ellipsoid(
            centre,
            radii,
            glam::Mat3::IDENTITY,
            color,
            Binding::Rigid { joint: j },
        );
    }
    fn binding(&self, j: usize, from: Vec3, dir: Vec3, r: f32, blend: bool) -> Binding {
        match (blend, self.parents[j]) {
            (true, Some(parent)) if dir.length() > 1e-6 => Binding::Blend {
                joint: j,
                parent,
                from,
                axis: dir.normalize(),
                width: r,
            },
            _ => Binding::Rigid { joint: j },
        }
    }
    /// The finished skeleton and mesh.
    pub fn finish(self) -> (Skeleton, BodyMesh) {
        (
            Skeleton {
                names: self.names,
                parents: self.parents,
                rest: self.rest.iter().map(|v| v.to_array()).collect(),
            },
            self.mesh,
        )
    }
}
