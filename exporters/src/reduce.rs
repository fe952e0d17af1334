//! Keyframe reduction to a position tolerance.
//!
//! The tolerance is in scene units of **position error** of anything the joint moves: a
//! rotation error of theta radians at joint j displaces points at distance r from it by at
//! most theta * r, so a rotation channel gets an angular budget of `tolerance / reach_j`,
//! where `reach_j` is the largest rest distance from joint j to a vertex, splat or joint in
//! its subtree. Translations get the tolerance directly, scales `tolerance / reach_j`.
//!
//! glTF LINEAR rotation is slerp, but Blender evaluates per-component fcurves (nlerp).
//! Between two keys q-angle theta apart the two disagree by up to theta^3 / 31 radians of
//! rotation, so a segment is only accepted when that disagreement also fits the budget,
//! and never when its keys are more than `max_key_angle` apart.

use crate::asset::{Channel, ChannelValues, Clip, SkinnedAsset};
use glam::{DQuat, DVec3};

/// Reduction settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReduceOptions {
    /// Largest position error a removed key may cost, in scene units.
    pub tolerance: f64,
    /// Largest rotation between neighbouring rotation keys, in radians.
    pub max_key_angle: f64,
}

impl Default for ReduceOptions {
    fn default() -> Self {
        ReduceOptions {
            tolerance: 0.0,
            max_key_angle: 0.5,
        }
    }
}

/// What a reduction did.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ReduceReport {
    /// Keys before, over all channels.
    pub keys_before: usize,
    /// Keys after.
    pub keys_after: usize,
    /// Channels dropped because they never leave the rest value.
    pub channels_dropped: usize,
    /// Largest position error at the removed keys' times, in scene units (estimate
    /// through each joint's reach).
    pub max_error: f64,
}

impl ReduceReport {
    /// Keys removed.
    pub fn removed(&self) -> usize {
        self.keys_before - self.keys_after
    }
}

/// Reduces every clip of `asset` in place.
pub fn reduce(asset: &mut SkinnedAsset, opts: &ReduceOptions) -> ReduceReport {
    let reach = reaches(asset);
    let mut rep = ReduceReport::default();
    let clips = std::mem::take(&mut asset.clips);
    asset.clips = clips
        .iter()
        .map(|c| reduce_clip(asset, c, &reach, opts, &mut rep))
        .collect();
    rep
}

fn reduce_clip(
    asset: &SkinnedAsset,
    clip: &Clip,
    reach: &[f64],
    opts: &ReduceOptions,
    rep: &mut ReduceReport,
) -> Clip {
    let mut channels = Vec::new();
    for c in &clip.channels {
        rep.keys_before += c.times.len();
        let rest = asset
            .joints
            .get(c.joint)
            .map(|j| j.rest)
            .unwrap_or_default();
        let r = reach.get(c.joint).copied().unwrap_or(1.0).max(1e-9);
        let (vals, err_scale, still) = match &c.values {
            ChannelValues::Translation(v) => (
                Vals::Lin(v.iter().map(|x| d3(*x)).collect()),
                1.0,
                d3(rest.translation),
            ),
            ChannelValues::Scale(v) => (
                Vals::Lin(v.iter().map(|x| d3(*x)).collect()),
                r,
                d3(rest.scale),
            ),
            ChannelValues::Rotation(v) => {
                let mut q: Vec<[f32; 4]> = v.clone();
                crate::glb::hemisphere(&mut q);
                let rq = dq(rest.rotation);
                let qs: Vec<DQuat> = q.iter().map(|x| dq(*x)).collect();
                let still = qs.iter().all(|x| {
                    2.0 * x.dot(rq).abs().min(1.0).acos() * r <= opts.tolerance.max(1e-12)
                });
                if still {
                    rep.channels_dropped += 1;
                    rep.max_error = rep.max_error.max(
                        qs.iter()
                            .map(|x| 2.0 * x.dot(rq).abs().min(1.0).acos() * r)
                            .fold(0.0, f64::max),
                    );
                    continue;
                }
                (Vals::Rot(qs), r, DVec3::ZERO)
            }
        };
        if let Vals::Lin(v) = &vals {
            let dev = v
                .iter()
                .map(|x| (*x - still).length() * err_scale)
                .fold(0.0, f64::max);
            if dev <= opts.tolerance.max(1e-12) {
                rep.channels_dropped += 1;
                rep.max_error = rep.max_error.max(dev);
                continue;
            }
        }
        let (keep, err) = select_keys(&c.times, &vals, err_scale, opts);
        rep.max_error = rep.max_error.max(err);
        rep.keys_after += keep.len();
        let times: Vec<f32> = keep.iter().map(|&i| c.times[i]).collect();
        let values = match (&c.values, &vals) {
            (ChannelValues::Rotation(_), Vals::Rot(q)) => ChannelValues::Rotation(
                keep.iter()
                    .map(|&i| [q[i].x as f32, q[i].y as f32, q[i].z as f32, q[i].w as f32])
                    .collect(),
            ),
            (ChannelValues::Translation(v), _) => {
                ChannelValues::Translation(keep.iter().map(|&i| v[i]).collect())
            }
            (ChannelValues::Scale(v), _) => {
                ChannelValues::Scale(keep.iter().map(|&i| v[i]).collect())
            }
            (ChannelValues::Rotation(v), _) => {
                ChannelValues::Rotation(keep.iter().map(|&i| v[i]).collect())
            }
        };
        channels.push(Channel {
            joint: c.joint,
            times,
            values,
        });
    }
    // A clip that lost every channel keeps its first one's end keys, so its length survives.
    if channels.is_empty() {
        if let Some(c) = clip.channels.first() {
            let last = c.times.len() - 1;
            let pick = |v: &ChannelValues| match v {
                ChannelValues::Translation(x) => ChannelValues::Translation(vec![x[0], x[last]]),
                ChannelValues::Scale(x) => ChannelValues::Scale(vec![x[0], x[last]]),
                ChannelValues::Rotation(x) => ChannelValues::Rotation(vec![x[0], x[last]]),
            };
            if last > 0 {
                rep.channels_dropped -= 1;
                rep.keys_after += 2;
                channels.push(Channel {
                    joint: c.joint,
                    times: vec![c.times[0], c.times[last]],
                    values: pick(&c.values),
                });
            }
        }
    }
    Clip {
        name: clip.name.clone(),
        channels,
        morph_weights: clip.morph_weights.clone(),
    }
}

enum Vals {
    Lin(Vec<DVec3>),
    Rot(Vec<DQuat>),
}

/// Greedy segment growth: from each kept key, extend to the farthest key such that every
/// key in between is reproduced within the budget. Returns kept indices and the worst error.
fn select_keys(times: &[f32], vals: &Vals, scale: f64, opts: &ReduceOptions) -> (Vec<usize>, f64) {
    let n = times.len();
    if n <= 2 {
        return ((0..n).collect(), 0.0);
    }
    let tol = opts.tolerance.max(1e-9);
    let mut keep = vec![0];
    let mut worst = 0.0f64;
    let mut start = 0;
    while start < n - 1 {
        let mut best = start + 1;
        let mut best_err = 0.0;
        for end in start + 2..n {
            let Some(e) = segment_error(times, vals, start, end, scale, opts) else {
                break;
            };
            if e > tol {
                break;
            }
            best = end;
            best_err = e;
        }
        worst = worst.max(best_err);
        keep.push(best);
        start = best;
    }
    (keep, worst)
}

/// Largest error of keys strictly between `a` and `b` when interpolated from them, in
/// scene units; None when the segment breaks the angle bound.
fn segment_error(
    times: &[f32],
    vals: &Vals,
    a: usize,
    b: usize,
    scale: f64,
    opts: &ReduceOptions,
) -> Option<f64> {
    let span = (times[b] - times[a]) as f64;
    let mut worst = 0.0f64;
    match vals {
        Vals::Lin(v) => {
            for i in a + 1..b {
                let u = (times[i] - times[a]) as f64 / span;
                worst = worst.max((v[a].lerp(v[b], u) - v[i]).length() * scale);
            }
        }
        Vals::Rot(q) => {
            let half = q[a].dot(q[b]).abs().min(1.0).acos();
            if 2.0 * half > opts.max_key_angle {
                return None;
            }
            let nlerp_gap = half.powi(3) / 31.0 * scale;
            for i in a + 1..b {
                let u = (times[i] - times[a]) as f64 / span;
                let s = q[a].slerp(q[b], u);
                worst = worst.max(2.0 * s.dot(q[i]).abs().min(1.0).acos() * scale);
            }
            worst += nlerp_gap;
        }
    }
    Some(worst)
}

/// Rest distance from each joint to the farthest element or joint it moves.
pub fn reaches(asset: &SkinnedAsset) -> Vec<f64> {
    let nj = asset.joints.len();
    let heads: Vec<DVec3> = asset
        .rest_world()
        .iter()
        .map(|m| m.w_axis.truncate())
        .collect();
    let mut lo = vec![DVec3::splat(f64::INFINITY); nj];
    let mut hi = vec![DVec3::splat(f64::NEG_INFINITY); nj];
    let mut add = |j: usize, p: DVec3| {
        lo[j] = lo[j].min(p);
        hi[j] = hi[j].max(p);
    };
    for (j, h) in heads.iter().enumerate() {
        add(j, *h);
    }
    let sets = asset
        .mesh
        .iter()
        .map(|m| (&m.positions, &m.influences))
        .chain(asset.splats.iter().map(|s| (&s.positions, &s.influences)));
    for (pos, inf) in sets {
        for (i, p) in pos.iter().enumerate() {
            for s in 0..inf.k {
                let j = inf.joints[i * inf.k + s] as usize;
                if inf.weights[i * inf.k + s] > 0.0 && j < nj {
                    add(j, d3(*p));
                }
            }
        }
    }
    // Children come after parents: fold each box into its parent, last to first.
    for j in (0..nj).rev() {
        if let Some(p) = asset.joints[j].parent.filter(|&p| p < j) {
            lo[p] = lo[p].min(lo[j]);
            hi[p] = hi[p].max(hi[j]);
        }
    }
    (0..nj)
        .map(|j| {
            let d = (heads[j] - lo[j]).abs().max((hi[j] - heads[j]).abs());
            d.length()
        })
        .collect()
}

fn d3(v: [f32; 3]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

fn dq(q: [f32; 4]) -> DQuat {
    DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::bending_cylinder;

    fn max_point_error(a: &SkinnedAsset, b: &SkinnedAsset) -> f64 {
        let mut worst = 0.0f64;
        for k in 0..=50 {
            let t = k as f32 / 50.0;
            let pa = a.skinned_mesh(&a.clips[0], t);
            let pb = b.skinned_mesh(&b.clips[0], t);
            for (x, y) in pa.iter().zip(&pb) {
                worst = worst.max((d3(*x) - d3(*y)).length());
            }
        }
        worst
    }

    #[test]
    fn linear_motion_collapses_to_end_keys_within_tolerance() {
        let a = bending_cylinder();
        let mut b = a.clone();
        let rep = reduce(
            &mut b,
            &ReduceOptions {
                tolerance: 1e-2,
                max_key_angle: 2.0,
            },
        );
        // Linear root motion needs its 2 end keys; the uniform bend is exact under slerp
        // but the nlerp bound (reach 1.04) allows only 8 of its 10 steps per segment: 3 keys.
        assert_eq!(rep.keys_before, 22);
        assert_eq!(rep.keys_after, 5);
        assert_eq!(rep.removed(), 17);
        assert!(rep.max_error <= 1e-2);
        assert!(max_point_error(&a, &b) < 1e-5);
    }

    #[test]
    fn angle_bound_keeps_keys_apart() {
        let a = bending_cylinder();
        let mut b = a.clone();
        // The bend turns 90 degrees over the clip; 0.3 rad between keys needs >= 6 keys.
        reduce(
            &mut b,
            &ReduceOptions {
                tolerance: 1e-3,
                max_key_angle: 0.3,
            },
        );
        let rot = b.clips[0]
            .channels
            .iter()
            .find(|c| matches!(c.values, ChannelValues::Rotation(_)))
            .unwrap();
        assert!(rot.times.len() >= 6, "{}", rot.times.len());
    }

    #[test]
    fn error_stays_within_tolerance_on_curved_motion() {
        let mut a = bending_cylinder();
        if let ChannelValues::Rotation(v) = &mut a.clips[0].channels[0].values {
            for (i, q) in v.iter_mut().enumerate() {
                let h = 0.4 * (i as f32 * 0.9).sin();
                *q = [0.0, 0.0, h.sin(), h.cos()];
            }
        }
        let mut b = a.clone();
        let tol = 0.01;
        let rep = reduce(
            &mut b,
            &ReduceOptions {
                tolerance: tol,
                max_key_angle: 2.0,
            },
        );
        assert!(rep.removed() > 0);
        assert!(rep.max_error <= tol);
        // Measured at the original keys the mesh error is within the tolerance.
        let mut worst = 0.0f64;
        for k in 0..11 {
            let t = k as f32 / 10.0;
            for (x, y) in a
                .skinned_mesh(&a.clips[0], t)
                .iter()
                .zip(&b.skinned_mesh(&b.clips[0], t))
            {
                worst = worst.max((d3(*x) - d3(*y)).length());
            }
        }
        assert!(worst <= tol * 1.01, "{worst}");
    }

    #[test]
    fn still_channels_are_dropped_but_the_clip_keeps_its_length() {
        let mut a = bending_cylinder();
        for c in &mut a.clips[0].channels {
            match &mut c.values {
                ChannelValues::Rotation(v) => v.iter_mut().for_each(|q| *q = [0.0, 0.0, 0.0, 1.0]),
                ChannelValues::Translation(v) => v.iter_mut().for_each(|t| *t = [0.0; 3]),
                ChannelValues::Scale(_) => {}
            }
        }
        let rep = reduce(&mut a, &ReduceOptions::default());
        assert_eq!(rep.channels_dropped, 1);
        assert_eq!(a.clips[0].range(), Some((0.0, 1.0)));
        assert_eq!(crate::check(&a), Ok(()));
    }

    #[test]
    fn reach_covers_the_subtree() {
        let r = reaches(&bending_cylinder());
        // Root at the origin reaches the top ring (y = 2, radius 0.2).
        assert!((r[0] - (2.0f64.powi(2) + 0.2f64.powi(2) * 2.0).sqrt()).abs() < 1e-3);
        assert!(r[1] < r[0]);
    }
}
