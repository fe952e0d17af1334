//! The rig the fit works on: rest bones, one pose per frame and the forward kinematics
//! between them, and sparse skinning weights.

use crate::rig::math::{PointMap, Rigid};
use glam::{DAffine3, DQuat, DVec3};

/// A rest skeleton: joint positions and parents (parents before children, joint 0 the root).
#[derive(Clone, Debug, PartialEq)]
pub struct Bones {
    /// Parent of each joint.
    pub parents: Vec<Option<usize>>,
    /// Rest joint positions.
    pub joints: Vec<DVec3>,
    /// Bones that also translate against their parent (a prismatic joint: a telescoping
    /// arm); the others only turn about their pivot.
    pub sliding: Vec<bool>,
}

impl Bones {
    /// A skeleton whose bones only turn.
    pub fn new(parents: Vec<Option<usize>>, joints: Vec<DVec3>) -> Bones {
        let sliding = vec![false; parents.len()];
        Bones {
            parents,
            joints,
            sliding,
        }
    }
    /// True when bone j translates against its parent (never for a root: tau moves it).
    pub fn slides(&self, j: usize) -> bool {
        self.parents[j].is_some() && self.sliding.get(j).copied().unwrap_or(false)
    }
    /// Number of bones (= joints).
    pub fn len(&self) -> usize {
        self.parents.len()
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.parents.is_empty()
    }
    /// The point bone j rotates about: its parent joint, or the root joint itself.
    pub fn pivot(&self, j: usize) -> DVec3 {
        self.joints[self.parents[j].unwrap_or(j)]
    }
    /// The segment of bone j (a point for the root).
    pub fn segment(&self, j: usize) -> (DVec3, DVec3) {
        (self.pivot(j), self.joints[j])
    }
    /// Children of every joint.
    pub fn children(&self) -> Vec<Vec<usize>> {
        let mut c = vec![Vec::new(); self.len()];
        for (j, p) in self.parents.iter().enumerate() {
            if let Some(p) = p {
                c[*p].push(j);
            }
        }
        c
    }
}

/// One frame's pose: local rotation per bone about its pivot, the root translation, and the
/// slide of each sliding bone.
#[derive(Clone, Debug, PartialEq)]
pub struct Pose {
    /// Local rotations.
    pub local: Vec<DQuat>,
    /// Root translation tau.
    pub tau: DVec3,
    /// Translation of each bone in its parent's frame, applied after its rotation (zero
    /// for bones that do not slide): `A_j = [R_j | c - R_j c + s_j]`.
    pub slide: Vec<DVec3>,
}

impl Pose {
    /// The rest pose.
    pub fn identity(j: usize) -> Pose {
        Pose::new(vec![DQuat::IDENTITY; j], DVec3::ZERO)
    }
    /// A pose of rotations and a root translation, no bone sliding.
    pub fn new(local: Vec<DQuat>, tau: DVec3) -> Pose {
        let slide = vec![DVec3::ZERO; local.len()];
        Pose { local, tau, slide }
    }
}

/// World transforms G_j (tau included) by the RigGS forward kinematics.
pub fn globals(b: &Bones, p: &Pose) -> Vec<Rigid> {
    let mut g: Vec<Rigid> = Vec::with_capacity(b.len());
    for j in 0..b.len() {
        let mut a = Rigid::about(p.local[j], b.pivot(j));
        if b.slides(j) {
            a.t += p.slide[j];
        }
        g.push(match b.parents[j] {
            Some(pa) => g[pa].mul(&a),
            None => Rigid {
                r: a.r,
                t: a.t + p.tau,
            },
        });
    }
    g
}

/// Local pose from world transforms that satisfy the hierarchy (a bone that does not slide
/// keeps only its rotation against its parent).
pub fn pose_from_globals(b: &Bones, g: &[Rigid]) -> Pose {
    let mut slide = vec![DVec3::ZERO; b.len()];
    let local: Vec<DQuat> = (0..b.len())
        .map(|j| match b.parents[j] {
            Some(p) => {
                let r = (g[p].r.inverse() * g[j].r).normalize();
                if b.slides(j) {
                    // A_j = G_p^-1 G_j; its translation less the turn about the pivot.
                    let c = b.pivot(j);
                    let t = g[p].r.inverse() * (g[j].t - g[p].t);
                    slide[j] = t - (c - r * c);
                }
                r
            }
            None => g[j].r,
        })
        .collect();
    let p0 = b.pivot(0);
    let tau = if b.is_empty() {
        DVec3::ZERO
    } else {
        g[0].t - (p0 - g[0].r * p0)
    };
    Pose { local, tau, slide }
}

/// Sparse weights in f64: `k` (bone, weight) slots per element, zero-weight slots unused.
#[derive(Clone, Debug, PartialEq)]
pub struct Weights {
    /// Slots per element.
    pub k: usize,
    /// Bone of each slot.
    pub bone: Vec<u32>,
    /// Weight of each slot.
    pub w: Vec<f64>,
}

impl Weights {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.w.len() / self.k.max(1)
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.w.is_empty()
    }
    /// Skinned position of element `i` under world transforms `g` (rigid transforms, or
    /// their matrices from [`affines`] in the hot loops: a matrix product is cheaper than a
    /// quaternion rotation).
    pub fn skin<T: PointMap>(&self, i: usize, u: DVec3, g: &[T]) -> DVec3 {
        let mut x = DVec3::ZERO;
        for s in 0..self.k {
            let w = self.w[i * self.k + s];
            if w > 0.0 {
                x += g[self.bone[i * self.k + s] as usize].map_point(u) * w;
            }
        }
        x
    }
    /// Total weight on each of `bones` bones.
    pub fn support(&self, bones: usize) -> Vec<f64> {
        let mut s = vec![0.0; bones];
        for (b, w) in self.bone.iter().zip(&self.w) {
            s[*b as usize] += w.max(0.0);
        }
        s
    }
    /// Every element wholly on its dominant bone.
    pub fn hardened(&self) -> Weights {
        let mut out = self.clone();
        for i in 0..self.len() {
            let d = self.dominant(i) as u32;
            for s in 0..self.k {
                out.bone[i * self.k + s] = if s == 0 { d } else { 0 };
                out.w[i * self.k + s] = if s == 0 { 1.0 } else { 0.0 };
            }
        }
        out
    }
    /// The bone with the largest weight of element i.
    pub fn dominant(&self, i: usize) -> usize {
        (0..self.k)
            .max_by(|&a, &b| self.w[i * self.k + a].total_cmp(&self.w[i * self.k + b]))
            .map(|s| self.bone[i * self.k + s] as usize)
            .unwrap_or(0)
    }
}

/// Rigid transforms as affine matrices.
pub fn affines(g: &[Rigid]) -> Vec<DAffine3> {
    g.iter().map(Rigid::affine).collect()
}

/// Interpolates a pose at time `t` between two fitted poses at `t0 < t1` (slerp, lerp).
pub fn interpolate(a: &Pose, b: &Pose, t0: f64, t1: f64, t: f64) -> Pose {
    let s = if t1 > t0 {
        ((t - t0) / (t1 - t0)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    Pose {
        local: a
            .local
            .iter()
            .zip(&b.local)
            .map(|(x, y)| x.slerp(*y, s).normalize())
            .collect(),
        tau: a.tau.lerp(b.tau, s),
        slide: a
            .slide
            .iter()
            .zip(&b.slide)
            .map(|(x, y)| x.lerp(*y, s))
            .collect(),
    }
}
