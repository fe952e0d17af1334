//! Sliding (prismatic) joints: forward kinematics, fits, the search that finds them, save
//! and load, over scene scales.

use super::{frames_of, scaled, skin_rigid, tube};
use crate::rig::fit::{self, globals, Bones, FitOptions, Pose};
use glam::{DQuat, DVec3};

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
    let r =
        crate::rig::rig_motion(&seq, None, None, None, &crate::rig::RigOptions::default()).unwrap();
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
    assert_eq!(crate::rig::Rig::load(&dir).unwrap(), r.rig);
    // A slide on the root is refused (the root translation moves it).
    let mut bad = r.rig.clone();
    bad.animation.slides[0] = [0.1, 0.0, 0.0];
    let e = bad.validate().unwrap_err();
    assert!(e.contains("joint 0 is a root"), "{e}");
    std::fs::write(dir.join("slides.f32"), [0u8; 8]).unwrap();
    let e = crate::rig::Rig::load(&dir).unwrap_err().to_string();
    assert!(e.contains("slides.f32") && e.contains("bytes"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
    // The rig's animation (slides read back from it, as export and eval do) follows the capture.
    assert!(crate::rig::rig_rmse(&r.rig, &seq).unwrap() < 1e-3 * 2.0);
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
    let o = crate::rig::RigOptions::default();
    let base = crate::rig::rig_motion(&seq, None, None, None, &o).unwrap();
    for s in [1.0 / 1024.0, 1e-2f32, 1e4] {
        let r = crate::rig::rig_motion(&scaled(&seq, s), None, None, None, &o).unwrap();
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
