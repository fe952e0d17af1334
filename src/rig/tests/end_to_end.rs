//! `rig_motion` on whole captures: static, rigid and one-frame input, bad input, scene
//! scale, disconnected objects, repeatability, and the rig folder's round trip.

use super::{bending_poses, scaled, skin_rigid, tube, tube_sequence};
use crate::rig::fit::{globals, Pose};
use crate::scene::Sequence;
use glam::{DQuat, DVec3};

#[test]
fn static_capture_gives_one_root() {
    let (_, seq) = tube_sequence(&vec![Pose::identity(3); 8]);
    let r =
        crate::rig::rig_motion(&seq, None, None, None, &crate::rig::RigOptions::default()).unwrap();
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
    let r =
        crate::rig::rig_motion(&seq, None, None, None, &crate::rig::RigOptions::default()).unwrap();
    assert_eq!(r.rig.skeleton.len(), 1);
    assert!(r.metrics.rmse_pct < 1e-3, "rmse {}", r.metrics.rmse_pct);
}

#[test]
fn bending_tube_keeps_a_moving_joint_and_fits() {
    let (_, seq) = tube_sequence(&bending_poses(3, 20, 0.8));
    let r =
        crate::rig::rig_motion(&seq, None, None, None, &crate::rig::RigOptions::default()).unwrap();
    assert!(r.rig.skeleton.len() >= 2, "joints {}", r.rig.skeleton.len());
    assert!(r.metrics.rmse_pct < 1.0, "rmse {}", r.metrics.rmse_pct);
    assert!(r.metrics.rmse_heldout_pct.is_some());
    assert_eq!(r.rig.animation.times, seq.times);
}

#[test]
fn one_frame_rigs_without_held_out_frames() {
    let (_, seq) = tube_sequence(&bending_poses(3, 1, 0.8));
    let r =
        crate::rig::rig_motion(&seq, None, None, None, &crate::rig::RigOptions::default()).unwrap();
    assert_eq!(r.rig.animation.frames(), 1);
    assert!(r.metrics.rmse_heldout_pct.is_none());
    assert!(r.metrics.rmse_pct < 1e-3);
}

#[test]
fn nan_input_is_a_clear_error() {
    let (_, mut seq) = tube_sequence(&bending_poses(3, 4, 0.8));
    seq.positions[2 * seq.n + 5][1] = f32::NAN;
    let e = crate::rig::rig_motion(&seq, None, None, None, &crate::rig::RigOptions::default())
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("element 5 at frame 2"), "{e}");
}

#[test]
fn rig_round_trips_through_its_folder_and_bad_files_are_refused() {
    let (_, seq) = tube_sequence(&bending_poses(3, 6, 0.8));
    let r =
        crate::rig::rig_motion(&seq, None, None, None, &crate::rig::RigOptions::default()).unwrap();
    let dir = std::env::temp_dir().join(format!("riggs-rig-{}", std::process::id()));
    r.rig.save(&dir).unwrap();
    let back = crate::rig::Rig::load(&dir).unwrap();
    assert_eq!(back, r.rig);
    // The rig's size in metres travels with it; a size that is no size is named.
    let mut sized = r.rig.clone();
    sized.metres_per_unit = Some(0.25);
    sized.save(&dir).unwrap();
    assert_eq!(crate::rig::Rig::load(&dir).unwrap(), sized);
    let json = std::fs::read_to_string(dir.join("rig.json")).unwrap();
    for bad in ["0", "-1.0", "1e999"] {
        let text = json.replace(
            "\"metres_per_unit\": 0.25",
            &format!("\"metres_per_unit\": {bad}"),
        );
        assert_ne!(text, json);
        std::fs::write(dir.join("rig.json"), text).unwrap();
        let e = crate::rig::Rig::load(&dir).unwrap_err().to_string();
        assert!(
            e.contains("rig.json") && (e.contains("metres_per_unit") || e.contains("json")),
            "{bad}: {e}"
        );
    }
    r.rig.save(&dir).unwrap();
    std::fs::write(dir.join("weights.f32"), [0u8; 7]).unwrap();
    let e = crate::rig::Rig::load(&dir).unwrap_err().to_string();
    assert!(e.contains("weights.f32") && e.contains("bytes"), "{e}");
    // A header whose files point out of the folder is refused before anything is opened.
    let json = std::fs::read_to_string(dir.join("rig.json")).unwrap();
    for outside in ["/etc/passwd", "../weights.f32", "sub/weights.f32"] {
        let bad = json.replace("\"weights.f32\"", &format!("{outside:?}"));
        std::fs::write(dir.join("rig.json"), bad).unwrap();
        let e = crate::rig::Rig::load(&dir).unwrap_err().to_string();
        assert!(
            e.contains("rig.json") && e.contains("not a file name inside"),
            "{e}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn scene_scale_does_not_change_the_relative_error_or_the_joints() {
    let (_, seq) = tube_sequence(&bending_poses(3, 12, 0.8));
    let o = crate::rig::RigOptions::default();
    let base = crate::rig::rig_motion(&seq, None, None, None, &o).unwrap();
    for s in [1e-4f32, 1e4] {
        let r = crate::rig::rig_motion(&scaled(&seq, s), None, None, None, &o).unwrap();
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
    let r =
        crate::rig::rig_motion(&seq, None, None, None, &crate::rig::RigOptions::default()).unwrap();
    assert!(r.metrics.rmse_pct < 1.0, "rmse {}", r.metrics.rmse_pct);
    let (bo, rest, w, p) = crate::rig::rig_bones(&r.rig);
    // Each object on its own must be fitted too (not one averaged away).
    let n = a.n;
    for (name, range) in [("bending", 0..n), ("spinning", n..2 * n)] {
        let mut e = 0.0;
        for f in 0..16 {
            let g = globals(&bo, &p[f]);
            for i in range.clone() {
                e += (w.skin(i, rest[i], &g) - crate::rig::math::v(seq.frame(f)[i]))
                    .length_squared();
            }
        }
        let rms = (e / (16 * n) as f64).sqrt() / r.metrics.diagonal * 100.0;
        assert!(rms < 1.5, "{name} object rmse {rms} %");
    }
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
            let r =
                crate::rig::rig_motion(&seq, None, None, None, &crate::rig::RigOptions::default())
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
