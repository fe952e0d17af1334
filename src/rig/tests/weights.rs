//! The weight and rest-shape solves, and the polish that uses them.

use super::{bending_poses, frames_of, skin_rigid, tube};
use crate::rig::fit::{self, globals, Bones, Pose};
use crate::scene::Sequence;
use glam::DVec3;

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
    let gs: Vec<Vec<crate::rig::math::Rigid>> = poses.iter().map(|p| globals(&b, p)).collect();
    let bones = [1u32, 2, 3, 0];
    for i in [0, 17, pts.len() - 1] {
        let q = fit::weight_normal_matrix(&b, &pts, &targets, &poses, i, &bones);
        for (a, &ba) in bones.iter().enumerate() {
            for (c, &bc) in bones.iter().enumerate() {
                let want: f64 = targets
                    .iter()
                    .zip(&gs)
                    .map(|(t, g)| {
                        let y = crate::rig::math::v(t[i]);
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
        let o = crate::rig::RigOptions {
            polish_rounds,
            split_rounds: 0,
            ..crate::rig::RigOptions::default()
        };
        crate::rig::rig_motion(&seq, None, None, None, &o)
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
    let held = |m: &crate::rig::Metrics| m.rmse_heldout_pct.unwrap_or(f64::INFINITY);
    assert!(
        held(&polished) < 1.01 * held(&raw),
        "held-out {} % against {} %",
        held(&polished),
        held(&raw)
    );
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
