//! The pose solver against its own sums element by element and finite differences, and
//! poses over whole clips: long chains, half turns, free twists, the temporal prior.

use super::{bending_poses, frames_of, hard_weights, skin_rigid, tube, tube_sequence};
use crate::rig::fit::{self, globals, Bones, FitOptions, Pose};
use crate::scene::Sequence;
use glam::{DQuat, DVec3};

#[test]
fn two_bone_tube_is_fitted_to_float_precision() {
    let (b, pts, bone) = tube(2, 1.0, 0.15, 8, 12);
    let poses = bending_poses(b.len(), 20, 0.8);
    let seq = skin_rigid(&b, &pts, &bone, &poses, 1.0 / 24.0);
    let f = fit::fit(&b, &pts, &frames_of(&seq), &FitOptions::default(), 2.0);
    let e = f.rmse(&b, &frames_of(&seq));
    eprintln!("two-bone rmse {e}");
    assert!(e < 1e-4, "rmse {e}");
}

/// The world transforms `g` stepped by +h and -h along parameter `p` of the pose problem.
fn stepped(
    pb: &fit::Problem,
    g: &[crate::rig::math::Rigid],
    np: usize,
    p: usize,
    h: f64,
) -> (Vec<crate::rig::math::Rigid>, Vec<crate::rig::math::Rigid>) {
    let mut step = vec![0.0; np];
    let mut out = [g.to_vec(), g.to_vec()];
    for (sign, gs) in [1.0, -1.0].into_iter().zip(out.iter_mut()) {
        step[p] = sign * h;
        pb.apply_step(gs, &step);
    }
    let [gp, gm] = out;
    (gp, gm)
}

#[test]
fn gauss_newton_gradient_matches_finite_differences() {
    let (b, pts, bone) = tube(3, 1.0, 0.15, 3, 6);
    let poses = bending_poses(b.len(), 3, 0.6);
    let seq = skin_rigid(&b, &pts, &bone, &poses, 0.1);
    let cand = fit::candidates(&b, &pts, 3);
    let w = fit::rbf_weights(&cand, 3);
    let pb = fit::Problem::new(&b, &pts, &w);
    let g = globals(&b, &bending_poses(b.len(), 3, 0.2)[1]);
    let target = seq.frame(2);
    let sse = |g: &[crate::rig::math::Rigid]| -> f64 {
        (0..pts.len())
            .map(|i| (w.skin(i, pts[i], g) - crate::rig::math::v(target[i])).length_squared())
            .sum()
    };
    let (_, jte) = pb.normal_equations(target, &g);
    let np = jte.len();
    let h = 1e-6;
    for p in 0..np {
        let (gp, gm) = stepped(&pb, &g, np, p, h);
        let fd = (sse(&gp) - sse(&gm)) / (2.0 * h) * 0.5;
        assert!(
            (fd - jte[p]).abs() < 1e-5 * (1.0 + fd.abs()),
            "parameter {p}: finite difference {fd}, analytic {}",
            jte[p]
        );
    }
}

#[test]
fn normal_equations_match_a_finite_difference_jacobian_on_a_branching_tree() {
    normal_equations_match_finite_differences(&[]);
}

#[test]
fn normal_equations_match_finite_differences_with_sliding_bones() {
    // The arm's tip and the branch's end slide: their subtrees' translations are unknowns too.
    normal_equations_match_finite_differences(&[2, 4]);
}

/// The normal equations of a frame against a finite-difference Jacobian on a branching tree
/// whose bones `sliding` also translate.
fn normal_equations_match_finite_differences(sliding: &[usize]) {
    // A root with a two-bone arm and a branch off its middle, far from the origin, with
    // soft weights: elements near the fork are influenced by bones below their common
    // ancestor (the element-by-element part), the rest only through subtree moments.
    let off = DVec3::new(40.0, -25.0, 10.0);
    let joints = [
        DVec3::ZERO,
        DVec3::X,
        DVec3::new(2.0, 0.0, 0.0),
        DVec3::new(1.0, 1.0, 0.0),
        DVec3::new(1.0, 2.0, 0.3),
    ];
    let mut b = Bones::new(
        vec![None, Some(0), Some(1), Some(1), Some(3)],
        joints.iter().map(|j| *j + off).collect(),
    );
    for &j in sliding {
        b.sliding[j] = true;
    }
    let pts: Vec<DVec3> = (0..400)
        .map(|i| {
            let t = i as f64 * 0.618_034;
            let (a, c) = b.segment(1 + i % 4);
            a + (c - a) * t.fract()
                + DVec3::new((t * 7.0).sin(), (t * 5.0).cos(), (t * 3.0).sin()) * 0.15
        })
        .collect();
    let cand = fit::candidates(&b, &pts, 4);
    let w = fit::rbf_weights(&cand, 3);
    let pb = fit::Problem::new(&b, &pts, &w);
    let posed = |f: usize| {
        let mut p = bending_poses(b.len(), 4, 0.5)[f].clone();
        for &j in sliding {
            p.slide[j] = DVec3::new(0.2, -0.1 * f as f64, 0.05 * j as f64);
        }
        globals(&b, &p)
    };
    let (g, moved) = (posed(1), posed(2));
    let target: Vec<[f32; 3]> = (0..pts.len())
        .map(|i| w.skin(i, pts[i], &moved).as_vec3().to_array())
        .collect();
    let residuals = |g: &[crate::rig::math::Rigid]| -> Vec<DVec3> {
        (0..pts.len())
            .map(|i| w.skin(i, pts[i], g) - crate::rig::math::v(target[i]))
            .collect()
    };
    let (jtj, jte) = pb.normal_equations(&target, &g);
    let np = jte.len();
    assert_eq!(np, 3 * b.len() + 3 + 3 * sliding.len());
    let h = 1e-6;
    let cols: Vec<Vec<DVec3>> = (0..np)
        .map(|p| {
            let (gp, gm) = stepped(&pb, &g, np, p, h);
            residuals(&gp)
                .iter()
                .zip(residuals(&gm))
                .map(|(a, b)| (*a - b) / (2.0 * h))
                .collect()
        })
        .collect();
    let e = residuals(&g);
    let scale = jtj.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    for p in 0..np {
        let fd_g: f64 = cols[p].iter().zip(&e).map(|(a, b)| a.dot(*b)).sum();
        assert!(
            (fd_g - jte[p]).abs() < 1e-5 * (1.0 + fd_g.abs()),
            "J^T e [{p}]: finite difference {fd_g}, analytic {}",
            jte[p]
        );
        for q in 0..np {
            let fd: f64 = cols[p].iter().zip(&cols[q]).map(|(a, b)| a.dot(*b)).sum();
            assert!(
                (fd - jtj[p * np + q]).abs() < 1e-6 * scale,
                "J^T J [{p}, {q}]: finite difference {fd}, analytic {}",
                jtj[p * np + q]
            );
        }
    }
}

/// Bone j's block step computed element by element: the subtree's blended part x and
/// weight s against the target less everything else, a Procrustes fit about the pivot (a
/// weighted rigid fit of (x - s c) / s at a root).
fn block_by_elements(
    b: &Bones,
    pts: &[DVec3],
    w: &fit::Weights,
    target: &[[f32; 3]],
    g: &[crate::rig::math::Rigid],
    j: usize,
    q0: DQuat,
) -> crate::rig::math::Rigid {
    use crate::rig::math::{fit_rigid, outer, rotation_from_covariance, v, Rigid};
    let below = |mut k: usize| loop {
        if k == j {
            return true;
        }
        match b.parents[k] {
            Some(p) => k = p,
            None => return false,
        }
    };
    let c = g[j].apply(b.pivot(j));
    let (mut h, mut spread) = (glam::DMat3::ZERO, 0.0);
    let (mut src, mut dst, mut wts) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..pts.len() {
        let (mut x, mut s, mut z) = (DVec3::ZERO, 0.0, DVec3::ZERO);
        for slot in 0..w.k {
            let (wv, k) = (w.w[i * w.k + slot], w.bone[i * w.k + slot] as usize);
            if wv > 0.0 {
                if below(k) {
                    x += g[k].apply(pts[i]) * wv;
                    s += wv;
                } else {
                    z += g[k].apply(pts[i]) * wv;
                }
            }
        }
        let (a, bb) = (x - c * s, v(target[i]) - z - c * s);
        h += outer(a, bb);
        spread += a.length_squared();
        if s > 0.0 {
            src.push(a / s);
            dst.push(bb / s);
            wts.push(s * s);
        }
    }
    if b.parents[j].is_some() {
        return Rigid::about(rotation_from_covariance(h, q0, 1e-4 * spread), c);
    }
    let f = fit_rigid(&src, &dst, &wts, q0, 1e-4);
    Rigid {
        r: f.r,
        t: c - f.r * c + f.t,
    }
}

#[test]
fn block_steps_and_errors_from_pair_moments_equal_the_element_by_element_sums() {
    // Two trees far from the origin, close enough that soft weights mix them: a root's
    // subtree then leaves part of an element's weight outside, as every other bone's does.
    let off = DVec3::new(-300.0, 120.0, 45.0);
    let joints = [
        DVec3::ZERO,
        DVec3::X,
        DVec3::new(2.0, 0.0, 0.0),
        DVec3::new(1.0, 0.8, 0.0),
        DVec3::new(0.0, 0.4, 0.0),
        DVec3::new(1.2, 0.4, 0.2),
    ];
    let b = Bones::new(
        vec![None, Some(0), Some(1), Some(1), None, Some(4)],
        joints.iter().map(|j| *j + off).collect(),
    );
    let pts: Vec<DVec3> = (0..300)
        .map(|i| {
            let t = i as f64 * 0.618_034;
            let bone = [1, 2, 3, 5][i % 4];
            let (a, c) = b.segment(bone);
            a + (c - a) * t.fract()
                + DVec3::new((t * 7.0).sin(), (t * 5.0).cos(), (t * 3.0).sin()) * 0.2
        })
        .collect();
    let w = fit::rbf_weights(&fit::candidates(&b, &pts, 4), 3);
    let mixed = (0..pts.len())
        .filter(|&i| {
            let roots: Vec<bool> = (0..w.k)
                .filter(|&s| w.w[i * w.k + s] > 0.0)
                .map(|s| w.bone[i * w.k + s] >= 4)
                .collect();
            roots.contains(&true) && roots.contains(&false)
        })
        .count();
    assert!(mixed > 10, "only {mixed} elements mix the two trees");
    let pb = fit::Problem::new(&b, &pts, &w);
    let g = globals(&b, &bending_poses(b.len(), 4, 0.5)[1]);
    let moved = globals(&b, &bending_poses(b.len(), 4, 0.7)[3]);
    let target: Vec<[f32; 3]> = (0..pts.len())
        .map(|i| {
            let n = DVec3::new((i as f64).sin(), (i as f64 * 1.3).cos(), 0.5) * 0.01;
            (w.skin(i, pts[i], &moved) + n).as_vec3().to_array()
        })
        .collect();
    // The squared error from the same moments, against the element-by-element sum.
    let sse: f64 = (0..pts.len())
        .map(|i| (w.skin(i, pts[i], &g) - crate::rig::math::v(target[i])).length_squared())
        .sum();
    let ours = pb.moment_sse(&target, &g);
    assert!(
        (ours - sse).abs() < 1e-9 * sse,
        "error {ours} from moments, {sse} summed"
    );
    for j in 0..b.len() {
        let q0 = DQuat::from_axis_angle(DVec3::new(0.2, 1.0, 0.1).normalize(), 0.3);
        let ours = pb.block(&target, &g, j, q0);
        let want = block_by_elements(&b, &pts, &w, &target, &g, j, q0);
        let angle = ours.r.angle_between(want.r);
        let shift = (ours.t - want.t).length();
        assert!(
            angle < 1e-9 && shift < 1e-8,
            "bone {j}: rotations {angle} rad apart, translations {shift}"
        );
    }
}

#[test]
fn sixty_joint_chain_error_does_not_grow_along_the_chain() {
    let (b, pts, bone) = tube(60, 0.1, 0.02, 2, 6);
    let poses = bending_poses(b.len(), 6, 0.15);
    let seq = skin_rigid(&b, &pts, &bone, &poses, 0.1);
    let f = fit::fit(
        &b,
        &pts,
        &frames_of(&seq),
        &FitOptions {
            iters: 2,
            ..FitOptions::default()
        },
        6.0,
    );
    let e = fit::element_errors(&b, &f.rest, &f.w, &frames_of(&seq), &f.poses);
    let per_seg = pts.len() / 60;
    let first: f64 = e[..10 * per_seg].iter().sum::<f64>() / (10 * per_seg) as f64;
    let last: f64 = e[50 * per_seg..].iter().sum::<f64>() / (10 * per_seg) as f64;
    let rms = |x: f64| (x / seq.frames() as f64).sqrt();
    eprintln!("chain rms first {} last {}", rms(first), rms(last));
    // Accumulated FK drift would make the far end worse than the near end.
    assert!(
        rms(last) <= 2.0 * rms(first) + 1e-5,
        "first {} last {}",
        rms(first),
        rms(last)
    );
    // Six frames per period put each frame far from its neighbours' mean, which the
    // temporal prior pulls toward: the near-root bones (largest spread, so the strongest
    // prior) carry that bias, 6.2e-3 of a 6-long chain (4.2e-4 without the prior).
    assert!(
        rms(first) < 1e-2 && rms(last) < 1e-3,
        "first {} last {}",
        rms(first),
        rms(last)
    );
}

#[test]
fn half_turns_and_sign_flips_over_a_sequence_are_fitted() {
    // The tip turns by up to 180 degrees about its pivot, the whole tube by a further
    // half turn every other frame: consecutive frames are q/-q ambiguous and half turns.
    let poses: Vec<Pose> = (0..12)
        .map(|t| {
            Pose::new(
                vec![
                    DQuat::from_axis_angle(DVec3::Z, std::f64::consts::PI * (t % 2) as f64),
                    DQuat::IDENTITY,
                    DQuat::from_axis_angle(DVec3::Y, std::f64::consts::PI * t as f64 / 11.0),
                ],
                DVec3::ZERO,
            )
        })
        .collect();
    let (_, seq) = tube_sequence(&poses);
    let r =
        crate::rig::rig_motion(&seq, None, None, None, &crate::rig::RigOptions::default()).unwrap();
    assert!(r.metrics.rmse_pct < 1.0, "rmse {}", r.metrics.rmse_pct);
    // Stored rotations stay in one hemisphere frame to frame.
    let j = r.rig.animation.joints;
    for f in 1..r.rig.animation.frames() {
        for b in 0..j {
            let (q0, q1) = (
                r.rig.animation.rotations[(f - 1) * j + b],
                r.rig.animation.rotations[f * j + b],
            );
            let dot: f32 = q0.iter().zip(&q1).map(|(a, b)| a * b).sum();
            assert!(dot >= -1e-6, "frame {f} joint {b}: dot {dot}");
        }
    }
}

/// A three-bone tube whose bone 1 has no elements, its bending poses, and those poses with
/// bone 1 spun by `twist(frame)` about its segment (its child compensates exactly).
fn bare_bone_tube(
    twist: impl Fn(usize) -> f64,
) -> (
    Bones,
    Vec<DVec3>,
    fit::Weights,
    Vec<Pose>,
    Vec<Pose>,
    Sequence,
) {
    let (b, pts, bone) = tube(3, 1.0, 0.15, 4, 8);
    let keep: Vec<usize> = (0..pts.len()).filter(|&i| bone[i] != 1).collect();
    let pts: Vec<DVec3> = keep.iter().map(|&i| pts[i]).collect();
    let bone: Vec<usize> = keep.iter().map(|&i| bone[i]).collect();
    let poses = bending_poses(b.len(), 12, 0.5);
    let spun = poses
        .iter()
        .enumerate()
        .map(|(f, p)| {
            let q = DQuat::from_rotation_x(twist(f));
            let mut out = p.clone();
            out.local[1] = p.local[1] * q;
            out.local[2] = q.inverse() * p.local[2];
            out
        })
        .collect();
    let seq = skin_rigid(&b, &pts, &bone, &poses, 1.0 / 24.0);
    (b, pts, hard_weights(&bone), poses, spun, seq)
}

#[test]
fn free_twists_of_a_bare_bone_are_fixed_without_moving_anything() {
    // Bone 1 has no elements: its twist about its segment is free, and a per-frame fit
    // may leave it anywhere. Spin it frame by frame.
    let (b, pts, w, poses, spun, seq) = bare_bone_tube(|f| 2.9 * (f as f64 * 1.7).sin());
    let frames = frames_of(&seq);
    let before = fit::rmse(&b, &pts, &w, &frames, &spun);
    assert!(
        before < 1e-6,
        "spinning the bare bone changes nothing: {before}"
    );
    let (mut a, mut c) = (spun.clone(), poses.clone());
    fit::canonical_gauge(&b, &w, &mut a);
    fit::canonical_gauge(&b, &w, &mut c);
    assert!(fit::rmse(&b, &pts, &w, &frames, &a) < 1e-6);
    // The result does not depend on the spin it was given, so keys interpolate again.
    for (x, y) in a.iter().zip(&c) {
        for (qa, qc) in x.local.iter().zip(&y.local) {
            assert!(qa.angle_between(*qc) < 1e-6, "{qa} vs {qc}");
        }
        assert!((x.tau - y.tau).length() < 1e-9);
    }
    let max_step = a
        .windows(2)
        .map(|p| p[0].local[1].angle_between(p[1].local[1]))
        .fold(0.0, f64::max);
    assert!(max_step < 0.5, "bone 1 keys step {max_step} rad");
}

#[test]
fn continuity_pass_undoes_spins_the_data_leaves_free() {
    // The bare bone's twist is free; spin it by 166 degrees in alternate frames.
    let (b, pts, w, _, mut spun, seq) = bare_bone_tube(|f| if f % 2 == 1 { 2.9 } else { 0.0 });
    let frames = frames_of(&seq);
    let pb = fit::Problem::new(&b, &pts, &w);
    fit::continuity_pass(&pb, &frames, &mut spun, 1e-3);
    assert!(fit::rmse(&b, &pts, &w, &frames, &spun) < 1e-5);
    let max_step = spun
        .windows(2)
        .map(|p| p[0].local[1].angle_between(p[1].local[1]))
        .fold(0.0, f64::max);
    assert!(max_step < 0.5, "bone 1 keys step {max_step} rad");
}

#[test]
fn levenberg_marquardt_keeps_an_unseen_twist_at_its_temporal_prior() {
    // The distal bone's elements lie on its axis, so its twist leaves them in place: only
    // the smoothness prior decides it. Started 1 rad away, the LM iterations alone (no
    // closed-form sweeps) must bring it back to the prior, and leave it without one.
    let (b, mut pts, bone) = tube(2, 1.0, 0.15, 8, 12);
    for (p, &j) in pts.iter_mut().zip(&bone) {
        if j == 2 {
            (p.y, p.z) = (0.0, 0.0);
        }
    }
    let w = hard_weights(&bone);
    let pb = fit::Problem::new(&b, &pts, &w);
    let target: Vec<[f32; 3]> = pts.iter().map(|p| p.as_vec3().to_array()).collect();
    let mut init = Pose::identity(b.len());
    init.local[2] = DQuat::from_axis_angle(DVec3::X, 1.0);
    let prior = vec![DQuat::IDENTITY; b.len()];
    let fitted = pb.fit_frame(&target, &init, &prior, 1e-4, 0, 5);
    let twist = fitted.local[2].angle_between(DQuat::IDENTITY);
    assert!(twist < 0.05, "twist {twist} rad after LM with the prior");
    let e = fit::rmse(&b, &pts, &w, &[&target[..]], std::slice::from_ref(&fitted));
    assert!(e < 1e-6, "rmse {e}");
    let free = pb.fit_frame(&target, &init, &prior, 0.0, 0, 5);
    let twist = free.local[2].angle_between(DQuat::IDENTITY);
    assert!(
        (twist - 1.0).abs() < 1e-3,
        "twist {twist} rad without a prior"
    );
}

/// Mean angle (radians) between each interior frame's local rotation and the mean of its
/// neighbours': the jitter of the keys, free of the smooth motion.
fn key_jitter(a: &crate::scene::Animation) -> f64 {
    let q = |t: usize, j: usize| DQuat::from_array(a.rotations[t * a.joints + j].map(f64::from));
    let (mut sum, mut n) = (0.0, 0);
    for t in 1..a.frames().saturating_sub(1) {
        for j in 0..a.joints {
            let (p, c, mut nx) = (q(t - 1, j), q(t, j), q(t + 1, j));
            if p.dot(nx) < 0.0 {
                nx = -nx;
            }
            sum += c.angle_between((p + nx).normalize());
            n += 1;
        }
    }
    sum / n.max(1) as f64
}

#[test]
fn a_stronger_pose_prior_once_the_skeleton_is_fixed_calms_noisy_keys() {
    // The bending tube with every point moved by noise each frame, as a reconstruction's
    // Gaussians are: the keys follow the noise unless the prior holds them.
    let (_, clean) = tube_sequence(&bending_poses(3, 30, 0.8));
    let mut state = 12345u64;
    let mut noise = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) as f32 * 0.06
    };
    let frames: Vec<Vec<[f32; 3]>> = (0..clean.frames())
        .map(|f| {
            clean
                .frame(f)
                .iter()
                .map(|p| p.map(|x| x + noise()))
                .collect()
        })
        .collect();
    let seq = Sequence::from_frames(clean.times.clone(), frames, vec![]).unwrap();
    let rig = |pose_smooth| {
        let o = crate::rig::RigOptions {
            pose_smooth,
            ..crate::rig::RigOptions::default()
        };
        crate::rig::rig_motion(&seq, None, None, None, &o).unwrap()
    };
    let (base, calm) = (rig(None), rig(Some(1e-2)));
    // Same skeleton: the prior acts only once the structure is chosen.
    assert_eq!(base.rig.skeleton, calm.rig.skeleton);
    let (jb, jc) = (
        key_jitter(&base.rig.animation),
        key_jitter(&calm.rig.animation),
    );
    assert!(jc < 0.7 * jb, "key jitter {jb} -> {jc} rad");
    let (eb, ec) = (base.metrics.rmse_pct, calm.metrics.rmse_pct);
    assert!(ec < 1.1 * eb, "rmse {eb} -> {ec} %");
}
