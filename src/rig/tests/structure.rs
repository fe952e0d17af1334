//! The structure search: pivot refinement, splits, merges, folds, reattachments and the
//! strided frames it sees.

use super::{bending_poses, frames_of, hard_weights, skin_rigid, tube};
use crate::rig::fit::{self, Bones, FitOptions, Pose};
use crate::scene::Sequence;
use glam::{DQuat, DVec3};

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
    let r =
        crate::rig::rig_motion(&seq, None, None, None, &crate::rig::RigOptions::default()).unwrap();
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
    let o = FitOptions {
        hard_init: false,
        ..FitOptions::default()
    };
    let st = fit::fit(&b, &pts, &targets, &o, 2.0);
    let pb = fit::Problem::new(&b, &st.rest, &st.w);
    let fms = pb.frames_moments(&targets);
    let mut tried = 0;
    for j in 0..b.len() {
        for m in crate::rig::merge::merges_at(&b, j) {
            let s2 = crate::rig::search::carry_over(&b, &st, &m);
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
    let merges = crate::rig::merge::merges_at(&b, 2);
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
fn a_missed_hinge_is_found_by_splitting_the_bone() {
    // The tube bends at x = 1, but the skeleton has one straight bone from 0 to 2.4: the
    // split puts a joint halfway (1.2) and the pivot refinement moves it onto the hinge.
    let (_, pts, _, seq) = hinge_frames(0.9);
    let b = Bones::new(vec![None, Some(0)], vec![DVec3::ZERO, DVec3::X * 2.4]);
    let targets = frames_of(&seq);
    let o = crate::rig::RigOptions {
        split_rounds: 1,
        ..Default::default()
    };
    let st = fit::fit(&b, &pts, &targets, &o.fit, 2.0);
    let err = st.rmse(&b, &targets);
    let (nb, _, e2) = crate::rig::search::split_rounds(b, st, err, &pts, &targets, &o, 2.0);
    assert_eq!(nb.len(), 3);
    assert!(e2 < 0.25 * err, "rmse {err} -> {e2}");
    assert!(
        nb.joints.iter().any(|j| (*j - DVec3::X).length() < 0.02),
        "joints {:?}",
        nb.joints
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
    let o = crate::rig::RigOptions::default();
    let st = fit::fit(&cand, &pts, &frames, &o.fit, diag);
    let err = st.rmse(&cand, &frames);
    let (merged, sm) =
        crate::rig::search::merge_rounds(cand.clone(), st.clone(), &pts, &frames, &o, diag);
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
    let fixed = crate::rig::RigOptions {
        refine_joints: false,
        ..crate::rig::RigOptions::default()
    };
    let (kept, _) = crate::rig::search::merge_rounds(cand, st, &pts, &frames, &fixed, diag);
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
    let (nb, map, mut gone) = crate::rig::merge::fold(&b, 3, 5, &weak).expect("a fold");
    gone.sort_unstable();
    assert_eq!(gone, vec![2, 3]);
    assert_eq!(nb.parents, vec![None, Some(0), Some(1), Some(2)]);
    assert_eq!((map[2], map[3]), (map[5], map[5]), "their elements go to 5");
    assert_eq!(nb.joints[map[5]], b.joints[5]);
    // Not a leaf, no weak bone above, or onto its own chain: no fold.
    assert!(crate::rig::merge::fold(&b, 2, 5, &weak).is_none());
    assert!(crate::rig::merge::fold(&b, 3, 5, &[false; 6]).is_none());
    assert!(crate::rig::merge::fold(&b, 3, 2, &weak).is_none());
    assert!(crate::rig::merge::fold(&b, 3, 3, &weak).is_none());
}

#[test]
fn a_reattachment_moves_a_bone_up_and_drops_the_weak_chain_above_it() {
    // 0 -> 1 -> 2 -> 3 -> 4 with 2 and 3 weak: bone 4 goes to 0, 2 and 3 go, 1 stays.
    let b = Bones::new(
        vec![None, Some(0), Some(1), Some(2), Some(3)],
        (0..5).map(|i| DVec3::X * i as f64).collect(),
    );
    let weak = [false, false, true, true, false];
    let (nb, map, mut gone) = crate::rig::merge::reattach(&b, 4, 0, &weak).expect("a reattachment");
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
    let (nb, _, _) = crate::rig::merge::reattach(&b, 4, 1, &weak).expect("a chain merge");
    assert_eq!(nb.parents, vec![None, Some(0), Some(1)]);
    // Onto another branch that comes later in the order: parents still come first.
    let mut forked = b.clone();
    forked.parents.push(Some(0));
    forked.joints.push(DVec3::Y);
    let (nb, map, _) =
        crate::rig::merge::reattach(&forked, 4, 5, &[false, false, true, true, false, false])
            .expect("a move across branches");
    assert_eq!(nb.parents[map[4]], Some(map[5]));
    assert!(nb
        .parents
        .iter()
        .enumerate()
        .all(|(i, p)| p.is_none_or(|p| p < i)));
    assert!(
        crate::rig::merge::reattach(&b, 1, 4, &weak).is_none(),
        "not below itself"
    );
    // Nothing weak between the bone and the ancestor: no move.
    assert!(crate::rig::merge::reattach(&b, 4, 0, &[false; 5]).is_none());
    // A weak bone with a second child stays, and then nothing goes.
    let mut branched = b.clone();
    branched.parents.push(Some(3));
    branched.joints.push(DVec3::Y);
    assert!(crate::rig::merge::reattach(
        &branched,
        4,
        0,
        &[false, false, true, true, false, false]
    )
    .is_none());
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
        let (along, phi) = (
            0.2 + 0.7 * (i / 4) as f64 / 9.0,
            (i % 4) as f64 * std::f64::consts::FRAC_PI_2,
        );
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
    let o = crate::rig::RigOptions::default();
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
    let (merged, sm) = crate::rig::search::merge_rounds(cand, st, &pts, &frames, &o, diag);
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
        let s = crate::rig::search::Strided::new(&targets);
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
    assert_eq!(crate::rig::search::Strided::new(&targets).targets.len(), 31);
}
