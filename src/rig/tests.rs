//! Known-answer tests of the fitting chain: tubes and chains skinned by known transforms.

use super::fit::{self, globals, Bones, FitOptions, Pose};
use crate::scene::Sequence;
use glam::{DQuat, DVec3};

/// A chain of `segs` segments of length `len` along +x from the origin, tube radius `r`,
/// sampled with `rings` rings per segment and `around` points per ring.
pub fn tube(
    segs: usize,
    len: f64,
    r: f64,
    rings: usize,
    around: usize,
) -> (Bones, Vec<DVec3>, Vec<usize>) {
    let joints: Vec<DVec3> = (0..=segs).map(|i| DVec3::X * (i as f64 * len)).collect();
    let parents: Vec<Option<usize>> = (0..=segs).map(|i| i.checked_sub(1)).collect();
    let mut pts = Vec::new();
    let mut bone = Vec::new();
    for s in 0..segs {
        for ri in 0..rings {
            let x = (s as f64 + (ri as f64 + 0.5) / rings as f64) * len;
            for a in 0..around {
                let phi = a as f64 / around as f64 * std::f64::consts::TAU;
                pts.push(DVec3::new(x, r * phi.cos(), r * phi.sin()));
                bone.push(s + 1); // bone indexed by its child joint
            }
        }
    }
    (Bones::new(parents, joints), pts, bone)
}

/// Rigidly skinned frames (each point follows its bone) under the given poses.
pub fn skin_rigid(b: &Bones, pts: &[DVec3], bone: &[usize], poses: &[Pose], dt: f32) -> Sequence {
    let frames: Vec<Vec<[f32; 3]>> = poses
        .iter()
        .map(|p| {
            let g = globals(b, p);
            pts.iter()
                .zip(bone)
                .map(|(x, &j)| g[j].apply(*x).as_vec3().to_array())
                .collect()
        })
        .collect();
    let times = (0..poses.len()).map(|t| t as f32 * dt).collect();
    Sequence::from_frames(times, frames, vec![]).expect("valid synthetic sequence")
}

/// Bending poses: every bone rotates by `amp * sin(phase)` about an axis that varies with
/// the bone, the root also translates.
pub fn bending_poses(j: usize, frames: usize, amp: f64) -> Vec<Pose> {
    (0..frames)
        .map(|t| {
            let s = t as f64 / frames.max(1) as f64 * std::f64::consts::TAU;
            Pose::new(
                (0..j)
                    .map(|b| {
                        let axis = DVec3::new(0.3 * (b as f64).sin(), 0.2, 1.0).normalize();
                        DQuat::from_axis_angle(axis, amp * (s + b as f64 * 0.7).sin())
                    })
                    .collect(),
                DVec3::new(0.1 * s.sin(), 0.05 * s, 0.0),
            )
        })
        .collect()
}

fn frames_of(seq: &Sequence) -> Vec<&[[f32; 3]]> {
    (0..seq.frames()).map(|f| seq.frame(f)).collect()
}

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
    g: &[super::math::Rigid],
    np: usize,
    p: usize,
    h: f64,
) -> (Vec<super::math::Rigid>, Vec<super::math::Rigid>) {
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
    let sse = |g: &[super::math::Rigid]| -> f64 {
        (0..pts.len())
            .map(|i| (w.skin(i, pts[i], g) - super::math::v(target[i])).length_squared())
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
    let residuals = |g: &[super::math::Rigid]| -> Vec<DVec3> {
        (0..pts.len())
            .map(|i| w.skin(i, pts[i], g) - super::math::v(target[i]))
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
    g: &[super::math::Rigid],
    j: usize,
    q0: DQuat,
) -> super::math::Rigid {
    use super::math::{fit_rigid, outer, rotation_from_covariance, v, Rigid};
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
        .map(|i| (w.skin(i, pts[i], &g) - super::math::v(target[i])).length_squared())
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

fn tube_sequence(poses: &[Pose]) -> (Bones, Sequence) {
    let (b, pts, bone) = tube(2, 1.0, 0.15, 8, 12);
    let seq = skin_rigid(&b, &pts, &bone, poses, 1.0 / 24.0);
    (b, seq)
}

#[test]
fn static_capture_gives_one_root() {
    let (_, seq) = tube_sequence(&vec![Pose::identity(3); 8]);
    let r = super::rig_motion(&seq, None, None, None, &super::RigOptions::default()).unwrap();
    assert_eq!(
        r.rig.skeleton.len(),
        1,
        "joints {:?}",
        r.rig.skeleton.parents
    );
    assert!(r.metrics.rmse_pct < 1e-4);
}

#[test]
fn rigid_body_gives_one_joint_and_exact_motion() {
    let poses: Vec<Pose> = (0..10)
        .map(|t| {
            Pose::new(
                vec![
                    DQuat::from_axis_angle(DVec3::Y, t as f64 * 0.35),
                    DQuat::IDENTITY,
                    DQuat::IDENTITY,
                ],
                DVec3::new(t as f64 * 0.1, 0.0, 0.0),
            )
        })
        .collect();
    let (_, seq) = tube_sequence(&poses);
    let r = super::rig_motion(&seq, None, None, None, &super::RigOptions::default()).unwrap();
    assert_eq!(r.rig.skeleton.len(), 1);
    assert!(r.metrics.rmse_pct < 1e-3, "rmse {}", r.metrics.rmse_pct);
}

#[test]
fn bending_tube_keeps_a_moving_joint_and_fits() {
    let (_, seq) = tube_sequence(&bending_poses(3, 20, 0.8));
    let r = super::rig_motion(&seq, None, None, None, &super::RigOptions::default()).unwrap();
    assert!(r.rig.skeleton.len() >= 2, "joints {}", r.rig.skeleton.len());
    assert!(r.metrics.rmse_pct < 1.0, "rmse {}", r.metrics.rmse_pct);
    assert!(r.metrics.rmse_heldout_pct.is_some());
    assert_eq!(r.rig.animation.times, seq.times);
}

#[test]
fn one_frame_rigs_without_held_out_frames() {
    let (_, seq) = tube_sequence(&bending_poses(3, 1, 0.8));
    let r = super::rig_motion(&seq, None, None, None, &super::RigOptions::default()).unwrap();
    assert_eq!(r.rig.animation.frames(), 1);
    assert!(r.metrics.rmse_heldout_pct.is_none());
    assert!(r.metrics.rmse_pct < 1e-3);
}

#[test]
fn nan_input_is_a_clear_error() {
    let (_, mut seq) = tube_sequence(&bending_poses(3, 4, 0.8));
    seq.positions[2 * seq.n + 5][1] = f32::NAN;
    let e = super::rig_motion(&seq, None, None, None, &super::RigOptions::default())
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("element 5 at frame 2"), "{e}");
}

#[test]
fn rig_round_trips_through_its_folder_and_bad_files_are_refused() {
    let (_, seq) = tube_sequence(&bending_poses(3, 6, 0.8));
    let r = super::rig_motion(&seq, None, None, None, &super::RigOptions::default()).unwrap();
    let dir = std::env::temp_dir().join(format!("riggs-rig-{}", std::process::id()));
    r.rig.save(&dir).unwrap();
    let back = super::Rig::load(&dir).unwrap();
    assert_eq!(back, r.rig);
    std::fs::write(dir.join("weights.f32"), [0u8; 7]).unwrap();
    let e = super::Rig::load(&dir).unwrap_err().to_string();
    assert!(e.contains("weights.f32") && e.contains("bytes"), "{e}");
    // A header whose files point out of the folder is refused before anything is opened.
    let json = std::fs::read_to_string(dir.join("rig.json")).unwrap();
    for outside in ["/etc/passwd", "../weights.f32", "sub/weights.f32"] {
        let bad = json.replace("\"weights.f32\"", &format!("{outside:?}"));
        std::fs::write(dir.join("rig.json"), bad).unwrap();
        let e = super::Rig::load(&dir).unwrap_err().to_string();
        assert!(
            e.contains("rig.json") && e.contains("not a file name inside"),
            "{e}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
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

/// Scales every position of a sequence about the origin.
fn scaled(seq: &Sequence, s: f32) -> Sequence {
    let mut out = seq.clone();
    out.positions
        .iter_mut()
        .for_each(|p| p.iter_mut().for_each(|x| *x *= s));
    out
}

#[test]
fn scene_scale_does_not_change_the_relative_error_or_the_joints() {
    let (_, seq) = tube_sequence(&bending_poses(3, 12, 0.8));
    let o = super::RigOptions::default();
    let base = super::rig_motion(&seq, None, None, None, &o).unwrap();
    for s in [1e-3f32, 1e4] {
        let r = super::rig_motion(&scaled(&seq, s), None, None, None, &o).unwrap();
        // f32 rounding already changes the candidate skeleton (41-48 joints before
        // merging), so a merge on the edge of the tolerance may go either way.
        assert!(
            r.metrics.joints.abs_diff(base.metrics.joints) <= 1,
            "scale {s}: {} joints vs {}",
            r.metrics.joints,
            base.metrics.joints
        );
        // f32 input rounding differs with the scale, so the fits agree to a tolerance.
        assert!(
            (r.metrics.rmse_pct - base.metrics.rmse_pct).abs() < 0.05 + 0.1 * base.metrics.rmse_pct,
            "scale {s}: rmse {} % vs {} %",
            r.metrics.rmse_pct,
            base.metrics.rmse_pct
        );
        assert!((r.metrics.diagonal / base.metrics.diagonal / s as f64 - 1.0).abs() < 1e-4);
    }
}

#[test]
fn two_disconnected_objects_are_both_fitted() {
    // A bending tube and a second, rigidly spinning tube 3 lengths away.
    let (b, pts, bone) = tube(2, 1.0, 0.15, 8, 12);
    let poses = bending_poses(b.len(), 16, 0.7);
    let a = skin_rigid(&b, &pts, &bone, &poses, 1.0 / 24.0);
    let spin: Vec<Pose> = (0..16)
        .map(|t| {
            Pose::new(
                vec![
                    DQuat::from_axis_angle(DVec3::X, t as f64 * 0.2),
                    DQuat::IDENTITY,
                    DQuat::IDENTITY,
                ],
                DVec3::new(0.0, 3.0, 0.0),
            )
        })
        .collect();
    let c = skin_rigid(&b, &pts, &bone, &spin, 1.0 / 24.0);
    let frames: Vec<Vec<[f32; 3]>> = (0..16).map(|f| [a.frame(f), c.frame(f)].concat()).collect();
    let seq = Sequence::from_frames(a.times.clone(), frames, vec![]).unwrap();
    let r = super::rig_motion(&seq, None, None, None, &super::RigOptions::default()).unwrap();
    assert!(r.metrics.rmse_pct < 1.0, "rmse {}", r.metrics.rmse_pct);
    let (bo, rest, w, p) = super::rig_bones(&r.rig);
    // Each object on its own must be fitted too (not one averaged away).
    let n = a.n;
    for (name, range) in [("bending", 0..n), ("spinning", n..2 * n)] {
        let mut e = 0.0;
        for f in 0..16 {
            let g = globals(&bo, &p[f]);
            for i in range.clone() {
                e += (w.skin(i, rest[i], &g) - super::math::v(seq.frame(f)[i])).length_squared();
            }
        }
        let rms = (e / (16 * n) as f64).sqrt() / r.metrics.diagonal * 100.0;
        assert!(rms < 1.5, "{name} object rmse {rms} %");
    }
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
    let r = super::rig_motion(&seq, None, None, None, &super::RigOptions::default()).unwrap();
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

#[test]
fn parts_without_relative_motion_are_merged_not_split() {
    // Four segments in two rigid pairs: only joint 2 bends. The ideal rig has a root, the
    // pivot at the bend and the far end; the medial skeleton starts with about 50 joints
    // and merging must remove most of them (today it ends near 10).
    let (b, pts, bone) = tube(4, 0.5, 0.1, 6, 12);
    let poses: Vec<Pose> = (0..16)
        .map(|t| {
            let mut local = vec![DQuat::IDENTITY; b.len()];
            local[3] = DQuat::from_axis_angle(DVec3::Z, 0.9 * (t as f64 * 0.4).sin());
            Pose::new(local, DVec3::new(0.02 * t as f64, 0.0, 0.0))
        })
        .collect();
    let seq = skin_rigid(&b, &pts, &bone, &poses, 1.0 / 24.0);
    let r = super::rig_motion(&seq, None, None, None, &super::RigOptions::default()).unwrap();
    assert!(
        r.metrics.joints <= 12 && 4 * r.metrics.joints <= r.metrics.joints_before_merge,
        "joints {} (before merge {})",
        r.metrics.joints,
        r.metrics.joints_before_merge
    );
    assert!(r.metrics.joints >= 2, "the bend needs a joint");
    assert!(r.metrics.rmse_pct < 1.0, "rmse {}", r.metrics.rmse_pct);
}

#[test]
fn merge_candidates_are_scored_from_the_unmerged_moments_exactly() {
    // Every structural merge of a fitted 4-bone tube, scored from the unmerged fit's
    // moments, against the RMSE of the carried-over fit on the merged skeleton.
    let (b, pts, bone) = tube(4, 0.5, 0.1, 6, 12);
    let off = DVec3::new(60.0, -20.0, 5.0);
    let b = Bones {
        joints: b.joints.iter().map(|j| *j + off).collect(),
        ..b
    };
    let pts: Vec<DVec3> = pts.iter().map(|p| *p + off).collect();
    let seq = skin_rigid(&b, &pts, &bone, &bending_poses(b.len(), 8, 0.5), 0.1);
    let targets = frames_of(&seq);
    let mut o = FitOptions::default();
    o.hard_init = false;
    let st = fit::fit(&b, &pts, &targets, &o, 2.0);
    let pb = fit::Problem::new(&b, &st.rest, &st.w);
    let fms = pb.frames_moments(&targets);
    let mut tried = 0;
    for j in 0..b.len() {
        for m in super::merge::merges_at(&b, j) {
            let s2 = super::carry_over(&b, &st, &m);
            let want = s2.rmse(&m.0, &targets);
            let ours = pb.merged_rmse(&fms, &m.0, &s2.poses, &m.1);
            assert!(
                (ours - want).abs() < 1e-7 * want,
                "merge at {j}: {ours} from moments, {want} skinned"
            );
            tried += 1;
        }
    }
    assert!(tried >= 4, "only {tried} merges");
}

#[test]
fn weight_normal_matrices_from_frame_sums_equal_the_residual_products() {
    // Far from the origin, so the sums must be taken about nearby points to keep precision.
    let (b, pts, bone) = tube(3, 0.5, 0.1, 4, 8);
    let off = DVec3::new(-500.0, 250.0, 80.0);
    let b = Bones {
        joints: b.joints.iter().map(|j| *j + off).collect(),
        ..b
    };
    let pts: Vec<DVec3> = pts.iter().map(|p| *p + off).collect();
    let truth = bending_poses(b.len(), 6, 0.6);
    let seq = skin_rigid(&b, &pts, &bone, &truth, 0.1);
    let targets = frames_of(&seq);
    // Slightly wrong poses, so that no residual vanishes.
    let poses = bending_poses(b.len(), 6, 0.55);
    let gs: Vec<Vec<super::math::Rigid>> = poses.iter().map(|p| globals(&b, p)).collect();
    let bones = [1u32, 2, 3, 0];
    for i in [0, 17, pts.len() - 1] {
        let q = fit::weight_normal_matrix(&b, &pts, &targets, &poses, i, &bones);
        for (a, &ba) in bones.iter().enumerate() {
            for (c, &bc) in bones.iter().enumerate() {
                let want: f64 = targets
                    .iter()
                    .zip(&gs)
                    .map(|(t, g)| {
                        let y = super::math::v(t[i]);
                        (g[ba as usize].apply(pts[i]) - y).dot(g[bc as usize].apply(pts[i]) - y)
                    })
                    .sum();
                let got = q[a * bones.len() + c];
                assert!(
                    (got - want).abs() < 1e-9 * (1.0 + want.abs()),
                    "element {i}, bones {ba} {bc}: {got} against {want}"
                );
            }
        }
    }
}

/// Bones, bind-pose points, weights, poses and skinned frames of [`blended_tube`].
type BlendedTube = (
    Bones,
    Vec<DVec3>,
    fit::Weights,
    Vec<Pose>,
    Vec<Vec<[f32; 3]>>,
);

/// Two bones blended 50/50 over the middle ring (LBS from the bind pose `pts`) under
/// bending poses: skinning from any posed frame instead cannot reproduce the others.
fn blended_tube(frames: usize) -> BlendedTube {
    let (b, pts, bone) = tube(2, 1.0, 0.15, 8, 12);
    let poses = bending_poses(b.len(), frames, 0.8);
    let mut w = fit::Weights {
        k: 2,
        bone: Vec::new(),
        w: Vec::new(),
    };
    for (x, &j) in pts.iter().zip(&bone) {
        let t = ((x.x - 0.7) / 0.6).clamp(0.0, 1.0); // blend zone around the joint at x = 1
        let (a, c) = if j == 1 {
            (1.0 - 0.5 * t, 0.5 * t)
        } else {
            (0.5 * (1.0 - t), 0.5 + 0.5 * t)
        };
        w.bone.extend([1, 2]);
        w.w.extend([a, c]);
    }
    let skinned: Vec<Vec<[f32; 3]>> = poses
        .iter()
        .map(|p| {
            let g = globals(&b, p);
            (0..pts.len())
                .map(|i| w.skin(i, pts[i], &g).as_vec3().to_array())
                .collect()
        })
        .collect();
    (b, pts, w, poses, skinned)
}

#[test]
fn rest_solve_recovers_the_bind_pose_under_blended_weights() {
    let (b, pts, w, poses, frames) = blended_tube(12);
    let targets: Vec<&[[f32; 3]]> = frames.iter().map(|f| f.as_slice()).collect();
    let x0: Vec<DVec3> = frames[3].iter().map(|p| crate::rig::math::v(*p)).collect();
    let before = pts
        .iter()
        .zip(&x0)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max);
    let solved = fit::fit_rest(&b, &x0, &w, &targets, &poses);
    let after = pts
        .iter()
        .zip(&solved)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max);
    assert!(
        before > 0.05,
        "the sampled frame is not the bind pose: {before}"
    );
    assert!(
        after < 1e-3 * before,
        "rest error {after} (sampled frame {before})"
    );
    assert!(fit::rmse(&b, &solved, &w, &targets, &poses) < 1e-3 * before);
}

#[test]
fn polish_solves_the_rest_shape_that_one_sampled_frame_cannot_give() {
    // The rig's rest shape starts as one posed frame of blended LBS; the final polish
    // (rest shape, weights, poses) must bring the error below the unpolished fit's. How far
    // depends on how many bones the search kept to stand in for the blend: 7 joints, 0.044 ->
    // 0.033 %; 9 joints (two LM iterations in the search), 0.0160 -> 0.0149 %.
    let (_, _, _, _, frames) = blended_tube(40);
    let times = (0..frames.len()).map(|t| t as f32 / 24.0).collect();
    let seq = Sequence::from_frames(times, frames, vec![]).unwrap();
    let rig = |polish_rounds| {
        let o = super::RigOptions {
            polish_rounds,
            split_rounds: 0,
            ..super::RigOptions::default()
        };
        super::rig_motion(&seq, None, None, None, &o)
            .unwrap()
            .metrics
    };
    let (raw, polished) = (rig(0), rig(3));
    assert_eq!(polished.joints, raw.joints);
    assert!(
        polished.rmse_pct < 0.95 * raw.rmse_pct,
        "polished {} % against {} %",
        polished.rmse_pct,
        raw.rmse_pct
    );
    // Held-out frames (interpolated poses) must not pay for it.
    let held = |m: &super::Metrics| m.rmse_heldout_pct.unwrap_or(f64::INFINITY);
    assert!(
        held(&polished) < 1.01 * held(&raw),
        "held-out {} % against {} %",
        held(&polished),
        held(&raw)
    );
}

/// Hard weights: each element fully on its bone.
fn hard_weights(bone: &[usize]) -> fit::Weights {
    fit::Weights {
        k: 1,
        bone: bone.iter().map(|&j| j as u32).collect(),
        w: vec![1.0; bone.len()],
    }
}

/// Two-bone tube whose distal bone hinges about z at joint 1 by `amp * sin`.
fn hinge_frames(amp: f64) -> (Bones, Vec<DVec3>, Vec<usize>, Sequence) {
    let (b, pts, bone) = tube(2, 1.0, 0.15, 8, 12);
    let poses: Vec<Pose> = (0..16)
        .map(|t| {
            Pose::new(
                vec![
                    DQuat::from_axis_angle(DVec3::Y, 0.05 * t as f64),
                    DQuat::IDENTITY,
                    DQuat::from_rotation_z(amp * (t as f64 * 0.6).sin()),
                ],
                DVec3::new(0.02 * t as f64, 0.0, 0.0),
            )
        })
        .collect();
    let seq = skin_rigid(&b, &pts, &bone, &poses, 1.0 / 24.0);
    (b, pts, bone, seq)
}

#[test]
fn refined_joint_moves_onto_the_hinge_across_its_axis_only() {
    let (b, pts, bone, seq) = hinge_frames(0.9);
    let w = hard_weights(&bone);
    let mut off = b.clone();
    off.joints[1] = DVec3::new(1.2, 0.1, 0.05);
    let r = fit::refine_joints(&off, &pts, &w, &frames_of(&seq));
    let j = r.joints[1];
    // The hinge plane (x, y) is determined by the motion; the axis (z) is not and keeps
    // the estimate it was given.
    assert!((j.x - 1.0).abs() < 1e-4 && j.y.abs() < 1e-4, "joint {j}");
    assert!((j.z - 0.05).abs() < 1e-6, "joint {j}");
}

#[test]
fn refined_joint_stays_put_without_relative_motion_and_within_reach() {
    let (b, pts, bone, seq) = hinge_frames(0.01);
    let w = hard_weights(&bone);
    let mut off = b.clone();
    off.joints[1] = DVec3::new(1.2, 0.1, 0.05);
    let r = fit::refine_joints(&off, &pts, &w, &frames_of(&seq));
    assert_eq!(r.joints[1], off.joints[1], "0.6 degrees locate no joint");
    // A joint placed far off the hinge moves at most half its shortest bone.
    let (b, pts, bone, seq) = hinge_frames(0.9);
    let mut far = b.clone();
    far.joints[1] = DVec3::new(1.0, 0.9, 0.0);
    let reach = 0.5 * (far.joints[1] - far.joints[0]).length();
    let r = fit::refine_joints(&far, &pts, &hard_weights(&bone), &frames_of(&seq));
    let moved = (r.joints[1] - far.joints[1]).length();
    assert!(
        moved <= reach + 1e-9 && moved > 0.5 * reach,
        "moved {moved}, reach {reach}"
    );
    assert!(r.joints[1].y < far.joints[1].y, "toward the hinge");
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
fn a_leaf_may_merge_into_its_sibling() {
    // Two leaves pivoting at joint 1: merging one into the other keeps their shared pivot.
    let b = Bones::new(
        vec![None, Some(0), Some(1), Some(1)],
        vec![
            DVec3::ZERO,
            DVec3::X,
            DVec3::new(2.0, 0.1, 0.0),
            DVec3::new(2.0, -0.1, 0.0),
        ],
    );
    let merges = super::merge::merges_at(&b, 2);
    assert_eq!(merges.len(), 2, "into the parent and into the sibling");
    let (nb, map, gone) = merges
        .iter()
        .find(|(_, map, _)| map[2] == map[3])
        .expect("a sibling merge");
    assert_eq!(*gone, vec![2]);
    assert_eq!(nb.parents, vec![None, Some(0), Some(1)]);
    assert_eq!(nb.joints[map[3]], b.joints[3]);
}

#[test]
fn rigging_is_repeatable_whatever_the_thread_count() {
    // Merge decisions hang on tiny error differences, so sums must not depend on how
    // rayon splits the work (1152 elements: several partial sums per normal equation).
    let (b, pts, bone) = tube(2, 1.0, 0.15, 24, 24);
    let seq = skin_rigid(&b, &pts, &bone, &bending_poses(3, 12, 0.8), 1.0 / 24.0);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        pool.install(|| {
            let r = super::rig_motion(&seq, None, None, None, &super::RigOptions::default())
                .expect("rig");
            (
                r.metrics.joints,
                r.metrics.rmse_pct,
                r.rig.animation.rotations,
            )
        })
    };
    let one = run(1);
    let three = run(3);
    assert_eq!(one.0, three.0);
    assert_eq!(one.1.to_bits(), three.1.to_bits());
    assert_eq!(one.2, three.2);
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
fn a_missed_hinge_is_found_by_splitting_the_bone() {
    // The tube bends at x = 1, but the skeleton has one straight bone from 0 to 2.4: the
    // split puts a joint halfway (1.2) and the pivot refinement moves it onto the hinge.
    let (_, pts, _, seq) = hinge_frames(0.9);
    let b = Bones::new(vec![None, Some(0)], vec![DVec3::ZERO, DVec3::X * 2.4]);
    let targets = frames_of(&seq);
    let o = super::RigOptions {
        split_rounds: 1,
        ..Default::default()
    };
    let st = fit::fit(&b, &pts, &targets, &o.fit, 2.0);
    let err = st.rmse(&b, &targets);
    let (nb, _, e2) = super::split_rounds(b, st, err, &pts, &targets, &o, 2.0);
    assert_eq!(nb.len(), 3);
    assert!(e2 < 0.25 * err, "rmse {err} -> {e2}");
    assert!(
        nb.joints.iter().any(|j| (*j - DVec3::X).length() < 0.02),
        "joints {:?}",
        nb.joints
    );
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

#[test]
fn a_merge_that_needs_a_moved_pivot_is_made_after_refining_the_pivots() {
    // Two segments hinged at x = 1. The candidate skeleton has the hinge as two joints, at
    // 0.9 and 1.1, with an elementless bone between them that lets the outer pivot slide.
    // Removing that bone leaves a pivot 0.1 off the hinge, which no refit of the poses
    // can make up for; moving the pivot onto the hinge can.
    let (b, pts, bone) = tube(2, 1.0, 0.15, 8, 12);
    let poses: Vec<Pose> = (0..12)
        .map(|f| {
            let s = f as f64 / 12.0 * std::f64::consts::TAU;
            Pose::new(
                vec![
                    DQuat::from_rotation_y(0.2 * s.sin()),
                    DQuat::IDENTITY,
                    DQuat::from_rotation_z(0.8 * s.sin()),
                ],
                DVec3::new(0.1 * s.cos(), 0.0, 0.0),
            )
        })
        .collect();
    let seq = skin_rigid(&b, &pts, &bone, &poses, 1.0 / 24.0);
    let frames = frames_of(&seq);
    let cand = Bones::new(
        vec![None, Some(0), Some(1), Some(2)],
        [0.0, 0.9, 1.1, 2.0].map(|x| DVec3::X * x).to_vec(),
    );
    let diag = 2.0;
    let o = super::RigOptions::default();
    let st = fit::fit(&cand, &pts, &frames, &o.fit, diag);
    let err = st.rmse(&cand, &frames);
    let (merged, sm) = super::merge_rounds(cand.clone(), st.clone(), &pts, &frames, &o, diag);
    let e = sm.rmse(&merged, &frames);
    // The elementless root hands over to its only child either way; the hinge is the test.
    assert!(
        merged.len() <= 2,
        "{} joints: {:?}",
        merged.len(),
        merged.joints
    );
    assert!(
        e <= err * (1.0 + o.merge_rel) + o.merge_tol * diag,
        "{e} vs {err}"
    );
    assert!(
        merged
            .joints
            .iter()
            .any(|j| (*j - DVec3::X).length() < 0.03),
        "no pivot on the hinge: {:?}",
        merged.joints
    );
    // Without the pivot refinement the elementless bone stays.
    let fixed = super::RigOptions {
        refine_joints: false,
        ..super::RigOptions::default()
    };
    let (kept, _) = super::merge_rounds(cand, st, &pts, &frames, &fixed, diag);
    assert!(kept.len() >= 3, "{} joints without refinement", kept.len());
}

#[test]
fn a_part_split_over_two_weak_branches_folds_into_one_bone() {
    // 0 -> 1 -> 2 -> 3 and 1 -> 4 -> 5, with 1, 2 and 4 weak (the scaled two-part tube ended
    // so: its second part on bones 3 and 5). Folding 3 into 5 removes 3 and 2, not 1.
    let b = Bones::new(
        vec![None, Some(0), Some(1), Some(2), Some(1), Some(4)],
        (0..6).map(|i| DVec3::X * i as f64).collect(),
    );
    let weak = [false, true, true, false, true, false];
    let (nb, map, mut gone) = super::merge::fold(&b, 3, 5, &weak).expect("a fold");
    gone.sort_unstable();
    assert_eq!(gone, vec![2, 3]);
    assert_eq!(nb.parents, vec![None, Some(0), Some(1), Some(2)]);
    assert_eq!((map[2], map[3]), (map[5], map[5]), "their elements go to 5");
    assert_eq!(nb.joints[map[5]], b.joints[5]);
    // Not a leaf, no weak bone above, or onto its own chain: no fold.
    assert!(super::merge::fold(&b, 2, 5, &weak).is_none());
    assert!(super::merge::fold(&b, 3, 5, &[false; 6]).is_none());
    assert!(super::merge::fold(&b, 3, 2, &weak).is_none());
    assert!(super::merge::fold(&b, 3, 3, &weak).is_none());
}

#[test]
fn hardened_weights_put_each_element_wholly_on_its_dominant_bone() {
    let w = fit::Weights {
        k: 3,
        bone: vec![2, 5, 1, 4, 0, 0],
        w: vec![0.2, 0.7, 0.1, 0.6, 0.4, 0.0],
    };
    let h = w.hardened();
    assert_eq!(h.bone, vec![5, 0, 0, 4, 0, 0]);
    assert_eq!(h.w, vec![1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
    assert_eq!(h.support(6), vec![0.0, 0.0, 0.0, 0.0, 1.0, 1.0]);
}

#[test]
fn a_reattachment_moves_a_bone_up_and_drops_the_weak_chain_above_it() {
    // 0 -> 1 -> 2 -> 3 -> 4 with 2 and 3 weak: bone 4 goes to 0, 2 and 3 go, 1 stays.
    let b = Bones::new(
        vec![None, Some(0), Some(1), Some(2), Some(3)],
        (0..5).map(|i| DVec3::X * i as f64).collect(),
    );
    let weak = [false, false, true, true, false];
    let (nb, map, mut gone) = super::merge::reattach(&b, 4, 0, &weak).expect("a reattachment");
    gone.sort_unstable();
    assert_eq!(gone, vec![2, 3]);
    assert_eq!(nb.parents, vec![None, Some(0), Some(0)]);
    assert_eq!(nb.joints[map[4]], b.joints[4]);
    assert_eq!(
        (map[2], map[3]),
        (1, 1),
        "the weak bones' elements go to the bone above them"
    );
    // Up to the strong parent of the chain only: the chain goes, the bone hangs from 1.
    let (nb, _, _) = super::merge::reattach(&b, 4, 1, &weak).expect("a chain merge");
    assert_eq!(nb.parents, vec![None, Some(0), Some(1)]);
    // Onto another branch that comes later in the order: parents still come first.
    let mut forked = b.clone();
    forked.parents.push(Some(0));
    forked.joints.push(DVec3::Y);
    let (nb, map, _) =
        super::merge::reattach(&forked, 4, 5, &[false, false, true, true, false, false])
            .expect("a move across branches");
    assert_eq!(nb.parents[map[4]], Some(map[5]));
    assert!(nb
        .parents
        .iter()
        .enumerate()
        .all(|(i, p)| p.is_none_or(|p| p < i)));
    assert!(
        super::merge::reattach(&b, 1, 4, &weak).is_none(),
        "not below itself"
    );
    // Nothing weak between the bone and the ancestor: no move.
    assert!(super::merge::reattach(&b, 4, 0, &[false; 5]).is_none());
    // A weak bone with a second child stays, and then nothing goes.
    let mut branched = b.clone();
    branched.parents.push(Some(3));
    branched.joints.push(DVec3::Y);
    assert!(
        super::merge::reattach(&branched, 4, 0, &[false, false, true, true, false, false])
            .is_none()
    );
}

#[test]
fn a_part_hung_on_the_wrong_branch_is_reattached_where_it_turns() {
    // A torso at the origin with an arm along +x and a leg along -y, each turning about the
    // origin. The candidate skeleton hangs the leg below the arm's tip through two bones
    // with no elements, which let the leg's pivot follow it; no merge of single bones can
    // remove them (each leaves the leg turning about a point on the arm's branch).
    let gt = Bones::new(
        vec![None, Some(0), Some(0)],
        vec![DVec3::ZERO, DVec3::X, -DVec3::Y],
    );
    let mut pts = Vec::new();
    let mut bone = Vec::new();
    for (a, b, c) in (0..27).map(|i| (i % 3, (i / 3) % 3, i / 9)) {
        pts.push(DVec3::new(a as f64 - 1.0, b as f64 - 1.0, c as f64 - 1.0) * 0.1);
        bone.push(0);
    }
    for i in 0..40 {
        let (along, phi) = (0.2 + 0.7 * (i / 4) as f64 / 9.0, (i % 4) as f64 * 1.5708);
        let (u, w) = (0.05 * phi.cos(), 0.05 * phi.sin());
        pts.push(DVec3::new(along, u, w));
        bone.push(1);
        pts.push(DVec3::new(u, -along, w));
        bone.push(2);
    }
    let poses: Vec<Pose> = (0..16)
        .map(|f| {
            let s = f as f64 / 16.0 * std::f64::consts::TAU;
            Pose::new(
                vec![
                    DQuat::from_rotation_y(0.1 * s.sin()),
                    DQuat::from_rotation_z(0.8 * s.sin()),
                    DQuat::from_rotation_x(0.6 * (s + 1.0).sin()),
                ],
                DVec3::new(0.05 * s.cos(), 0.0, 0.0),
            )
        })
        .collect();
    let seq = skin_rigid(&gt, &pts, &bone, &poses, 1.0 / 24.0);
    let frames = frames_of(&seq);
    let cand = Bones::new(
        vec![None, Some(0), Some(1), Some(2), Some(3)],
        vec![
            DVec3::ZERO,
            DVec3::X,
            DVec3::new(0.6, -0.5, 0.0),
            DVec3::new(0.05, -0.15, 0.0),
            -DVec3::Y,
        ],
    );
    let diag = 2.0;
    let o = super::RigOptions::default();
    // The candidate fit: each part on its own bone, the poses fitted through the chain.
    let leg_on_chain: Vec<usize> = bone.iter().map(|&j| if j == 2 { 4 } else { j }).collect();
    let w = hard_weights(&leg_on_chain);
    let pb = fit::Problem::new(&cand, &pts, &w);
    let poses = fit::fit_poses(&pb, &frames, &vec![Pose::identity(5); frames.len()], &o.fit);
    let st = fit::Fit {
        w,
        poses,
        rest: pts.clone(),
    };
    let err = st.rmse(&cand, &frames);
    let (merged, sm) = super::merge_rounds(cand, st, &pts, &frames, &o, diag);
    let e = sm.rmse(&merged, &frames);
    assert_eq!(merged.len(), 3, "{:?}", merged.parents);
    let leg = sm.w.dominant(pts.len() - 1);
    assert_eq!(merged.parents[leg], Some(0), "the leg hangs from the torso");
    assert!(
        e <= err * (1.0 + o.merge_rel) + o.merge_tol * diag,
        "{e} vs {err}"
    );
}

#[test]
fn the_structure_search_sees_every_other_frame_and_gives_back_all_of_them() {
    // Poses turning at a constant rate: a pose between two strided frames is their slerp.
    let fit_of = |frames: usize| fit::Fit {
        w: fit::Weights {
            k: 1,
            bone: vec![0],
            w: vec![1.0],
        },
        poses: (0..frames)
            .map(|f| {
                Pose::new(
                    vec![DQuat::from_rotation_z(0.05 * f as f64)],
                    DVec3::X * f as f64,
                )
            })
            .collect(),
        rest: vec![DVec3::ZERO],
    };
    let frame = [[0.0f32; 3]];
    for frames in [35, 36] {
        let st = fit_of(frames);
        let targets = vec![&frame[..]; frames];
        let s = super::Strided::new(&targets);
        assert_eq!((s.stride, s.targets.len()), (2, frames.div_ceil(2)));
        // The search's fit on the strided frames: every other pose.
        let searched = fit::Fit {
            poses: st.poses.iter().step_by(2).cloned().collect(),
            ..fit_of(0)
        };
        let back = s.unstride(searched, frames);
        assert_eq!(back.poses.len(), frames);
        for f in 0..frames - 1 {
            let (p, q) = (&back.poses[f], &st.poses[f]);
            assert!(p.local[0].dot(q.local[0]).abs() > 1.0 - 1e-12, "frame {f}");
            assert!((p.tau - q.tau).length() < 1e-9, "frame {f}");
        }
        // An even count's last frame has no strided frame after it: it keeps the one before.
        let last = &back.poses[frames - 1];
        let kept = if frames % 2 == 0 {
            frames - 2
        } else {
            frames - 1
        };
        assert_eq!(last, &st.poses[kept]);
    }
    // Short captures are searched on every frame.
    let targets = vec![&frame[..]; 31];
    assert_eq!(super::Strided::new(&targets).targets.len(), 31);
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
        let o = super::RigOptions {
            pose_smooth,
            ..super::RigOptions::default()
        };
        super::rig_motion(&seq, None, None, None, &o).unwrap()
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

/// A two-bone tube whose outer bone telescopes along the tube (and turns a little) while the
/// inner one swings: the known skeleton (bone 2 sliding) and its poses.
fn telescope(frames: usize) -> (Bones, Vec<DVec3>, Vec<usize>, Vec<Pose>) {
    let (mut b, pts, bone) = tube(2, 1.0, 0.15, 8, 12);
    b.sliding[2] = true;
    let poses = (0..frames)
        .map(|t| {
            let s = t as f64 / frames as f64 * std::f64::consts::TAU;
            let mut p = Pose::new(
                vec![
                    DQuat::from_rotation_z(0.6 * s.sin()),
                    DQuat::from_rotation_y(0.3 * s.cos()),
                    DQuat::from_rotation_x(0.05 * s.sin()),
                ],
                DVec3::new(0.1 * s.sin(), 0.0, 0.0),
            );
            p.slide[2] = DVec3::X * (0.4 * (1.0 - s.cos()));
            p
        })
        .collect();
    (b, pts, bone, poses)
}

#[test]
fn a_sliding_bone_round_trips_through_world_transforms_and_is_fitted_closely() {
    let (b, pts, bone, poses) = telescope(16);
    for p in &poses {
        let back = fit::pose_from_globals(&b, &globals(&b, p));
        for (x, y) in back.slide.iter().zip(&p.slide) {
            assert!((*x - *y).length() < 1e-12, "{x} vs {y}");
        }
        assert!(back
            .local
            .iter()
            .zip(&p.local)
            .all(|(x, y)| x.angle_between(*y) < 1e-6));
    }
    let seq = skin_rigid(&b, &pts, &bone, &poses, 1.0 / 24.0);
    let slid = fit::fit(&b, &pts, &frames_of(&seq), &FitOptions::default(), 2.0);
    let e = slid.rmse(&b, &frames_of(&seq));
    // The same bones that may only turn cannot follow the slide.
    let turning = Bones::new(b.parents.clone(), b.joints.clone());
    let e_turn = fit::fit(
        &turning,
        &pts,
        &frames_of(&seq),
        &FitOptions::default(),
        2.0,
    )
    .rmse(&turning, &frames_of(&seq));
    eprintln!("telescope rmse sliding {e}, turning only {e_turn}");
    // 2.2e-5 of a 2-long tube (3.2e-4 while Levenberg-Marquardt left the slides to the block
    // sweeps).
    assert!(e < 1e-4, "rmse {e}");
    assert!(e_turn > 100.0 * e, "turning only {e_turn} vs {e}");
}

#[test]
fn a_telescoping_part_gets_one_sliding_joint_that_saves_loads_and_exports() {
    let (b, pts, bone, poses) = telescope(24);
    let seq = skin_rigid(&b, &pts, &bone, &poses, 1.0 / 24.0);
    let r = super::rig_motion(&seq, None, None, None, &super::RigOptions::default()).unwrap();
    let sliding = r.rig.animation.sliding();
    eprintln!(
        "telescope rig: parents {:?}, sliding {sliding:?}, rmse {} %, held-out {:?} %",
        r.rig.skeleton.parents, r.metrics.rmse_pct, r.metrics.rmse_heldout_pct
    );
    assert_eq!(sliding.iter().filter(|s| **s).count(), 1, "{sliding:?}");
    assert!(r.rig.skeleton.len() <= 3, "joints {}", r.rig.skeleton.len());
    assert!(r.metrics.rmse_pct < 0.01, "rmse {}", r.metrics.rmse_pct);
    let dir = std::env::temp_dir().join(format!("riggs-slide-{}", std::process::id()));
    r.rig.save(&dir).unwrap();
    assert_eq!(super::Rig::load(&dir).unwrap(), r.rig);
    // A slide on the root is refused (the root translation moves it).
    let mut bad = r.rig.clone();
    bad.animation.slides[0] = [0.1, 0.0, 0.0];
    let e = bad.validate().unwrap_err();
    assert!(e.contains("joint 0 is a root"), "{e}");
    std::fs::write(dir.join("slides.f32"), [0u8; 8]).unwrap();
    let e = super::Rig::load(&dir).unwrap_err().to_string();
    assert!(e.contains("slides.f32") && e.contains("bytes"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
    // The rig's animation (slides read back from it, as export and eval do) follows the capture.
    assert!(super::rig_rmse(&r.rig, &seq).unwrap() < 1e-3 * 2.0);
}

#[test]
fn a_slide_is_found_over_six_decades_of_scene_scale() {
    // 1/1024, 1e-2, 0.1, 10, 8192 and 1e4 give the same rig. At 1e-3 the search ends with 10
    // joints and no weak chain, with or without slides: the rounding of the scaled f32
    // positions changes the farthest-point ties of the regular tube (1/1024, exact in
    // binary, keeps them and the scale-1 skeleton). 1/1024 ended with one weak bone
    // emulating the slide (3 joints, 0.26 %) until a slide could replace a single weak bone
    // that it fits clearly better.
    let (b, pts, bone, poses) = telescope(24);
    let seq = skin_rigid(&b, &pts, &bone, &poses, 1.0 / 24.0);
    let o = super::RigOptions::default();
    let base = super::rig_motion(&seq, None, None, None, &o).unwrap();
    for s in [1.0 / 1024.0, 1e-2f32, 1e4] {
        let r = super::rig_motion(&scaled(&seq, s), None, None, None, &o).unwrap();
        assert_eq!(
            r.rig.skeleton.parents, base.rig.skeleton.parents,
            "scale {s}"
        );
        assert_eq!(
            r.rig.animation.sliding(),
            base.rig.animation.sliding(),
            "scale {s}"
        );
        assert!(
            r.metrics.rmse_pct < 0.01,
            "scale {s}: rmse {}",
            r.metrics.rmse_pct
        );
    }
}
