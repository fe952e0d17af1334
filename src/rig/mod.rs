//! Rigging from motion: skeleton candidates, tree construction (FPS, Prim, prune and
//! merge, Alg. 2 simplification, symmetry), skinning weights and pose fitting.
//!
//! `rig_motion` runs the whole chain on any deforming capture: template frame -> medial
//! candidate nodes (`candidates`, or the caller's nodes) -> RigGS skeleton (`skeleton`) ->
//! alternating pose / weight fit (`fit`) with pivots refined from the motion -> splits of
//! the worst-fitting bones (`split`: joints the medial skeleton missed) -> merge of bones
//! without relative motion and reattachment of parts hung on the wrong branch (`merge`),
//! all of this structure search on every other fitted frame -> final fit on all of them ->
//! poses for the held-out frames.

pub mod candidates;
pub mod fit;
pub mod labels;
pub mod math;
pub mod merge;
pub mod metrics;
mod model;
pub mod plot;
pub mod skeleton;
pub mod split;

pub use model::{Rig, RIG_JSON};

use crate::scene::{Animation, Gaussians, GroundTruth, Sequence, Skeleton, SparseWeights};
use fit::{Bones, FitOptions, Pose};
use glam::DVec3;
use math::v;
use rayon::prelude::*;
use std::time::Instant;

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
    /// smaller gains mostly back, so they only add joints (RiggedFigure: a third split round
    /// added 3 joints for 0.032 -> 0.019 % of the diagonal).
    pub split_floor: f64,
    /// Levenberg-Marquardt iterations per frame in the structure search (the first fit,
    /// pivots, splits, merges); the final refit and the polish use `fit.gn_iters`. Two
    /// leave the search's fits less settled into the current structure, so more splits
    /// pay off (CesiumMan over ten prior strengths: 0.158 -> 0.115 % mean RMSE with 4 split
    /// rounds).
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

/// The frames `idx` of a sequence as a new sequence.
fn sub_sequence(seq: &Sequence, idx: &[usize]) -> Sequence {
    Sequence {
        times: idx.iter().map(|&f| seq.times[f]).collect(),
        positions: idx.iter().flat_map(|&f| seq.frame(f).to_vec()).collect(),
        n: seq.n,
        faces: seq.faces.clone(),
    }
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
    let start = Instant::now();
    let mut steps: Vec<(String, f64)> = Vec::new();
    let mut lap = Instant::now();
    let mut step = |name: &str, lap: &mut Instant| {
        steps.push((name.to_string(), lap.elapsed().as_secs_f64()));
        *lap = Instant::now();
    };
    seq.validate().map_err(|e| RigError::Input(e.to_string()))?;
    if seq.n == 0 || seq.frames() == 0 {
        return Err(RigError::Input(format!(
            "nothing to rig: {} elements x {} frames",
            seq.n,
            seq.frames()
        )));
    }
    if let Some(nd) = nodes {
        nd.validate()
            .map_err(|e| RigError::Input(format!("candidate nodes: {e}")))?;
        if nd.frames() != seq.frames() || nd.n == 0 {
            return Err(RigError::Input(format!(
                "candidate nodes have {} frames x {} nodes, the motion has {} frames",
                nd.frames(),
                nd.n,
                seq.frames()
            )));
        }
        if labels.is_some_and(|l| l.len() != nd.n) {
            return Err(RigError::Input(
                "one label per candidate node is needed".into(),
            ));
        }
    }
    if let Some(g) = &gaussians {
        if g.len() != seq.n {
            return Err(RigError::Input(format!(
                "{} Gaussians for {} elements",
                g.len(),
                seq.n
            )));
        }
    }
    let t_all = seq.frames();
    let train = train_frames(t_all, o.holdout_every);
    let train_seq = sub_sequence(seq, &train);
    let tpl_train = skeleton::template_frame(&train_seq);
    let rest_frame = train[tpl_train];
    let rest: Vec<DVec3> = seq.frame(rest_frame).iter().map(|p| v(*p)).collect();
    let diag = crate::scene::bbox_diagonal(seq.frame(rest_frame)) as f64;
    let scale = if diag > 0.0 { diag } else { 1.0 };
    step("template", &mut lap);

    let tracks = match nodes {
        Some(nd) => skeleton::Tracks::from_sequence(&sub_sequence(nd, &train)),
        None => candidates::contract(&train_seq, tpl_train, &o.contract),
    };
    let node_rest: Vec<[f32; 3]> = (0..tracks.len())
        .map(|i| tracks.at(i, tpl_train).as_vec3().to_array())
        .collect();
    step("candidates", &mut lap);
    // Without part labels, labels from motion clusters drive the symmetry step.
    let derived = (labels.is_none() && o.motion_labels)
        .then(|| labels::motion_labels(&tracks, labels::MOTION_CLUSTERS));
    let sk = skeleton::build(
        &tracks,
        tpl_train,
        labels.or(derived.as_deref()),
        &o.skeleton,
    );
    let mut bones = Bones::new(
        sk.parents.clone(),
        (0..sk.joints.len())
            .map(|j| sk.joints.at(j, tpl_train))
            .collect(),
    );
    if bones.is_empty() {
        bones = Bones::new(
            vec![None],
            vec![rest.iter().copied().sum::<DVec3>() / rest.len() as f64],
        );
    }
    let joints_before_merge = bones.len();
    step("skeleton", &mut lap);

    // Poses (and the weights they need) are fitted on a spread subset of the elements;
    // the weights of all elements are solved once at the end against those poses.
    let sub = Subset::new(&rest, seq, &train, o.fit.pose_elements);
    let targets = sub.targets();
    // The structure search (fit, pivots, splits, merges) sees every SEARCH_STRIDE-th frame,
    // keeping MIN_SEARCH_FRAMES (neighbouring frames say nearly the same about where bones
    // bend and which move together); one full refit brings back the others.
    let search = Strided::new(&targets);
    let ct = &search.targets;
    let so = &RigOptions {
        fit: FitOptions {
            gn_iters: o.search_gn_iters,
            ..o.fit.clone()
        },
        ..o.clone()
    };
    let mut st = fit::fit(&bones, &sub.rest, ct, &so.fit, scale);
    let mut err = st.rmse(&bones, ct);
    if so.refine_joints && bones.len() > 1 {
        // Pivots from the motion, iterated; each round is kept only when it lowers the error.
        for _ in 0..so.refine_rounds {
            let refined = fit::refine_joints(&bones, &st.rest, &st.w, ct);
            let s2 = fit::fit_warm(
                &refined,
                &sub.rest,
                ct,
                &so.fit,
                scale,
                st.clone(),
                so.refine_iters,
            );
            let e2 = s2.rmse(&refined, ct);
            if e2 >= err {
                break;
            }
            (bones, st, err) = (refined, s2, e2);
        }
    }
    if so.split_rounds > 0 && bones.len() > 1 {
        (bones, st, _) = split_rounds(bones, st, err, &sub.rest, ct, so, scale);
    }
    step("fit", &mut lap);
    (bones, st) = merge_rounds(bones, st, &sub.rest, ct, so, scale);
    if search.stride > 1 {
        let full = search.unstride(st, targets.len());
        st = fit::fit_warm(
            &bones,
            &sub.rest,
            &targets,
            &o.fit,
            scale,
            full,
            o.refine_iters,
        );
    }
    let mut poses = st.poses;
    let pose_fit = FitOptions {
        smooth: o.pose_smooth.unwrap_or(o.fit.smooth),
        ..o.fit.clone()
    };
    let pb = fit::Problem::new(&bones, &st.rest, &st.w);
    if pose_fit.smooth != o.fit.smooth {
        // Each pass pulls every frame toward its neighbours' previous poses, so a few
        // passes spread the prior over more than one frame.
        for _ in 0..POSE_SMOOTH_PASSES {
            poses = fit::fit_poses(&pb, &targets, &poses, &pose_fit);
        }
    }
    stabilise(&pb, &targets, &mut poses);
    // Weights (and rest positions) of every element against the fitted, gauge-fixed poses
    // (the weights follow the poses, so the gauge fix costs no accuracy).
    let (w, rest) = {
        let all_targets: Vec<&[[f32; 3]]> = train.iter().map(|&f| seq.frame(f)).collect();
        let cand = fit::candidates(&bones, &rest, o.fit.k + o.fit.extra_candidates);
        let mut cur = if sub.idx.len() < rest.len() {
            rest.clone()
        } else {
            st.rest
        };
        let weights = |cur: &[DVec3], poses: &[Pose], prev: Option<&fit::Weights>| {
            fit::fit_weights(&bones, cur, &cand, &all_targets, poses, &o.fit, scale, prev)
        };
        let mut w = weights(&cur, &poses, None);
        // The polish: LBS from one sampled frame cannot reproduce the others exactly (the
        // blended transform of an element is not a rigid one), so the rest shape is solved
        // too, now that the skeleton is fixed; the poses follow it on the subset.
        let rounds = if o.fit.solve_rest {
            o.polish_rounds.max(1)
        } else {
            o.polish_rounds
        };
        for r in 0..rounds {
            if r > 0 {
                let rest_sub = sub.rest_of(&cur);
                let w_sub = sub.weights(&w);
                let pb = fit::Problem::new(&bones, &rest_sub, &w_sub);
                poses = fit::fit_poses(&pb, &targets, &poses, &pose_fit);
                stabilise(&pb, &targets, &mut poses);
            }
            cur = fit::fit_rest(&bones, &rest, &w, &all_targets, &poses);
            w = weights(&cur, &poses, Some(&w));
        }
        (w, cur)
    };
    step("merge+refit", &mut lap);

    // Held-out frames: poses interpolated between the fitted neighbours, then fitted
    // directly (same weights) for the rig itself.
    let w_sub = sub.weights(&w);
    let rest_sub = sub.rest_of(&rest);
    let pb = fit::Problem::new(&bones, &rest_sub, &w_sub);
    let mut all: Vec<Option<Pose>> = vec![None; t_all];
    for (p, &f) in poses.iter().zip(&train) {
        all[f] = Some(p.clone());
    }
    // Every frame restricted to the pose subset (held-out fits and the continuity pass).
    let sub_all: Vec<Vec<[f32; 3]>> = (0..t_all).map(|f| sub.frame(seq.frame(f))).collect();
    let sub_refs: Vec<&[[f32; 3]]> = sub_all.iter().map(|f| f.as_slice()).collect();
    let mut held_err = 0.0;
    let mut held_n = 0usize;
    for f in 0..t_all {
        if all[f].is_some() {
            continue;
        }
        let (Some(a), Some(b)) = (
            (0..f).rev().find(|&g| all[g].is_some()),
            (f + 1..t_all).find(|&g| all[g].is_some()),
        ) else {
            continue;
        };
        let (pa, pbp) = (
            all[a].clone().unwrap_or(Pose::identity(bones.len())),
            all[b].clone().unwrap_or(Pose::identity(bones.len())),
        );
        let ip = fit::interpolate(
            &pa,
            &pbp,
            seq.times[a] as f64,
            seq.times[b] as f64,
            seq.times[f] as f64,
        );
        let e = fit::rmse(
            &bones,
            &rest,
            &w,
            &[seq.frame(f)],
            std::slice::from_ref(&ip),
        );
        held_err += e * e;
        held_n += 1;
        // A fast frame's interpolated pose can start the fit in another basin: start from
        // it and from both neighbours, keep the best.
        let target = sub_refs[f];
        let best = [&ip, &pa, &pbp]
            .par_iter()
            .map(|init| {
                let p = pb.fit_frame(
                    target,
                    init,
                    &init.local,
                    pose_fit.smooth,
                    o.fit.sweeps * 2,
                    o.fit.gn_iters,
                );
                let e = fit::rmse(
                    &bones,
                    &rest_sub,
                    &w_sub,
                    &[target],
                    std::slice::from_ref(&p),
                );
                (e, p)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0));
        all[f] = best.map(|(_, p)| p);
    }
    let mut full: Vec<Pose> = all
        .into_iter()
        .map(|p| p.unwrap_or(Pose::identity(bones.len())))
        .collect();
    // Held-out frames were fitted on their own; keep their keys continuous with the rest.
    fit::continuity_pass(&pb, &sub_refs, &mut full, 1e-3);
    let every: Vec<&[[f32; 3]]> = (0..t_all).map(|f| seq.frame(f)).collect();
    let rmse = fit::rmse(&bones, &rest, &w, &every, &full);
    step("heldout+eval", &mut lap);

    let j = bones.len();
    let rest_points: Vec<[f32; 3]> = rest.iter().map(|p| p.as_vec3().to_array()).collect();
    let rig = Rig {
        skeleton: Skeleton {
            names: (0..j).map(|i| format!("joint_{i}")).collect(),
            parents: bones.parents.clone(),
            rest: bones
                .joints
                .iter()
                .map(|p| p.as_vec3().to_array())
                .collect(),
        },
        weights: to_sparse(&w),
        animation: Animation {
            times: seq.times.clone(),
            joints: j,
            rotations: full
                .iter()
                .flat_map(|p| p.local.iter().map(|q| q.as_quat().normalize().to_array()))
                .collect(),
            root_translation: full.iter().map(|p| p.tau.as_vec3().to_array()).collect(),
            slides: if bones.sliding.iter().any(|s| *s) {
                full.iter()
                    .flat_map(|p| p.slide.iter().map(|s| s.as_vec3().to_array()))
                    .collect()
            } else {
                Vec::new()
            },
        },
        rest_points: rest_points.clone(),
        faces: seq.faces.clone(),
        gaussians: gaussians.map(|g| Gaussians {
            positions: rest_points,
            ..g
        }),
        rest_frame,
    };
    let metrics = Metrics {
        joints: j,
        sliding_joints: bones.sliding.iter().filter(|s| **s).count(),
        rmse_pct: 100.0 * rmse / scale,
        rmse_heldout_pct: (held_n > 0).then(|| 100.0 * (held_err / held_n as f64).sqrt() / scale),
        seconds: start.elapsed().as_secs_f64(),
        step_seconds: steps,
        elements: seq.n,
        frames: t_all,
        rest_frame,
        joints_before_merge,
        diagonal: scale,
        ..Metrics::default()
    };
    Ok(RigResult {
        rig,
        metrics,
        nodes: node_rest,
    })
}

/// Pose fits with `RigOptions::pose_smooth` once the skeleton is fixed.
const POSE_SMOOTH_PASSES: usize = 3;

/// Fixes the turns the data leaves free and re-fits frames whose keys jump, so the keys
/// interpolate (see [`fit::canonical_gauge`] and [`fit::continuity_pass`]).
fn stabilise(pb: &fit::Problem, targets: &[&[[f32; 3]]], poses: &mut [Pose]) {
    fit::canonical_gauge(pb.bones, pb.weights, poses);
    fit::continuity_pass(pb, targets, poses, 1e-3);
}

/// The elements the poses are fitted on: all of them, or an even spread when there are more.
struct Subset {
    /// Chosen element indices.
    idx: Vec<usize>,
    /// Their rest positions.
    rest: Vec<DVec3>,
    /// Their positions in the training frames.
    frames: Vec<Vec<[f32; 3]>>,
}

impl Subset {
    /// Every `ceil(n / max)`-th element (element order follows the surface or the
    /// reconstruction's nodes, so a stride spreads the subset over the object).
    fn new(rest: &[DVec3], seq: &Sequence, train: &[usize], max: usize) -> Subset {
        let n = rest.len();
        let stride = if max == 0 { 1 } else { n.div_ceil(max).max(1) };
        let idx: Vec<usize> = (0..n).step_by(stride).collect();
        Subset {
            rest: idx.iter().map(|&i| rest[i]).collect(),
            frames: train
                .iter()
                .map(|&f| {
                    let fr = seq.frame(f);
                    idx.iter().map(|&i| fr[i]).collect()
                })
                .collect(),
            idx,
        }
    }
    /// The training frames restricted to the subset.
    fn targets(&self) -> Vec<&[[f32; 3]]> {
        self.frames.iter().map(|f| f.as_slice()).collect()
    }
    /// One frame restricted to the subset.
    fn frame(&self, frame: &[[f32; 3]]) -> Vec<[f32; 3]> {
        self.idx.iter().map(|&i| frame[i]).collect()
    }
    /// Rest positions of every element restricted to the subset.
    fn rest_of(&self, rest: &[DVec3]) -> Vec<DVec3> {
        self.idx.iter().map(|&i| rest[i]).collect()
    }
    /// Weight rows of the subset.
    fn weights(&self, w: &fit::Weights) -> fit::Weights {
        fit::Weights {
            k: w.k,
            bone: self
                .idx
                .iter()
                .flat_map(|&i| w.bone[i * w.k..(i + 1) * w.k].to_vec())
                .collect(),
            w: self
                .idx
                .iter()
                .flat_map(|&i| w.w[i * w.k..(i + 1) * w.k].to_vec())
                .collect(),
        }
    }
}

/// Outer iterations of each warm refit in a split trial.
const SPLIT_ITERS: usize = 3;

/// Pivot refinements (each followed by a warm refit) in a split trial.
const SPLIT_REFINES: usize = 2;

/// Bones split together in one round (the worst-fitting ones); splits that turn out
/// useless are merged away again by the merge rounds that follow.
const SPLIT_BATCH: usize = 3;

/// Splits the worst-fitting bones at their midpoints, `SPLIT_BATCH` per round; each round
/// is refitted, its pivots refined from the motion, and kept only when the error falls by
/// `split_gain` and `split_floor`. A batched trial costs what a single split's does
/// (CesiumMan: three rounds of three 0.141 % in 9 s, eight single splits 0.130 % in 15 s).
fn split_rounds(
    mut bones: Bones,
    mut st: fit::Fit,
    mut err: f64,
    x0: &[DVec3],
    targets: &[&[[f32; 3]]],
    o: &RigOptions,
    scale: f64,
) -> (Bones, fit::Fit, f64) {
    // A bone needs some elements of its own to be worth splitting.
    let min_elements = (x0.len() / 100).max(4);
    let mut tried = vec![false; bones.len()];
    // Per-bone errors of the current fit; recomputed only when a round was kept.
    let mut per: Vec<(f64, usize)> = Vec::new();
    for _ in 0..o.split_rounds {
        if per.is_empty() {
            let ee = fit::element_errors(&bones, &st.rest, &st.w, targets, &st.poses);
            per = split::bone_errors(&ee, &st, bones.len());
        }
        let mut order: Vec<usize> = (0..bones.len())
            .filter(|&j| !tried[j] && bones.parents[j].is_some() && per[j].1 >= min_elements)
            .collect();
        order.sort_by(|&a, &b| per[b].0.total_cmp(&per[a].0));
        order.truncate(SPLIT_BATCH);
        if order.is_empty() {
            break;
        }
        // Highest index first: a split shifts only the bones after it.
        order.sort_unstable_by(|a, b| b.cmp(a));
        let mut nb = bones.clone();
        let mut s2 = st.clone();
        let mut done = Vec::new();
        for &j in &order {
            tried[j] = true;
            if let Some((b2, f2)) = split::split(&nb, &s2, j, 0.5) {
                (nb, s2) = (b2, f2);
                done.push(j);
            }
        }
        if done.is_empty() {
            continue;
        }
        let mut s3 = fit::fit_warm(&nb, x0, targets, &o.fit, scale, s2, SPLIT_ITERS);
        let mut refined = nb;
        for _ in 0..SPLIT_REFINES {
            refined = fit::refine_joints(&refined, &s3.rest, &s3.w, targets);
            s3 = fit::fit_warm(&refined, x0, targets, &o.fit, scale, s3, SPLIT_ITERS);
        }
        let e3 = s3.rmse(&refined, targets);
        if e3 < err * (1.0 - o.split_gain) && err - e3 > o.split_floor * scale {
            for &j in &done {
                tried.insert(j, false);
                tried[j + 1] = false;
            }
            (bones, st, err) = (refined, s3, e3);
            per.clear();
        }
    }
    (bones, st, err)
}

/// Greedy merging: the structurally allowed merge that raises the error least (or, when none
/// is left, a reattachment), while the error stays within the tolerance of the unmerged fit;
/// then a warm refit, in rounds.
fn merge_rounds(
    mut bones: Bones,
    mut st: fit::Fit,
    x0: &[DVec3],
    targets: &[&[[f32; 3]]],
    o: &RigOptions,
    scale: f64,
) -> (Bones, fit::Fit) {
    let search = MergeSearch {
        limit: st.rmse(&bones, targets) * (1.0 + o.merge_rel) + o.merge_tol * scale,
        x0,
        targets,
        o,
        scale,
    };
    // Rounds of merges, each followed by a warm refit: the refit re-solves bones whose
    // rotation drifted where their support is small, which opens further merges.
    for _ in 0..o.merge_rounds.max(1) {
        let mut merged = false;
        // Single merges first; when none is left, a part hung on the wrong branch may move.
        // Last, a part that slides: the weak chain above it becomes one prismatic joint.
        while let Some((nb, s2)) = search
            .best_merge(&bones, &st)
            .or_else(|| search.reattach(&bones, &st))
            .or_else(|| search.slide(&bones, &st))
        {
            (bones, st) = (nb, s2);
            merged = true;
        }
        if !merged {
            break;
        }
        st = search.refit(&bones, st, o.refine_iters);
    }
    (bones, st)
}

/// Every how many fitted frames the structure search (first fit, pivots, splits, merges)
/// looks at. Against every frame, CesiumMan over ten prior strengths: 0.158 % mean RMSE
/// (0.165), max 0.220 % (0.269), 3.9 s (6.2); the creatures about as accurate, 30-40 % faster.
const SEARCH_STRIDE: usize = 2;

/// Fewest frames the structure search sees: on a 20-frame capture (16 fitted) every other
/// frame left the bending chain of `riggs bench rig` 26 joints and 23 % held-out error (14,
/// 2.7 % with all of them).
const MIN_SEARCH_FRAMES: usize = 16;

/// Every `stride`-th frame of a capture, and the way back to all of them.
struct Strided<'a> {
    stride: usize,
    targets: Vec<&'a [[f32; 3]]>,
}

impl<'a> Strided<'a> {
    /// Every `SEARCH_STRIDE`-th frame of `targets` (all of them for short captures).
    fn new(targets: &[&'a [[f32; 3]]]) -> Self {
        let stride = (targets.len() / MIN_SEARCH_FRAMES).clamp(1, SEARCH_STRIDE);
        Strided {
            stride,
            targets: targets.iter().copied().step_by(stride).collect(),
        }
    }

    /// The fit on all `frames`, the poses between the strided frames interpolated.
    fn unstride(&self, cs: fit::Fit, frames: usize) -> fit::Fit {
        let k = self.stride;
        let poses = (0..frames)
            .map(|f| {
                let (a, r) = (f / k, f % k);
                match cs.poses.get(a + 1) {
                    Some(next) if r > 0 => {
                        fit::interpolate(&cs.poses[a], next, 0.0, k as f64, r as f64)
                    }
                    _ => cs.poses[a.min(cs.poses.len() - 1)].clone(),
                }
            })
            .collect();
        fit::Fit { poses, ..cs }
    }
}

/// What the merge search holds fixed: the error limit, the rest positions and targets of
/// the pose subset, the options and the scene scale.
struct MergeSearch<'a> {
    limit: f64,
    x0: &'a [DVec3],
    targets: &'a [&'a [[f32; 3]]],
    o: &'a RigOptions,
    scale: f64,
}

/// The fit carried over a merge: world transforms of the kept bones, weights on the new bones.
fn carry_over(bones: &Bones, st: &fit::Fit, (nb, map, gone): &merge::Merge) -> fit::Fit {
    fit::Fit {
        poses: remap_poses(bones, nb, map, gone, &st.poses),
        w: merge::remap_weights(&st.w, map),
        rest: st.rest.clone(),
    }
}

/// A bone's support below this fraction of the mean marks it weak (see [`merge::reattach`]).
/// The two-part tube at scene scale 1 ended root -> bones of support 0.2 and 3.1 (mean 48)
/// -> the second part, which 0.05 left in place.
const WEAK_CHAIN_SUPPORT: f64 = 0.1;

/// Reattachments tried per pass, best-ranked first.
const REATTACH_TRIES: usize = 3;

/// A reattachment whose first refit ends within this factor of the limit gets a second
/// (which lowers the error by 1-10 % on CesiumMan, 10-25 % on RiggedFigure). From hard
/// weights RiggedFigure's moves end at 1.2-1.4x after the first (1.03-1.05x from the soft
/// ones); 1.4 instead of 1.12 gave it 4 joints at five of ten prior strengths, not three.
const REATTACH_NEAR: f64 = 1.4;

impl MergeSearch<'_> {
    /// `iters` outer iterations of the warm fit.
    fn refit(&self, b: &Bones, st: fit::Fit, iters: usize) -> fit::Fit {
        fit::fit_warm(b, self.x0, self.targets, &self.o.fit, self.scale, st, iters)
    }

    /// True when the fit stays within the limit.
    fn within(&self, b: &Bones, st: &fit::Fit) -> bool {
        st.rmse(b, self.targets) <= self.limit
    }

    /// The structural merge that raises the error least, if it (after a short refit, and
    /// refined pivots if need be) stays within the limit.
    fn best_merge(&self, bones: &Bones, st: &fit::Fit) -> Option<(Bones, fit::Fit)> {
        // Each candidate's error from the unmerged fit's moments (see `merged_rmse`).
        let pb = fit::Problem::new(bones, &st.rest, &st.w);
        let fms = pb.frames_moments(self.targets);
        let n = bones.len();
        let weak = &weak_bones(&st.w.support(n));
        // Beyond the single-bone merges: a leaf below weak bones folded into a bone that
        // moves with it.
        let folds = fold_targets(bones, st, weak)
            .into_par_iter()
            .filter_map(|(j, a)| merge::fold(bones, j, a, weak));
        let (e, nb, s2) = (0..n)
            .into_par_iter()
            .flat_map_iter(|j| merge::merges_at(bones, j))
            .chain(folds)
            .map(|m| {
                let s2 = carry_over(bones, st, &m);
                (pb.merged_rmse(&fms, &m.0, &s2.poses, &m.1), m.0, s2)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))?;
        if e <= self.limit {
            return Some((nb, s2));
        }
        // Carried-over poses overstate the cost of a merge; a short refit decides.
        let s3 = self.refit(&nb, s2, 1);
        if self.within(&nb, &s3) {
            return Some((nb, s3));
        }
        if !self.o.refine_joints {
            return None;
        }
        // The removed joint may have stood in for a misplaced pivot (a chain of bones with no
        // elements of their own lets the next pivot slide): let the remaining pivots move to
        // where the motion puts them before deciding.
        let nr = fit::refine_joints(&nb, &s3.rest, &s3.w, self.targets);
        if nr.joints == nb.joints {
            return None; // nothing moved: the refit would repeat the one above
        }
        let s4 = self.refit(&nr, s3, 1);
        self.within(&nr, &s4).then_some((nr, s4))
    }
    /// Tries moving parts hung below chains of weak bones to the bone they turn against; the
    /// first whose refit, with refined pivots, meets the limit is made. CesiumMan: 29 -> 27 joints,
    /// 0.119 -> 0.106 %; RiggedFigure 8 -> 5 (its torso hung from an arm).
    fn reattach(&self, bones: &Bones, st: &fit::Fit) -> Option<(Bones, fit::Fit)> {
        let n = bones.len();
        let support = st.w.support(n);
        let weak = weak_bones(&support);
        // Bones hanging from a weak bone, against every strong bone outside their subtree (a
        // weak bone's own motion says nothing), and against a weak root at the chain's top.
        let pairs: Vec<(usize, usize)> = (0..n)
            .filter(|&j| bones.parents[j].is_some_and(|p| weak[p]))
            .flat_map(|j| (0..n).filter(|&a| !weak[a]).map(move |a| (j, a)))
            .collect();
        let g = world_transforms(bones, &st.poses);
        let subtree = subtree_support(bones, &support);
        let children = bones.children();
        let mut cands: Vec<(f64, merge::Merge)> = pairs
            .into_par_iter()
            .chain((0..n).into_par_iter().filter_map(|j| {
                let mut c = bones.parents[j]?;
                while weak[c] && bones.parents[c].is_some() {
                    c = bones.parents[c]?;
                }
                weak[c].then_some((j, c))
            }))
            .filter_map(|(j, a)| {
                let (mut nb, map, gone) = merge::reattach(bones, j, a, &weak)?;
                let (misfit, pivot) = pivot_misfit(&g, j, a, bones.pivot(j));
                // A leaf's joint is no one's pivot yet: put it where the part turns (unless the
                // motion puts that point off the object, as a near translation would).
                if children[a].is_empty() && (pivot - bones.joints[a]).length() <= self.scale {
                    nb.joints[map[a]] = pivot;
                }
                Some((misfit * subtree[j], (nb, map, gone)))
            })
            .collect();
        cands.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, m) in cands.into_iter().take(REATTACH_TRIES) {
            // Soft weights tuned to the old chain make the refit crawl (the two-part tube: 0.0036
            // of the diagonal, 7 % less per iteration); each element on its dominant bone is a
            // set of clean rigid problems again, as at the first fit (0.00001 after one).
            let mut s2 = carry_over(bones, st, &m);
            s2.w = s2.w.hardened();
            let nb = m.0;
            // The part now turns about another joint: pivots from the motion first (the rigid
            // fits they come from need no poses), then up to two refits decide; the second only
            // for a near miss (most misses are far off, and a move needs more settling than a
            // single merge: RiggedFigure's torso ends at 1.03-1.05x the limit after one).
            let nb = if self.o.refine_joints {
                fit::refine_joints(&nb, &s2.rest, &s2.w, self.targets)
            } else {
                nb
            };
            let mut s3 = self.refit(&nb, s2, 1);
            for pass in 0..2 {
                let e = s3.rmse(&nb, self.targets);
                if e <= self.limit {
                    return Some((nb, s3));
                }
                if pass == 1 || e > REATTACH_NEAR * self.limit {
                    break;
                }
                s3 = self.refit(&nb, s3, 1);
            }
        }
        None
    }

    /// Replaces a chain of weak bones above a strong bone by a slide of that bone against
    /// the bone at the chain's top, when the chain's turns together translate the part (no
    /// fixed pivot fits, and the part keeps its orientation against the top bone) and the
    /// refit meets the limit; the best-fitting such move is made. Only tried once no merge
    /// or reattachment is left, so a part that turns about a misplaced pivot keeps a
    /// revolute joint.
    fn slide(&self, bones: &Bones, st: &fit::Fit) -> Option<(Bones, fit::Fit)> {
        let n = bones.len();
        let weak = weak_bones(&st.w.support(n));
        let children = bones.children();
        let g = world_transforms(bones, &st.poses);
        let moves: Vec<(usize, merge::Merge)> = (0..n)
            .filter(|&j| !weak[j] && !bones.slides(j))
            .filter_map(|j| {
                let mut top = bones.parents[j]?;
                let mut chain = 0;
                while weak[top] && children[top].len() == 1 {
                    top = bones.parents[top]?;
                    chain += 1;
                }
                if chain == 0 {
                    return None;
                }
                // A part that turns about some point of the top bone needs no slide, and one
                // that turns against it as well is a chain of hinges, not a slide.
                let (misfit, _) = pivot_misfit(&g, j, top, bones.pivot(j));
                if misfit.sqrt() < SLIDE_MIN * self.scale {
                    return None;
                }
                let rel: Vec<glam::DQuat> = g.iter().map(|f| f[top].r.inverse() * f[j].r).collect();
                let mean = math::chordal_mean(rel.iter().copied(), *rel.first()?)?;
                if rel.iter().any(|q| q.angle_between(mean) > SLIDE_MAX_TURN) {
                    return None;
                }
                // A prismatic joint moves the part along one axis of the top bone: most of
                // the second moment of the pivot's displacement (in the top's frame) lies on
                // one line, where a misplaced ball joint sweeps a patch.
                let c = bones.pivot(j);
                let m = g.iter().fold(glam::DMat3::ZERO, |m, f| {
                    let d = f[top].r.inverse() * (f[j].apply(c) - f[top].apply(c));
                    m + math::outer(d, d)
                });
                let (ev, _) = math::sym_eigen3(m);
                if !(ev[0] >= SLIDE_LINE * (ev[0] + ev[1] + ev[2])) {
                    return None;
                }
                merge::reattach_sliding(bones, j, top, &weak).map(|m| (chain, m))
            })
            .collect();
        // A slide has the three degrees of freedom per frame of one bone's turn: it models
        // less in place of two weak bones or more, and in place of one only when it fits
        // clearly better (the default video quadruped's one weak hip bone became a slide of
        // 0.18 of the diagonal for the same error).
        let now = st.rmse(bones, self.targets);
        moves
            .into_iter()
            .map(|(chain, m)| {
                let s2 = carry_over(bones, st, &m);
                let s3 = self.refit(&m.0, s2, 1);
                let e = s3.rmse(&m.0, self.targets);
                (
                    if chain == 1 && e > SLIDE_GAIN * now {
                        f64::INFINITY
                    } else {
                        e
                    },
                    m.0,
                    s3,
                )
            })
            .filter(|(e, _, _)| *e <= self.limit)
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, b, s)| (b, s))
    }
}

/// Smallest distance, as a fraction of the scene scale, by which a part's best fixed pivot
/// against the bone above its weak chain misses over the frames for the chain to become a
/// slide (below it the part turns about a point, and a revolute joint fits).
const SLIDE_MIN: f64 = 0.01;

/// Largest share of the current error that a slide in place of a single weak bone may leave
/// (in place of two or more, the merge limit decides alone).
const SLIDE_GAIN: f64 = 0.5;

/// Largest turn (radians) of a part against the bone above its weak chain, from the mean
/// over the frames, for the chain to become a slide. From known motion the robot arm's
/// forearm turns up to 0.26 against the bone before its slide (fitting noise of the weak
/// chain), its hand up to 0.88 against the shoulder across the elbow hinge.
const SLIDE_MAX_TURN: f64 = 0.35;

/// Smallest share of a sliding part's squared displacement along its main axis. From known
/// motion: the robot arm's forearm 0.983 at the default prior strength, 0.934-0.943 at the
/// two weakest of the README's ten (its weak chain's turns leave noise); CesiumMan's thigh
/// against its pelvis 0.819 (it turns by up to 0.29 rad, about a ball joint the weak bones
/// misplace), its limbs against the root across hinges 0.827-0.857.
const SLIDE_LINE: f64 = 0.9;

/// Strong bones tried as fold targets per leaf (see [`merge::fold`]).
const FOLD_TARGETS: usize = 2;

/// For each leaf below a weak bone, the `FOLD_TARGETS` strong bones that carry the ends of
/// its segment closest to where it carries them over the frames (scoring every candidate
/// exactly would remap all weights for each).
fn fold_targets(bones: &Bones, st: &fit::Fit, weak: &[bool]) -> Vec<(usize, usize)> {
    let n = bones.len();
    let children = bones.children();
    let leaves: Vec<usize> = (0..n)
        .filter(|&j| children[j].is_empty() && bones.parents[j].is_some_and(|p| weak[p]))
        .collect();
    if leaves.is_empty() {
        return Vec::new();
    }
    let g = world_transforms(bones, &st.poses);
    leaves
        .into_iter()
        .flat_map(|j| {
            let (p0, p1) = bones.segment(j);
            let mut scored: Vec<(f64, usize)> = (0..n)
                .filter(|&a| a != j && !weak[a])
                .map(|a| {
                    let d: f64 = g
                        .iter()
                        .map(|f| {
                            (f[j].apply(p0) - f[a].apply(p0)).length_squared()
                                + (f[j].apply(p1) - f[a].apply(p1)).length_squared()
                        })
                        .sum();
                    (d, a)
                })
                .collect();
            scored.sort_by(|x, y| x.0.total_cmp(&y.0));
            scored.truncate(FOLD_TARGETS);
            scored.into_iter().map(move |(_, a)| (j, a))
        })
        .collect()
}

/// World transforms of every bone in every frame.
fn world_transforms(bones: &Bones, poses: &[Pose]) -> Vec<Vec<math::Rigid>> {
    poses.par_iter().map(|p| fit::globals(bones, p)).collect()
}

/// Bones whose support is below `WEAK_CHAIN_SUPPORT` times the mean.
fn weak_bones(support: &[f64]) -> Vec<bool> {
    let mean = support.iter().sum::<f64>() / support.len() as f64;
    support
        .iter()
        .map(|s| *s < WEAK_CHAIN_SUPPORT * mean)
        .collect()
}

/// Weight of each bone's subtree.
fn subtree_support(b: &Bones, support: &[f64]) -> Vec<f64> {
    let mut s = support.to_vec();
    for j in (0..b.len()).rev() {
        if let Some(p) = b.parents[j] {
            s[p] += s[j];
        }
    }
    s
}

/// The rest point that fits best as a fixed pivot between bones `j` and `a` (nearest `near`
/// along directions the motion leaves free), and the mean squared distance, over the frames,
/// between where the two carry it: zero when j turns against a about a point.
fn pivot_misfit(g: &[Vec<math::Rigid>], j: usize, a: usize, near: DVec3) -> (f64, DVec3) {
    let (mut ata, mut atb) = (glam::DMat3::ZERO, DVec3::ZERO);
    let rows: Vec<(glam::DMat3, DVec3)> = g
        .iter()
        .map(|f| {
            let m = glam::DMat3::from_quat(f[j].r) - glam::DMat3::from_quat(f[a].r);
            (m, f[j].t - f[a].t)
        })
        .collect();
    for (m, d) in &rows {
        ata += m.transpose() * *m;
        atb -= m.transpose() * *d;
    }
    // A hinge leaves its axis free: a small ridge picks the point on it nearest `near`.
    let tr = ata.x_axis.x + ata.y_axis.y + ata.z_axis.z;
    let ridge = 1e-6 * tr + 1e-300;
    let p =
        (ata + glam::DMat3::from_diagonal(DVec3::splat(ridge))).inverse() * (atb + near * ridge);
    let sum: f64 = rows
        .iter()
        .map(|(m, d)| (*m * p + *d).length_squared())
        .sum();
    (sum / g.len().max(1) as f64, p)
}

/// Carries poses over a merge: world transforms of the kept bones stay, locals are re-derived.
fn remap_poses(
    old: &Bones,
    new: &Bones,
    map: &[usize],
    gone: &[usize],
    poses: &[Pose],
) -> Vec<Pose> {
    poses
        .iter()
        .map(|p| {
            let g = fit::globals(old, p);
            let mut ng = vec![math::Rigid::IDENTITY; new.len()];
            for (k, gk) in g.iter().enumerate() {
                if !gone.contains(&k) {
                    ng[map[k]] = *gk;
                }
            }
            fit::pose_from_globals(new, &ng)
        })
        .collect()
}

/// f64 weights to the scene's sparse form (f32, unused slots at joint 0 weight 0).
fn to_sparse(w: &fit::Weights) -> SparseWeights {
    let mut out = SparseWeights {
        k: w.k,
        joints: w.bone.clone(),
        weights: w.w.iter().map(|x| *x as f32).collect(),
    };
    for i in 0..w.len() {
        let row = &mut out.weights[i * w.k..(i + 1) * w.k];
        let s: f32 = row.iter().sum();
        if s > 0.0 {
            row.iter_mut().for_each(|x| *x /= s);
        } else {
            row[0] = 1.0;
        }
        for s in 0..w.k {
            if out.weights[i * w.k + s] == 0.0 {
                out.joints[i * w.k + s] = 0;
            }
        }
    }
    out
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
    Ok(())
}

#[cfg(test)]
mod tests;
