//! Rigging from motion: skeleton candidates, tree construction (FPS, Prim, prune and
//! merge, Alg. 2 simplification, symmetry), skinning weights and pose fitting.
//!
//! `rig_motion` runs the whole chain on any deforming capture: template frame -> medial
//! candidate nodes (`candidates`, or the caller's nodes) -> RigGS skeleton (`skeleton`) ->
//! alternating pose / weight fit (`fit`) with pivots refined from the motion -> splits of
//! the worst-fitting bones (`split`: joints the medial skeleton missed) -> merge of bones
//! without relative motion and reattachment of parts hung on the wrong branch (`merge`),
//! all of this structure search on every other fitted frame -> final fit on all of them ->
//! poses for the held-out frames. `stages` holds those steps, `search` the splits and
//! merges of the structure search.

pub mod candidates;
pub mod fit;
pub mod labels;
pub(crate) mod math;
pub mod merge;
pub mod metrics;
mod model;
pub mod plot;
mod search;
pub mod skeleton;
pub mod split;
mod stages;
mod tips;

pub use model::{Rig, Surface, RIG_JSON};

use crate::scene::{Gaussians, GroundTruth, Sequence};
use fit::{Bones, FitOptions, Pose};
use glam::DVec3;
use math::v;
use stages::{check_input, Clock, Run, Subset, Template};

/// Why rigging could not run.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The input motion breaks a rule (sizes, NaN, no elements).
    #[error("input motion: {0}")]
    Input(String),
}

/// Options of the whole rigging chain.
#[derive(Clone, Debug, PartialEq)]
pub struct RigOptions {
    /// Weight and pose fit.
    pub fit: FitOptions,
    /// Skeleton construction.
    pub skeleton: skeleton::SkeletonOptions,
    /// Medial contraction for dense input.
    pub contract: candidates::ContractOptions,
    /// Bones merge while the fitting RMSE stays under `(1 + merge_rel)` times the unmerged
    /// fit's plus this fraction of the diagonal.
    pub merge_tol: f64,
    /// Relative part of the merge tolerance (see `merge_tol`).
    pub merge_rel: f64,
    /// Move pivot joints to where the motion says the bones meet.
    pub refine_joints: bool,
    /// Rounds of greedy merging, each followed by a warm refit.
    pub merge_rounds: usize,
    /// Pivot refinement rounds (each kept only when it lowers the error).
    pub refine_rounds: usize,
    /// Rounds of bone splits (the worst-fitting bones get a joint halfway; 0: none).
    pub split_rounds: usize,
    /// A split is kept when it lowers the fitting RMSE by at least this fraction.
    pub split_gain: f64,
    /// A split must also lower it by this fraction of the diagonal: the merge tolerance gives
    /// smaller gains mostly back, so they only add joints.
    pub split_floor: f64,
    /// Levenberg-Marquardt iterations per frame in the structure search (the first fit,
    /// pivots, splits, merges); the final refit and the polish use `fit.gn_iters`. Two
    /// leave the search's fits less settled into the current structure, so more splits
    /// pay off.
    pub search_gn_iters: usize,
    /// Outer iterations of the warm refit after each refinement round and after merging.
    pub refine_iters: usize,
    /// Leave every n-th frame out of the fit to measure interpolation error (0: none).
    pub holdout_every: usize,
    /// Derive part labels from motion clusters when none are given (symmetry enhancement).
    pub motion_labels: bool,
    /// Final rounds of rest shape and weights of every element (the poses re-fitted between
    /// rounds) once the skeleton is fixed; 0 keeps the sampled rest frame.
    pub polish_rounds: usize,
    /// Strength of the temporal prior on the poses once the skeleton is fixed (None: the
    /// structure search's `fit.smooth`). Reconstructed motion needs a stronger one than the
    /// search: its thin parts turn about their own axis from frame to frame.
    pub pose_smooth: Option<f64>,
    /// A tip joint at the end of every leaf bone whose elements reach at least this fraction
    /// of the diagonal past its pivot (None: no tips).
    pub leaf_tips: Option<f64>,
}

impl Default for RigOptions {
    fn default() -> Self {
        RigOptions {
            // Two outer iterations before the pivots and three in each warm refit: against
            // six and two, lower RMSE on six of the seven rigs from known motion and lower
            // held-out error on the walker (docs/EXPERIMENTS.md, "one source of defaults").
            fit: FitOptions {
                iters: 2,
                ..FitOptions::default()
            },
            skeleton: skeleton::SkeletonOptions::default(),
            contract: candidates::ContractOptions::default(),
            merge_tol: 2e-4,
            merge_rel: 0.05,
            merge_rounds: 3,
            refine_joints: true,
            refine_rounds: 3,
            split_rounds: 4,
            split_gain: 0.1,
            split_floor: 1e-4,
            search_gn_iters: 2,
            refine_iters: 3,
            holdout_every: 5,
            motion_labels: false,
            polish_rounds: 3,
            pose_smooth: None,
            leaf_tips: None,
        }
    }
}

/// Metrics of one rigging run (distances as % of the rest-frame bounding-box diagonal).
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct Metrics {
    /// Joints in the rig.
    pub joints: usize,
    /// Joints that slide (prismatic) as well as turn.
    #[serde(default)]
    pub sliding_joints: usize,
    /// RMSE of the skinned elements over all frames.
    pub rmse_pct: f64,
    /// RMSE on the held-out frames with interpolated poses.
    pub rmse_heldout_pct: Option<f64>,
    /// RigNet CD-J2J against ground truth.
    pub cd_j2j_pct: Option<f64>,
    /// CD-J2J of the bone heads only ([`metrics::cd_j2j_heads`]: the leaf bones' tips, which
    /// ground truths with joints at heads lack, left out).
    #[serde(default)]
    pub cd_j2j_heads_pct: Option<f64>,
    /// RigNet CD-J2B against ground truth.
    pub cd_j2b_pct: Option<f64>,
    /// RigNet CD-B2B against ground truth.
    pub cd_b2b_pct: Option<f64>,
    /// Mean distance of the candidate nodes to the ground-truth bones.
    pub candidates_to_gt_bones_pct: Option<f64>,
    /// Ground-truth joints that move relative to their parent.
    pub gt_moving_joints: Option<usize>,
    /// Share of the ground truth's leaf joints (hands, feet, head, tail tips) with a rig
    /// joint within 5 % of the diagonal, over the frames ([`metrics::leaf_reach`]).
    #[serde(default)]
    pub leaf_recall: Option<f64>,
    /// The ground-truth leaf farthest from the rig: its mean distance to the nearest rig
    /// joint, % of the diagonal.
    #[serde(default)]
    pub leaf_worst_pct: Option<f64>,
    /// Total rigging time.
    pub seconds: f64,
    /// Time per step.
    pub step_seconds: Vec<(String, f64)>,
    /// Elements and frames of the input.
    pub elements: usize,
    /// Frames of the input.
    pub frames: usize,
    /// The rest (template) frame.
    pub rest_frame: usize,
    /// Joints before motion-based merging.
    pub joints_before_merge: usize,
    /// Bounding-box diagonal of the rest frame, in scene units.
    pub diagonal: f64,
}

/// A rig with its metrics and the candidate nodes (at the rest frame) it was built from.
pub struct RigResult {
    /// The rig.
    pub rig: Rig,
    /// Its metrics (ground-truth fields empty until `compare_ground_truth`).
    pub metrics: Metrics,
    /// Candidate nodes at the rest frame.
    pub nodes: Vec<[f32; 3]>,
}

/// Frames kept for fitting when every `every`-th frame (never the last) is held out.
pub fn train_frames(t: usize, every: usize) -> Vec<usize> {
    (0..t)
        .filter(|&f| every < 2 || !(f % every == every - 1 && f + 1 < t))
        .collect()
}

/// Rigs a deforming capture. `nodes` are optional skeleton candidates over the same frames
/// (for example reconstruction control nodes); without them, medial nodes are contracted
/// from the elements. `labels` (one per candidate) enable symmetry enhancement.
pub fn rig_motion(
    seq: &Sequence,
    nodes: Option<&Sequence>,
    labels: Option<&[u32]>,
    gaussians: Option<Gaussians>,
    o: &RigOptions,
) -> Result<RigResult, RigError> {
    let mut clock = Clock::start();
    check_input(seq, nodes, labels, gaussians.as_ref())?;
    let tpl = Template::new(seq, o.holdout_every);
    clock.lap("template");
    let (tracks, node_rest) = tpl.candidates(nodes, o);
    clock.lap("candidates");
    let bones = tpl.skeleton(&tracks, labels, o);
    clock.lap("skeleton");
    // Poses (and the weights they need) are fitted on a spread subset of the elements;
    // the weights of all elements are solved once at the end against those poses.
    let sub = Subset::new(&tpl.rest, seq, &tpl.train, o.fit.pose_elements);
    let targets = sub.targets();
    let run = Run::first_fit(seq, o, &tpl, &sub, &targets, bones)
        .refine_pivots()
        .split();
    clock.lap("fit");
    let mut run = run.merge().refit_all_frames();
    run.settle_poses();
    run.polish();
    clock.lap("merge+refit");
    let held = run.held_out();
    run.add_leaf_tips();
    let rmse = run.rmse();
    clock.lap("heldout+eval");
    Ok(run.finish(rmse, held, node_rest, gaussians, clock))
}

/// The rig's bones, rest points and weights back in f64 for evaluation.
pub fn rig_bones(rig: &Rig) -> (Bones, Vec<DVec3>, fit::Weights, Vec<Pose>) {
    let b = Bones {
        parents: rig.skeleton.parents.clone(),
        joints: rig.skeleton.rest.iter().map(|p| v(*p)).collect(),
        sliding: rig.animation.sliding(),
    };
    let rest = rig.rest_points.iter().map(|p| v(*p)).collect();
    let w = fit::Weights {
        k: rig.weights.k,
        bone: rig.weights.joints.clone(),
        w: rig.weights.weights.iter().map(|x| *x as f64).collect(),
    };
    let j = rig.animation.joints;
    let poses = (0..rig.animation.frames())
        .map(|f| Pose {
            local: rig.animation.rotations[f * j..(f + 1) * j]
                .iter()
                .map(|q| {
                    glam::DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64)
                        .normalize()
                })
                .collect(),
            tau: v(rig.animation.root_translation[f]),
            slide: (0..j).map(|k| v(rig.animation.slide(f, k))).collect(),
        })
        .collect();
    (b, rest, w, poses)
}

/// RMSE of a rig against a sequence with the same elements and frames, in scene units.
pub fn rig_rmse(rig: &Rig, seq: &Sequence) -> Result<f64, RigError> {
    if seq.n != rig.rest_points.len() || seq.frames() != rig.animation.frames() {
        return Err(RigError::Input(format!(
            "the rig has {} elements x {} frames, the sequence {} x {}",
            rig.rest_points.len(),
            rig.animation.frames(),
            seq.n,
            seq.frames()
        )));
    }
    let (b, rest, w, poses) = rig_bones(rig);
    let every: Vec<&[[f32; 3]]> = (0..seq.frames()).map(|f| seq.frame(f)).collect();
    Ok(fit::rmse(&b, &rest, &w, &every, &poses))
}

/// Fills the ground-truth metrics: CD-J2J/J2B/B2B of the rig's rest skeleton against the
/// ground truth's joints at the rest frame, and the candidates' distance to its bones.
pub fn compare_ground_truth(
    rig: &Rig,
    gt: &GroundTruth,
    nodes: Option<&[[f32; 3]]>,
    m: &mut Metrics,
) -> Result<(), RigError> {
    let jg = gt.skeleton.len();
    let f = rig.rest_frame;
    if jg == 0 || gt.joint_positions.len() < (f + 1) * jg {
        return Err(RigError::Input(format!(
            "ground truth has no joint positions for rest frame {f}"
        )));
    }
    let gj: Vec<DVec3> = gt.joint_positions[f * jg..(f + 1) * jg]
        .iter()
        .map(|p| v(*p))
        .collect();
    let gs = metrics::Shape::new(gj, &gt.skeleton.parents);
    let rs = metrics::Shape::new(
        rig.skeleton.rest.iter().map(|p| v(*p)).collect(),
        &rig.skeleton.parents,
    );
    let d = if m.diagonal > 0.0 { m.diagonal } else { 1.0 };
    m.cd_j2j_pct = Some(100.0 * metrics::cd_j2j(&rs, &gs) / d);
    m.cd_j2j_heads_pct = Some(100.0 * metrics::cd_j2j_heads(&rs, &gs) / d);
    m.cd_j2b_pct = Some(100.0 * metrics::cd_j2b(&rs, &gs) / d);
    m.cd_b2b_pct = Some(100.0 * metrics::cd_b2b(&rs, &gs) / d);
    if let Some(n) = nodes {
        let pts: Vec<DVec3> = n.iter().map(|p| v(*p)).collect();
        m.candidates_to_gt_bones_pct = Some(100.0 * metrics::mean_distance_to_bones(&pts, &gs) / d);
    }
    m.gt_moving_joints = Some(gt.moving_joints(1e-4));
    let frames = gt.sequence.frames().min(rig.animation.frames());
    let truth: Vec<Vec<DVec3>> = (0..frames)
        .map(|f| {
            gt.joint_positions[f * jg..(f + 1) * jg]
                .iter()
                .map(|p| v(*p))
                .collect()
        })
        .collect();
    fill_leaf_reach(m, &posed_joints(rig), &truth, &gt.skeleton.parents, d);
    Ok(())
}

/// The rig's joints at every animation frame: each joint where its parent bone carries it
/// (the root where the root's transform does).
pub fn posed_joints(rig: &Rig) -> Vec<Vec<DVec3>> {
    let (bones, _, _, poses) = rig_bones(rig);
    poses
        .iter()
        .map(|p| {
            let g = fit::globals(&bones, p);
            (0..bones.len())
                .map(|j| g[bones.parents[j].unwrap_or(j)].apply(bones.joints[j]))
                .collect()
        })
        .collect()
}

/// Fills `leaf_recall` and `leaf_worst_pct` of `m` from posed rig joints and the truth's, with
/// the radius 5 % of the diagonal `d`.
pub fn fill_leaf_reach(
    m: &mut Metrics,
    rig: &[Vec<DVec3>],
    truth: &[Vec<DVec3>],
    parents: &[Option<usize>],
    d: f64,
) {
    if let Some((recall, worst)) = metrics::leaf_reach(rig, truth, parents, 0.05 * d) {
        m.leaf_recall = Some(recall);
        m.leaf_worst_pct = Some(100.0 * worst / d);
    }
}

#[cfg(test)]
mod tests;
