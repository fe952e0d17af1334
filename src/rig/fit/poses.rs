//! Pose fits over a whole clip: every frame against its neighbours' rotations as a prior,
//! and the fixes that keep the keys interpolating (gauge, hemisphere, continuity).

use super::{globals, pose_from_globals, Bones, FitOptions, Pose, Problem, Weights};
use crate::rig::math::{chordal_mean, Rigid};
use glam::{DQuat, DVec3};
use rayon::prelude::*;

/// Rotation priors per frame: the normalised mean of the two neighbouring frames'
/// rotations (hemisphere-aligned), or the frame's own rotation at the ends of the clip (a
/// one-sided mean would pull the end keys back toward their neighbours).
fn smoothing_priors(poses: &[Pose]) -> Vec<Vec<DQuat>> {
    let t = poses.len();
    (0..t)
        .map(|f| {
            let j = poses[f].local.len();
            (0..j)
                .map(|b| {
                    let own = poses[f].local[b];
                    if f == 0 || f + 1 >= t {
                        return own;
                    }
                    chordal_mean([poses[f - 1].local[b], poses[f + 1].local[b]], own).unwrap_or(own)
                })
                .collect()
        })
        .collect()
}

/// Support below which a bone's rotation is treated as left free by the data: this fraction
/// of the mean weight per bone.
const WEAK_SUPPORT: f64 = 0.02;

/// Fixes the rotations that the data leaves (almost) free, frame by frame, without moving
/// any joint: a bone with almost no weight of its own and children of its own may turn
/// about its segment (about its pivot, if it has zero length) without moving its children's
/// pivots, so per-frame fits leave that turn arbitrary, and the keys spin between frames
/// while the world transforms stay put, which breaks interpolation. Such a bone takes the
/// turn that brings it closest to the mean world rotation of its children; the children's
/// world transforms are kept, so only the bone's own (weak) elements can move.
pub fn canonical_gauge(b: &Bones, w: &Weights, poses: &mut [Pose]) {
    let nb = b.len();
    if nb < 2 || w.is_empty() {
        return;
    }
    let support = w.support(nb);
    let floor = WEAK_SUPPORT * w.len() as f64 / nb as f64;
    let children = b.children();
    let weak: Vec<usize> = (0..nb)
        .rev()
        .filter(|&j| support[j] < floor && !children[j].is_empty())
        .collect();
    if weak.is_empty() {
        return;
    }
    let scale = b
        .joints
        .iter()
        .map(|x| (*x - b.joints[0]).length())
        .fold(0.0, f64::max)
        .max(1e-300);
    poses.par_iter_mut().for_each(|pose| {
        let mut g = globals(b, pose);
        // Children first: a weak bone then follows its already canonical children.
        for &j in &weak {
            let gj = g[j];
            let rel = children[j]
                .iter()
                .map(|&c| (g[c].r * gj.r.inverse()).normalize());
            let Some(r) = chordal_mean(rel, DQuat::IDENTITY) else {
                continue;
            };
            let (p0, p1) = (gj.apply(b.pivot(j)), gj.apply(b.joints[j]));
            let axis = p1 - p0;
            let q = if axis.length() > 1e-9 * scale {
                // Only the twist about the segment keeps the children's pivot in place:
                // the angle maximising <Q, r> for Q = (cos h, sin h axis).
                let ax = axis.normalize();
                let h = ax.dot(DVec3::new(r.x, r.y, r.z)).atan2(r.w);
                DQuat::from_axis_angle(ax, 2.0 * h)
            } else {
                r
            };
            g[j] = Rigid::about(q, p0).mul(&gj);
        }
        *pose = pose_from_globals(b, &g);
    });
}

/// Keeps consecutive quaternions of each bone in the same hemisphere.
pub fn hemisphere_continuity(poses: &mut [Pose]) {
    for f in 1..poses.len() {
        let (a, b) = poses.split_at_mut(f);
        let prev = &a[f - 1];
        for (q, p) in b[0].local.iter_mut().zip(&prev.local) {
            if q.dot(*p) < 0.0 {
                *q = -*q;
            }
        }
    }
}

/// Fits poses for every frame in `targets` with fixed weights (parallel over frames).
pub fn fit_poses(
    pb: &Problem,
    targets: &[&[[f32; 3]]],
    init: &[Pose],
    o: &FitOptions,
) -> Vec<Pose> {
    let priors = smoothing_priors(init);
    let mut poses: Vec<Pose> = targets
        .par_iter()
        .zip(init.par_iter())
        .zip(priors.par_iter())
        .map(|((tgt, p0), pr)| pb.fit_frame(tgt, p0, pr, o.smooth, o.sweeps, o.gn_iters))
        .collect();
    hemisphere_continuity(&mut poses);
    poses
}

/// Key step (radians) of any bone between neighbouring frames above which a frame is
/// suspected of sitting at another point of a gauge freedom than its predecessor.
const SPIN_JUMP: f64 = 1.5;

/// Re-fits, in frame order, each frame whose keys jump by more than `SPIN_JUMP` (1.5 rad)
/// from its predecessor: Levenberg-Marquardt only (the block sweeps are data-determined and would
/// land on the same point), started from the predecessor's pose, kept when its error is
/// within `tol` (relative) of the frame's own fit. Among the near-equal solutions the data
/// allows (a weak bone's turn and its children's counter-turn) this picks the one
/// continuous with the previous frame, so keys interpolate; ordinary fast motion that the
/// data does determine keeps its own fit.
pub fn continuity_pass(pb: &Problem, targets: &[&[[f32; 3]]], poses: &mut [Pose], tol: f64) {
    let sse = |p: &Pose, t: &[[f32; 3]]| Problem::sse(&pb.predict(&globals(pb.bones, p)), t);
    for f in 1..poses.len().min(targets.len()) {
        let jump = poses[f]
            .local
            .iter()
            .zip(&poses[f - 1].local)
            .map(|(a, b)| a.angle_between(*b))
            .fold(0.0, f64::max);
        if jump < SPIN_JUMP {
            continue;
        }
        let own = sse(&poses[f], targets[f]);
        let prev = poses[f - 1].clone();
        let p = pb.fit_frame(targets[f], &prev, &prev.local, 0.0, 0, CONTINUITY_ITERS);
        if sse(&p, targets[f]) <= own * (1.0 + tol) {
            poses[f] = p;
        }
    }
    hemisphere_continuity(poses);
}

/// Levenberg-Marquardt iterations of a continuity re-fit.
const CONTINUITY_ITERS: usize = 8;
