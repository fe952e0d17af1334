//! The stages of [`super::rig_motion`], in its order: the template frame, the candidate
//! nodes, the skeleton, the structure search on the pose subset (first fit, pivots, splits,
//! merges), the refit on every training frame, the poses under the fixed skeleton, the
//! polish of every element's weights and rest position, the held-out frames, the rig.

use super::fit::{self, Bones, Fit, FitOptions, Pose, Weights};
use super::search::{merge_rounds, split_rounds, Strided};
use super::{candidates, labels, math::v, skeleton, train_frames};
use super::{Metrics, Rig, RigError, RigOptions, RigResult};
use crate::scene::{Animation, Gaussians, Sequence, Skeleton, SparseWeights};
use glam::DVec3;
use rayon::prelude::*;
use std::time::Instant;

/// Wall-clock time of a run and of each of its steps.
pub(super) struct Clock {
    start: Instant,
    lap: Instant,
    steps: Vec<(String, f64)>,
}

impl Clock {
    /// Starts the run and its first step.
    pub(super) fn start() -> Clock {
        Clock {
            start: Instant::now(),
            lap: Instant::now(),
            steps: Vec::new(),
        }
    }

    /// Ends the step `name` (the next one starts).
    pub(super) fn lap(&mut self, name: &str) {
        self.steps
            .push((name.to_string(), self.lap.elapsed().as_secs_f64()));
        self.lap = Instant::now();
    }
}

/// Refuses input that breaks a rule: an invalid or empty motion, candidate nodes over other
/// frames, labels or Gaussians that do not match in number.
pub(super) fn check_input(
    seq: &Sequence,
    nodes: Option<&Sequence>,
    labels: Option<&[u32]>,
    gaussians: Option<&Gaussians>,
) -> Result<(), RigError> {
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
    if let Some(g) = gaussians {
        if g.len() != seq.n {
            return Err(RigError::Input(format!(
                "{} Gaussians for {} elements",
                g.len(),
                seq.n
            )));
        }
    }
    Ok(())
}

/// The frames of `seq` a run fits and its template (rest) frame among them.
pub(super) struct Template {
    /// The fitted frames (the others are held out).
    pub(super) train: Vec<usize>,
    /// The fitted frames as a sequence.
    train_seq: Sequence,
    /// The template frame's index in `train`.
    tpl_train: usize,
    /// The template frame's index in the capture.
    rest_frame: usize,
    /// Every element at the template frame.
    pub(super) rest: Vec<DVec3>,
    /// The template frame's bounding-box diagonal (1 if it is zero): the scene scale.
    scale: f64,
}

impl Template {
    /// The fitted frames of `seq` (every `holdout_every`-th held out) and the template frame.
    pub(super) fn new(seq: &Sequence, holdout_every: usize) -> Template {
        let t_all = seq.frames();
        let train = train_frames(t_all, holdout_every);
        let train_seq = sub_sequence(seq, &train);
        let tpl_train = skeleton::template_frame(&train_seq);
        let rest_frame = train[tpl_train];
        let rest: Vec<DVec3> = seq.frame(rest_frame).iter().map(|p| v(*p)).collect();
        let diag = crate::scene::bbox_diagonal(seq.frame(rest_frame)) as f64;
        let scale = if diag > 0.0 { diag } else { 1.0 };
        Template {
            train,
            train_seq,
            tpl_train,
            rest_frame,
            rest,
            scale,
        }
    }

    /// Candidate nodes over the fitted frames (the caller's `nodes`, or medial nodes
    /// contracted from the elements) and where they are at the template frame.
    pub(super) fn candidates(
        &self,
        nodes: Option<&Sequence>,
        o: &RigOptions,
    ) -> (skeleton::Tracks, Vec<[f32; 3]>) {
        let tracks = match nodes {
            Some(nd) => skeleton::Tracks::from_sequence(&sub_sequence(nd, &self.train)),
            None => candidates::contract(&self.train_seq, self.tpl_train, &o.contract),
        };
        let node_rest: Vec<[f32; 3]> = (0..tracks.len())
            .map(|i| tracks.at(i, self.tpl_train).as_vec3().to_array())
            .collect();
        (tracks, node_rest)
    }

    /// The RigGS skeleton of the candidates at the template frame (`labels`, one per
    /// candidate, enable symmetry enhancement); one root at the elements' centroid when it
    /// has no joint.
    pub(super) fn skeleton(
        &self,
        tracks: &skeleton::Tracks,
        labels: Option<&[u32]>,
        o: &RigOptions,
    ) -> Bones {
        let (tpl_train, rest) = (self.tpl_train, &self.rest);
        // Without part labels, labels from motion clusters drive the symmetry step.
        let derived = (labels.is_none() && o.motion_labels)
            .then(|| labels::motion_labels(tracks, labels::MOTION_CLUSTERS));
        let sk = skeleton::build(
            tracks,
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
        bones
    }
}

/// A run from its first fit on: the skeleton and its fit as the stages change them. The
/// stages that hand the skeleton or the fit on by value (to [`split_rounds`],
/// [`merge_rounds`], [`Strided::unstride`]) take the run by value; the others change it in
/// place.
pub(super) struct Run<'a> {
    seq: &'a Sequence,
    o: &'a RigOptions,
    tpl: &'a Template,
    /// The elements the poses are fitted on.
    sub: &'a Subset,
    /// The fitted frames restricted to `sub`.
    targets: &'a [&'a [[f32; 3]]],
    /// The frames of `targets` the structure search sees.
    search: Strided<'a>,
    /// `o` with the structure search's Levenberg-Marquardt iterations.
    so: RigOptions,
    /// Joints of the skeleton the search started from.
    joints_before_merge: usize,
    /// The skeleton.
    bones: Bones,
    /// The fit: of `sub` on the search's frames, then (from [`Self::refit_all_frames`]) on
    /// every fitted frame, then (from [`Self::polish`]) of every element, and (from
    /// [`Self::held_out`]) with a pose for every frame of the capture.
    st: Fit,
    /// RMSE of `st` on the search's frames, for the pivots and splits (the merges set their
    /// own limit).
    err: f64,
}

impl<'a> Run<'a> {
    /// The first fit of `bones` on the structure search's frames of `targets` (the fitted
    /// frames of `tpl`, restricted to the pose subset `sub`).
    pub(super) fn first_fit(
        seq: &'a Sequence,
        o: &'a RigOptions,
        tpl: &'a Template,
        sub: &'a Subset,
        targets: &'a [&'a [[f32; 3]]],
        bones: Bones,
    ) -> Self {
        // The structure search (fit, pivots, splits, merges) sees every SEARCH_STRIDE-th frame,
        // keeping MIN_SEARCH_FRAMES (neighbouring frames say nearly the same about where bones
        // bend and which move together); one full refit brings back the others.
        let search = Strided::new(targets);
        let ct = &search.targets;
        let so = RigOptions {
            fit: FitOptions {
                gn_iters: o.search_gn_iters,
                ..o.fit.clone()
            },
            ..o.clone()
        };
        let st = fit::fit(&bones, &sub.rest, ct, &so.fit, tpl.scale);
        let err = st.rmse(&bones, ct);
        Run {
            seq,
            o,
            tpl,
            sub,
            targets,
            search,
            so,
            joints_before_merge: bones.len(),
            bones,
            st,
            err,
        }
    }

    /// Pivots from the motion, iterated; each round is kept only when it lowers the error.
    pub(super) fn refine_pivots(mut self) -> Self {
        let (so, ct, scale) = (&self.so, &self.search.targets, self.tpl.scale);
        if so.refine_joints && self.bones.len() > 1 {
            for _ in 0..so.refine_rounds {
                let refined = fit::refine_joints(&self.bones, &self.st.rest, &self.st.w, ct);
                let s2 = fit::fit_warm(
                    &refined,
                    &self.sub.rest,
                    ct,
                    &so.fit,
                    scale,
                    self.st.clone(),
                    so.refine_iters,
                );
                let e2 = s2.rmse(&refined, ct);
                if e2 >= self.err {
                    break;
                }
                (self.bones, self.st, self.err) = (refined, s2, e2);
            }
        }
        self
    }

    /// Splits of the worst-fitting bones (see [`split_rounds`]).
    pub(super) fn split(mut self) -> Self {
        if self.so.split_rounds > 0 && self.bones.len() > 1 {
            (self.bones, self.st, self.err) = split_rounds(
                self.bones,
                self.st,
                self.err,
                &self.sub.rest,
                &self.search.targets,
                &self.so,
                self.tpl.scale,
            );
        }
        self
    }

    /// Merges, reattachments and slides within the error limit (see [`merge_rounds`]).
    pub(super) fn merge(mut self) -> Self {
        (self.bones, self.st) = merge_rounds(
            self.bones,
            self.st,
            &self.sub.rest,
            &self.search.targets,
            &self.so,
            self.tpl.scale,
        );
        self
    }

    /// The search's fit on every fitted frame: the poses between the search's frames
    /// interpolated, then a warm refit.
    pub(super) fn refit_all_frames(mut self) -> Self {
        if self.search.stride > 1 {
            let full = self.search.unstride(self.st, self.targets.len());
            self.st = fit::fit_warm(
                &self.bones,
                &self.sub.rest,
                self.targets,
                &self.o.fit,
                self.tpl.scale,
                full,
                self.o.refine_iters,
            );
        }
        self
    }

    /// The fit options once the skeleton is fixed: `o.fit` with the pose prior of
    /// `RigOptions::pose_smooth`.
    fn pose_fit(&self) -> FitOptions {
        FitOptions {
            smooth: self.o.pose_smooth.unwrap_or(self.o.fit.smooth),
            ..self.o.fit.clone()
        }
    }

    /// The poses under the fixed skeleton's prior, their free turns fixed and their keys
    /// made continuous (see [`stabilise`]).
    pub(super) fn settle_poses(&mut self) {
        let pose_fit = self.pose_fit();
        let (targets, st) = (self.targets, &mut self.st);
        let pb = fit::Problem::new(&self.bones, &st.rest, &st.w);
        if pose_fit.smooth != self.o.fit.smooth {
            // Each pass pulls every frame toward its neighbours' previous poses, so a few
            // passes spread the prior over more than one frame.
            for _ in 0..POSE_SMOOTH_PASSES {
                st.poses = fit::fit_poses(&pb, targets, &st.poses, &pose_fit);
            }
        }
        stabilise(&pb, targets, &mut st.poses);
    }

    /// Weights (and rest positions) of every element against the fitted, gauge-fixed poses
    /// (the weights follow the poses, so the gauge fix costs no accuracy).
    pub(super) fn polish(&mut self) {
        let (seq, o, tpl, sub, targets) = (self.seq, self.o, self.tpl, self.sub, self.targets);
        let pose_fit = self.pose_fit();
        let (bones, rest, scale) = (&self.bones, &tpl.rest, tpl.scale);
        let all_targets: Vec<&[[f32; 3]]> = tpl.train.iter().map(|&f| seq.frame(f)).collect();
        let cand = fit::candidates(bones, rest, o.fit.k + o.fit.extra_candidates);
        let mut cur = if sub.idx.len() < rest.len() {
            rest.clone()
        } else {
            std::mem::take(&mut self.st.rest)
        };
        let weights = |cur: &[DVec3], poses: &[Pose], prev: Option<&Weights>| {
            fit::fit_weights(bones, cur, &cand, &all_targets, poses, &o.fit, scale, prev)
        };
        let mut poses = std::mem::take(&mut self.st.poses);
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
                let pb = fit::Problem::new(bones, &rest_sub, &w_sub);
                poses = fit::fit_poses(&pb, targets, &poses, &pose_fit);
                stabilise(&pb, targets, &mut poses);
            }
            cur = fit::fit_rest(bones, rest, &w, &all_targets, &poses);
            w = weights(&cur, &poses, Some(&w));
        }
        self.st = Fit {
            w,
            poses,
            rest: cur,
        };
    }

    /// Poses for the held-out frames: interpolated between the fitted neighbours (for the
    /// held-out error), then fitted directly (same weights) for the rig itself; the keys of
    /// every frame then made continuous.
    pub(super) fn held_out(&mut self) -> HeldOut {
        let (seq, o, sub) = (self.seq, self.o, self.sub);
        let pose_fit = self.pose_fit();
        let (bones, w, rest) = (&self.bones, &self.st.w, &self.st.rest);
        let t_all = seq.frames();
        let w_sub = sub.weights(w);
        let rest_sub = sub.rest_of(rest);
        let pb = fit::Problem::new(bones, &rest_sub, &w_sub);
        let mut all: Vec<Option<Pose>> = vec![None; t_all];
        for (p, &f) in self.st.poses.iter().zip(&self.tpl.train) {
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
            let e = fit::rmse(bones, rest, w, &[seq.frame(f)], std::slice::from_ref(&ip));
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
                        bones,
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
        self.st.poses = full;
        HeldOut {
            sq_sum: held_err,
            frames: held_n,
        }
    }

    /// RMSE of the rig over every frame of the capture.
    /// Tip joints at the ends of the leaf bones (`o.leaf_tips`), in every pose.
    pub(super) fn add_leaf_tips(&mut self) {
        let Some(min) = self.o.leaf_tips else { return };
        let tips =
            super::tips::leaf_tips(&self.bones, &self.st.w, &self.st.rest, min * self.tpl.scale);
        super::tips::add_tips(&mut self.bones, &mut self.st.poses, &tips);
    }

    pub(super) fn rmse(&self) -> f64 {
        let seq = self.seq;
        let every: Vec<&[[f32; 3]]> = (0..seq.frames()).map(|f| seq.frame(f)).collect();
        fit::rmse(
            &self.bones,
            &self.st.rest,
            &self.st.w,
            &every,
            &self.st.poses,
        )
    }

    /// The rig, its metrics (`rmse` over every frame, `held` on the held-out frames, the
    /// step times of `clock`) and the candidate `nodes` at the template frame.
    pub(super) fn finish(
        self,
        rmse: f64,
        held: HeldOut,
        nodes: Vec<[f32; 3]>,
        gaussians: Option<Gaussians>,
        clock: Clock,
    ) -> RigResult {
        let (seq, bones, w, rest, full) = (
            self.seq,
            &self.bones,
            &self.st.w,
            &self.st.rest,
            &self.st.poses,
        );
        let (t_all, rest_frame, scale) = (seq.frames(), self.tpl.rest_frame, self.tpl.scale);
        let (held_err, held_n) = (held.sq_sum, held.frames);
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
            weights: to_sparse(w),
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
            surface: None,
            metres_per_unit: None,
        };
        let metrics = Metrics {
            joints: j,
            sliding_joints: bones.sliding.iter().filter(|s| **s).count(),
            rmse_pct: 100.0 * rmse / scale,
            rmse_heldout_pct: (held_n > 0)
                .then(|| 100.0 * (held_err / held_n as f64).sqrt() / scale),
            seconds: clock.start.elapsed().as_secs_f64(),
            step_seconds: clock.steps,
            elements: seq.n,
            frames: t_all,
            rest_frame,
            joints_before_merge: self.joints_before_merge,
            diagonal: scale,
            ..Metrics::default()
        };
        RigResult {
            rig,
            metrics,
            nodes,
        }
    }
}

/// The held-out frames' error with interpolated poses.
pub(super) struct HeldOut {
    /// Sum over the held-out frames of their squared RMSE.
    sq_sum: f64,
    /// Held-out frames.
    frames: usize,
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
pub(super) struct Subset {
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
    pub(super) fn new(rest: &[DVec3], seq: &Sequence, train: &[usize], max: usize) -> Subset {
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
    pub(super) fn targets(&self) -> Vec<&[[f32; 3]]> {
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

/// The frames `idx` of a sequence as a new sequence.
fn sub_sequence(seq: &Sequence, idx: &[usize]) -> Sequence {
    Sequence {
        times: idx.iter().map(|&f| seq.times[f]).collect(),
        positions: idx.iter().flat_map(|&f| seq.frame(f).to_vec()).collect(),
        n: seq.n,
        faces: seq.faces.clone(),
    }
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
