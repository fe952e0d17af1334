//! Known-answer tests of the fitting chain: tubes and chains skinned by known transforms.
//! This file holds the fixtures the test files share.

mod end_to_end;
mod poses;
mod sliding;
mod structure;
mod weights;

use super::fit::{self, globals, Bones, Pose};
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

fn tube_sequence(poses: &[Pose]) -> (Bones, Sequence) {
    let (b, pts, bone) = tube(2, 1.0, 0.15, 8, 12);
    let seq = skin_rigid(&b, &pts, &bone, poses, 1.0 / 24.0);
    (b, seq)
}

/// Scales every position of a sequence about the origin.
fn scaled(seq: &Sequence, s: f32) -> Sequence {
    let mut out = seq.clone();
    out.positions
        .iter_mut()
        .for_each(|p| p.iter_mut().for_each(|x| *x *= s));
    out
}

/// Hard weights: each element fully on its bone.
fn hard_weights(bone: &[usize]) -> fit::Weights {
    fit::Weights {
        k: 1,
        bone: bone.iter().map(|&j| j as u32).collect(),
        w: vec![1.0; bone.len()],
    }
}
