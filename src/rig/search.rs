//! The structure search on a fitted skeleton: splits of the worst-fitting bones, greedy
//! merges, reattachments and slides within an error limit, each judged by a warm refit, on
//! every `SEARCH_STRIDE`-th fitted frame.

use super::fit::{self, Bones, Pose};
use super::{math, merge, split, RigOptions};
use glam::DVec3;
use rayon::prelude::*;

/// Outer iterations of each warm refit in a split trial.
const SPLIT_ITERS: usize = 3;

/// Pivot refinements (each followed by a warm refit) in a split trial.
const SPLIT_REFINES: usize = 2;

/// Bones split together in one round (the worst-fitting ones); splits that turn out
/// useless are merged away again by the merge rounds that follow.
const SPLIT_BATCH: usize = 3;

/// Splits the worst-fitting bones at their midpoints, `SPLIT_BATCH` per round; each round
/// is refitted, its pivots refined from the motion, and kept only when the error falls by
/// `split_gain` and `split_floor`. A batched trial costs what a single split's does, so
/// batches reach nearly the single splits' error in about half the time (EXPERIMENTS.md).
pub(super) fn split_rounds(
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
pub(super) fn merge_rounds(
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
/// looks at: neighbouring frames repeat each other, so every other one decides the structure
/// as well as all of them, in about two thirds of the time (EXPERIMENTS.md).
const SEARCH_STRIDE: usize = 2;

/// Fewest frames the structure search sees: on short captures every other frame is too few
/// to tell bends from noise, and the skeleton grows spurious joints.
const MIN_SEARCH_FRAMES: usize = 16;

/// Every `stride`-th frame of a capture, and the way back to all of them.
pub(super) struct Strided<'a> {
    /// One frame in this many is seen.
    pub(super) stride: usize,
    /// The frames seen.
    pub(super) targets: Vec<&'a [[f32; 3]]>,
}

impl<'a> Strided<'a> {
    /// Every `SEARCH_STRIDE`-th frame of `targets` (all of them for short captures).
    pub(super) fn new(targets: &[&'a [[f32; 3]]]) -> Self {
        let stride = (targets.len() / MIN_SEARCH_FRAMES).clamp(1, SEARCH_STRIDE);
        Strided {
            stride,
            targets: targets.iter().copied().step_by(stride).collect(),
        }
    }

    /// The fit on all `frames`, the poses between the strided frames interpolated.
    pub(super) fn unstride(&self, cs: fit::Fit, frames: usize) -> fit::Fit {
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
pub(super) fn carry_over(bones: &Bones, st: &fit::Fit, (nb, map, gone): &merge::Merge) -> fit::Fit {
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

/// A reattachment whose first refit ends within this factor of the limit gets a second:
/// a move refitted from hard weights lands well above the limit after one refit and settles
/// below it after two, so a tighter factor refuses moves that were right.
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
    /// first whose refit, with refined pivots, meets the limit is made (a torso hung from an
    /// arm is the typical case: it moves with the bone it turns against).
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
