//! Skinning weights and poses fitted to the motion by pointwise supervision.
//!
//! Solver: alternating closed-form blocks in f64, in the spirit of SSDR (Le & Deng 2012)
//! but on the RigGS hierarchy. Per frame, bones are visited parents first; bone j's world
//! rotation is the weighted Procrustes solution of its residual (the target minus every
//! other bone's contribution) with its pivot pinned at the parent's transformed joint, so
//! the hierarchy holds exactly after every sweep; the root also gets the free translation
//! tau. Frames are independent given the weights (rayon over frames). Weights are then
//! solved per element (rayon over elements) as a least-squares problem over its nearest
//! bones with w >= 0 and sum w = 1, a small ridge toward the RBF prior, and top-k sparsity.
//! Each block is a global minimiser of its sub-problem, so the objective never increases.
//! After the sweeps, a few Levenberg-Marquardt iterations move all of a frame's rotations
//! together (the sweeps alone crawl where bones are coupled); their normal equations come
//! from moments per pair of influence bones, and each step is a Cholesky solve.
//!
//! Weights keep the RigGS form `w_ij ∝ exp(-d_ij^2 / (2 r_j^2)) eta_ij` (d_ij: distance to
//! bone segment (J_p, J_j)): the RBF gives the initial weights and the candidate bones,
//! the fitted weights are the RBF times per-element factors eta_ij = w_ij / rbf_ij.
//!
//! Temporal smoothness: each rotation is pulled (weakly) toward the mean of its
//! neighbouring frames' rotations from the previous iteration, which also fixes the
//! rotation about the line for collinear supports; quaternions are kept in one hemisphere
//! frame to frame.
//!
//! Files: `bones` (skeleton, poses, forward kinematics, weights), `problem` (one frame's
//! pose solve), `poses` (a clip's), `weights`, `rest` (the rest-shape solve), `pivots`
//! (pivot refinement); this one holds the options and the alternation.

mod bones;
mod pivots;
mod poses;
mod problem;
mod rest;
mod weights;

pub use bones::{affines, globals, interpolate, pose_from_globals, Bones, Pose, Weights};
pub use pivots::refine_joints;
pub use poses::{canonical_gauge, continuity_pass, fit_poses, hemisphere_continuity};
pub use problem::{skew, FrameMoments, Problem};
pub use rest::fit_rest;
#[cfg(test)]
pub(in crate::rig) use weights::weight_normal_matrix;
pub use weights::{candidates, fit_weights, rbf_weights, Candidates};

use super::math::{v, Rigid};
use glam::DVec3;
use rayon::prelude::*;

/// Options of the pose and weight fit.
#[derive(Clone, Debug, PartialEq)]
pub struct FitOptions {
    /// Influences per element.
    pub k: usize,
    /// Outer iterations (poses then weights).
    pub iters: usize,
    /// Bone sweeps per frame per pose solve.
    pub sweeps: usize,
    /// Levenberg-Marquardt iterations per frame after the sweeps.
    pub gn_iters: usize,
    /// Strength of the temporal-smoothness prior on rotations (relative to the data term).
    pub smooth: f64,
    /// Ridge of the weight solve toward the RBF prior, as a distance in units of the
    /// scene diagonal (a weight change of 1 costs as much as this error in every frame).
    pub ridge: f64,
    /// Start from hard (largest-RBF) weights instead of the soft RBF top-k.
    pub hard_init: bool,
    /// Candidate bones per element beyond k.
    pub extra_candidates: usize,
    /// Most elements the poses are fitted on (an even spread of them; 0: all).
    pub pose_elements: usize,
    /// Solve the rest shape in every alternation too (see [`fit_rest`]), not only in the
    /// final polish of `rig_motion`.
    pub solve_rest: bool,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            k: 4,
            iters: 6,
            sweeps: 2,
            gn_iters: 3,
            smooth: 1e-4,
            ridge: 1e-4,
            extra_candidates: 8,
            hard_init: true,
            pose_elements: 2000,
            solve_rest: false,
        }
    }
}

/// The same weights with `k` slots per element.
fn widen(w: &Weights, k: usize) -> Weights {
    let mut out = Weights {
        k,
        bone: vec![0; w.len() * k],
        w: vec![0.0; w.len() * k],
    };
    for i in 0..w.len() {
        for s in 0..w.k.min(k) {
            out.bone[i * k + s] = w.bone[i * w.k + s];
            out.w[i * k + s] = w.w[i * w.k + s];
        }
    }
    out
}

/// The state of an alternating fit: weights, per-frame poses and the rest shape they skin.
#[derive(Clone, Debug)]
pub struct Fit {
    /// Skinning weights.
    pub w: Weights,
    /// One pose per target frame.
    pub poses: Vec<Pose>,
    /// Rest positions of the elements (the sampled rest frame, or solved).
    pub rest: Vec<DVec3>,
}

impl Fit {
    /// RMSE of this fit against the targets.
    pub fn rmse(&self, b: &Bones, targets: &[&[[f32; 3]]]) -> f64 {
        rmse(b, &self.rest, &self.w, targets, &self.poses)
    }
}

/// The full alternating fit from RBF weights, rest poses and the sampled rest shape `x0`.
pub fn fit(b: &Bones, x0: &[DVec3], targets: &[&[[f32; 3]]], o: &FitOptions, diag: f64) -> Fit {
    let cand = candidates(b, x0, o.k + o.extra_candidates);
    // Start from hard assignments (the largest RBF): the first pose fit is then a set of
    // clean rigid problems; the weight solves soften the boundaries afterwards.
    let mut w = rbf_weights(&cand, if o.hard_init { 1 } else { o.k });
    if w.k != o.k {
        w = widen(&w, o.k);
    }
    let start = Fit {
        w,
        poses: vec![Pose::identity(b.len()); targets.len()],
        rest: x0.to_vec(),
    };
    alternate(b, x0, targets, o, diag, start, o.iters, &cand)
}

/// Continues an alternating fit (for example after the skeleton's pivots moved or bones
/// merged): `iters` rounds of poses, weights and (when enabled) the rest shape, then final
/// poses. `x0` is the sampled rest frame the rest shape is anchored to.
pub fn fit_warm(
    b: &Bones,
    x0: &[DVec3],
    targets: &[&[[f32; 3]]],
    o: &FitOptions,
    diag: f64,
    st: Fit,
    iters: usize,
) -> Fit {
    let cand = candidates(b, x0, o.k + o.extra_candidates);
    alternate(b, x0, targets, o, diag, st, iters, &cand)
}

/// The alternation of [`fit_warm`] over precomputed candidate bones.
#[allow(clippy::too_many_arguments)]
fn alternate(
    b: &Bones,
    x0: &[DVec3],
    targets: &[&[[f32; 3]]],
    o: &FitOptions,
    diag: f64,
    mut st: Fit,
    iters: usize,
    cand: &Candidates,
) -> Fit {
    if st.w.k != o.k {
        st.w = widen(&st.w, o.k);
    }
    for _ in 0..iters.max(1) {
        let pb = Problem::new(b, &st.rest, &st.w);
        st.poses = fit_poses(&pb, targets, &st.poses, o);
        st.w = fit_weights(b, &st.rest, cand, targets, &st.poses, o, diag, Some(&st.w));
        if o.solve_rest {
            st.rest = fit_rest(b, x0, &st.w, targets, &st.poses);
        }
    }
    let pb = Problem::new(b, &st.rest, &st.w);
    st.poses = fit_poses(&pb, targets, &st.poses, o);
    st
}

/// Root-mean-square distance between skinned elements and targets over the frames.
pub fn rmse(
    b: &Bones,
    rest: &[DVec3],
    w: &Weights,
    targets: &[&[[f32; 3]]],
    poses: &[Pose],
) -> f64 {
    let n = rest.len();
    if n == 0 || targets.is_empty() {
        return 0.0;
    }
    let sum: f64 = targets
        .par_iter()
        .zip(poses.par_iter())
        .map(|(tgt, p)| {
            let m = affines(&globals(b, p));
            (0..n)
                .map(|i| (w.skin(i, rest[i], &m) - v(tgt[i])).length_squared())
                .sum::<f64>()
        })
        .collect::<Vec<f64>>()
        .iter()
        .sum(); // summed in frame order: the same bits whatever the thread count
    (sum / (n * targets.len()) as f64).sqrt()
}

/// Per-element squared error summed over frames (for per-bone diagnostics).
pub fn element_errors(
    b: &Bones,
    rest: &[DVec3],
    w: &Weights,
    targets: &[&[[f32; 3]]],
    poses: &[Pose],
) -> Vec<f64> {
    let gs: Vec<Vec<Rigid>> = poses.iter().map(|p| globals(b, p)).collect();
    (0..rest.len())
        .into_par_iter()
        .map(|i| {
            targets
                .iter()
                .zip(&gs)
                .map(|(t, g)| (w.skin(i, rest[i], g) - v(t[i])).length_squared())
                .sum()
        })
        .collect()
}
