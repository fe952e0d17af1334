//! The creature zoo. Every creature is 1-2 units tall or long, centred near the origin,
//! Y up, and (except the BVH walker) in its rest pose at u = 0.

use super::creature::{Builder, Creature, Pose};
use super::SynthError;
use crate::io::bvh::{Bvh, Channel};
use glam::{Quat, Vec3};
use std::f32::consts::{PI, TAU};
use std::path::Path;

/// Where the walker's motion is looked for by default (relative to the working folder).
pub const DEFAULT_BVH: &str = "../shared/data/bvh/walk.bvh";

/// (name, description) of every creature.
pub const ZOO: &[(&str, &str)] = &[
    ("snake", "a bending chain of 8 capsules, a travelling wave along its body"),
    ("jumpingjack", "a humanoid doing jumping jacks (arms and legs swing out, body hops)"),
    ("quadruped", "a four-legged animal walking in place, diagonal gait, wagging tail"),
    (
        "robotarm",
        "a robot arm: turret, shoulder and elbow hinges, a sliding (prismatic) forearm, a wrist hinge that never moves, a two-finger gripper",
    ),
    ("walker", "a capsule body driven by a BVH walk (default ../shared/data/bvh/walk.bvh)"),
];

/// Builds the creature called `name`; `bvh` is the walker's motion file.
pub fn build(name: &str, bvh: &Path) -> Result<Creature, SynthError> {
    match name {
        "snake" => snake(),
        "jumpingjack" => jumping_jack(),
        "quadruped" => quadruped(),
        "robotarm" => robot_arm(),
        "walker" => walker(bvh),
        _ => Err(SynthError::UnknownCreature(
            name.to_string(),
            ZOO.iter().map(|z| z.0).collect::<Vec<_>>().join(", "),
        )),
    }
}

/// Distinct, mid-saturation part colours.
const PALETTE: [[f32; 3]; 10] = [
    [0.85, 0.33, 0.24],
    [0.25, 0.55, 0.85],
    [0.95, 0.75, 0.2],
    [0.3, 0.7, 0.35],
    [0.65, 0.4, 0.8],
    [0.95, 0.55, 0.65],
    [0.2, 0.75, 0.75],
    [0.6, 0.45, 0.3],
    [0.55, 0.6, 0.65],
    [0.9, 0.9, 0.85],
];

fn rot(axis: Vec3, angle: f32) -> Quat {
    Quat::from_axis_angle(axis, angle)
}

fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn snake() -> Result<Creature, SynthError> {
    const SEG: usize = 8;
    let mut b = Builder::default();
    let len = 1.8 / SEG as f32;
    let mut prev = None;
    for i in 0..SEG {
        let at = Vec3::new(-0.9 + i as f32 * len, 0.0, 0.0);
        prev = Some(b.joint(&format!("seg{i}"), prev, at));
    }
    for i in 0..SEG {
        let r = 0.035 + 0.04 * (i as f32 / (SEG - 1) as f32);
        let to = Vec3::new(-0.9 + (i + 1) as f32 * len, 0.0, 0.0);
        b.limb(i, to, r, PALETTE[i % 2 + 2 * (i % 3 == 0) as usize], true);
    }
    let head = Vec3::new(0.9 + 0.06, 0.0, 0.0);
    b.blob(SEG - 1, head, Vec3::new(0.11, 0.06, 0.085), PALETTE[3]);
    let (skeleton, mesh) = b.finish();
    let motion = Box::new(move |u: f32| {
        // Ramp the wave in so u = 0 is the straight rest pose.
        let env = smoothstep(0.0, 0.15, u);
        let mut p = Pose::rest(SEG);
        for i in 0..SEG {
            let ph = TAU * 2.0 * u - 0.8 * i as f32;
            let yaw = 0.38 * env * ph.sin();
            let pitch = if i >= SEG - 3 {
                0.18 * env * (0.5 * ph).sin()
            } else {
                0.0
            };
            p.rotations[i] = rot(Vec3::Y, yaw) * rot(Vec3::Z, pitch);
        }
        p
    });
    Creature::new("snake", skeleton, mesh, 2.0, motion)
}

fn jumping_jack() -> Result<Creature, SynthError> {
    let mut b = Builder::default();
    let v = Vec3::new;
    let pelvis = b.joint("pelvis", None, v(0.0, 0.0, 0.0));
    let chest = b.joint("chest", Some(pelvis), v(0.0, 0.1, 0.0));
    let neck = b.joint("neck", Some(chest), v(0.0, 0.5, 0.0));
    let head = b.joint("head", Some(neck), v(0.0, 0.6, 0.0));
    let (skin, shirt, trousers, shoes) = (PALETTE[9], PALETTE[1], PALETTE[7], PALETTE[0]);
    b.blob(pelvis, v(0.0, 0.0, 0.0), v(0.16, 0.1, 0.1), trousers);
    b.capsule(
        chest,
        v(0.0, 0.14, 0.0),
        v(0.0, 0.38, 0.0),
        0.14,
        shirt,
        true,
    );
    b.limb(neck, v(0.0, 0.62, 0.0), 0.05, skin, true);
    b.blob(head, v(0.0, 0.73, 0.0), v(0.1, 0.12, 0.11), skin);
    let mut arms = [0; 4];
    let mut legs = [0; 4];
    for (k, side) in [1.0f32, -1.0].into_iter().enumerate() {
        let n = if side > 0.0 { "l" } else { "r" };
        let sh = b.joint(
            &format!("{n}_shoulder"),
            Some(chest),
            v(0.21 * side, 0.44, 0.0),
        );
        let el = b.joint(&format!("{n}_elbow"), Some(sh), v(0.23 * side, 0.16, 0.0));
        b.limb(sh, b.at(el), 0.045, shirt, true);
        b.limb(el, v(0.24 * side, -0.1, 0.0), 0.038, skin, true);
        b.blob(
            el,
            v(0.245 * side, -0.16, 0.0),
            v(0.035, 0.055, 0.025),
            skin,
        );
        let hip = b.joint(&format!("{n}_hip"), Some(pelvis), v(0.1 * side, -0.05, 0.0));
        let kn = b.joint(&format!("{n}_knee"), Some(hip), v(0.1 * side, -0.46, 0.0));
        b.limb(hip, b.at(kn), 0.065, trousers, true);
        b.limb(kn, v(0.1 * side, -0.83, 0.0), 0.05, trousers, true);
        b.blob(kn, v(0.1 * side, -0.87, 0.04), v(0.045, 0.03, 0.09), shoes);
        arms[2 * k] = sh;
        arms[2 * k + 1] = el;
        legs[2 * k] = hip;
        legs[2 * k + 1] = kn;
    }
    let (skeleton, mesh) = b.finish();
    let j = skeleton.len();
    let motion = Box::new(move |u: f32| {
        // Two jacks per clip; a in [0, 1] is how far the limbs are out.
        let ph = TAU * 2.0 * u;
        let a = 0.5 * (1.0 - ph.cos());
        let mut p = Pose::rest(j);
        p.root = Vec3::new(0.0, 0.1 * ph.sin().abs(), 0.0);
        p.rotations[chest] = rot(Vec3::Y, 0.08 * ph.sin());
        p.rotations[neck] = rot(Vec3::X, 0.1 * ph.sin());
        p.rotations[head] = rot(Vec3::Y, 0.15 * (0.5 * ph).sin());
        for (k, side) in [1.0f32, -1.0].into_iter().enumerate() {
            p.rotations[arms[2 * k]] = rot(Vec3::Z, side * 2.5 * a);
            p.rotations[arms[2 * k + 1]] = rot(Vec3::Z, side * 0.35 * a);
            p.rotations[legs[2 * k]] = rot(Vec3::Z, side * 0.32 * a);
            p.rotations[legs[2 * k + 1]] = rot(Vec3::X, 0.25 * (2.0 * ph).sin().abs());
        }
        p
    });
    Creature::new("jumpingjack", skeleton, mesh, 2.0, motion)
}

fn quadruped() -> Result<Creature, SynthError> {
    let mut b = Builder::default();
    let v = Vec3::new;
    let (fur, belly, dark) = (PALETTE[7], PALETTE[2], PALETTE[8]);
    let body = b.joint("body", None, v(0.0, 0.15, 0.0));
    let neck = b.joint("neck", Some(body), v(0.38, 0.25, 0.0));
    let head = b.joint("head", Some(neck), v(0.58, 0.47, 0.0));
    let tail = b.joint("tail", Some(body), v(-0.44, 0.22, 0.0));
    b.blob(body, v(0.0, 0.15, 0.0), v(0.46, 0.17, 0.19), fur);
    b.blob(body, v(0.02, 0.07, 0.0), v(0.34, 0.1, 0.15), belly);
    b.limb(neck, b.at(head), 0.08, fur, true);
    b.blob(head, v(0.7, 0.5, 0.0), v(0.15, 0.09, 0.09), fur);
    b.blob(head, v(0.62, 0.6, 0.06), v(0.03, 0.06, 0.02), dark);
    b.blob(head, v(0.62, 0.6, -0.06), v(0.03, 0.06, 0.02), dark);
    b.limb(tail, v(-0.78, 0.36, 0.0), 0.035, dark, true);
    let mut legs = Vec::new();
    for (name, x, z, phase) in [
        ("fl", 0.3, 0.13, 0.0),
        ("fr", 0.3, -0.13, PI),
        ("bl", -0.3, 0.13, PI),
        ("br", -0.3, -0.13, 0.0),
    ] {
        let hip = b.joint(&format!("{name}_hip"), Some(body), v(x, 0.05, z));
        let knee = b.joint(&format!("{name}_knee"), Some(hip), v(x, -0.27, z));
        b.limb(hip, b.at(knee), 0.06, fur, true);
        b.limb(knee, v(x, -0.58, z), 0.045, fur, true);
        b.blob(knee, v(x + 0.03, -0.62, z), v(0.06, 0.03, 0.045), dark);
        legs.push((hip, knee, phase));
    }
    let (skeleton, mesh) = b.finish();
    let j = skeleton.len();
    let motion = Box::new(move |u: f32| {
        // Two strides per clip, diagonal legs together; knees flex only one way.
        let ph = TAU * 2.0 * u;
        let mut p = Pose::rest(j);
        p.root = Vec3::new(0.0, 0.02 * (2.0 * ph).sin(), 0.0);
        p.rotations[body] = rot(Vec3::X, 0.03 * ph.sin());
        p.rotations[neck] = rot(Vec3::Z, 0.1 * (2.0 * ph).sin());
        p.rotations[head] = rot(Vec3::Y, 0.2 * ph.sin());
        p.rotations[tail] = rot(Vec3::Y, 0.5 * (2.0 * ph).sin());
        for &(hip, knee, phase) in &legs {
            let s = ph + phase;
            p.rotations[hip] = rot(Vec3::Z, 0.4 * s.sin());
            let bend = if phase == 0.0 { s.sin() } else { -s.sin() };
            p.rotations[knee] = rot(Vec3::Z, -0.5 * bend.max(0.0));
        }
        p
    });
    Creature::new("quadruped", skeleton, mesh, 2.0, motion)
}

fn robot_arm() -> Result<Creature, SynthError> {
    let mut b = Builder::default();
    let v = Vec3::new;
    let (steel, orange, dark, yellow) = (PALETTE[8], PALETTE[0], [0.2, 0.2, 0.25], PALETTE[2]);
    let base = b.joint("base", None, v(0.0, -0.8, 0.0));
    let turret = b.joint("turret", Some(base), v(0.0, -0.7, 0.0));
    let shoulder = b.joint("shoulder", Some(turret), v(0.0, -0.5, 0.0));
    let elbow = b.joint("elbow", Some(shoulder), v(0.0, 0.15, 0.0));
    let slide = b.joint("slide", Some(elbow), v(0.5, 0.15, 0.0));
    let wrist = b.joint("wrist", Some(slide), v(0.78, 0.15, 0.0));
    let finger_a = b.joint("finger_a", Some(wrist), v(0.9, 0.15, 0.05));
    let finger_b = b.joint("finger_b", Some(wrist), v(0.9, 0.15, -0.05));
    // Rigid parts throughout: a machine has no soft tissue.
    b.blob(base, v(0.0, -0.8, 0.0), v(0.32, 0.07, 0.32), dark);
    b.capsule(
        turret,
        v(0.0, -0.7, 0.0),
        v(0.0, -0.55, 0.0),
        0.13,
        steel,
        false,
    );
    b.blob(shoulder, v(0.0, -0.5, 0.0), v(0.1, 0.1, 0.13), yellow);
    b.capsule(
        shoulder,
        v(0.0, -0.45, 0.0),
        v(0.0, 0.1, 0.0),
        0.075,
        orange,
        false,
    );
    b.blob(elbow, v(0.0, 0.15, 0.0), v(0.085, 0.085, 0.11), yellow);
    b.capsule(
        elbow,
        v(0.06, 0.15, 0.0),
        v(0.5, 0.15, 0.0),
        0.07,
        orange,
        false,
    );
    b.capsule(
        slide,
        v(0.35, 0.15, 0.0),
        v(0.72, 0.15, 0.0),
        0.042,
        steel,
        false,
    );
    // The wrist: a hinge drum across the arm that is bolted still.
    b.capsule(
        wrist,
        v(0.78, 0.15, -0.08),
        v(0.78, 0.15, 0.08),
        0.05,
        yellow,
        false,
    );
    b.capsule(
        wrist,
        v(0.78, 0.15, 0.0),
        v(0.88, 0.15, 0.0),
        0.055,
        dark,
        false,
    );
    for (f, z) in [(finger_a, 0.05f32), (finger_b, -0.05)] {
        b.capsule(f, v(0.9, 0.15, z), v(1.02, 0.15, z), 0.018, steel, false);
    }
    let (skeleton, mesh) = b.finish();
    let j = skeleton.len();
    let motion = Box::new(move |u: f32| {
        let ph = TAU * u;
        let mut p = Pose::rest(j);
        p.rotations[turret] = rot(Vec3::Y, 1.2 * ph.sin());
        p.rotations[shoulder] = rot(Vec3::Z, -0.45 * (2.0 * ph).sin());
        p.rotations[elbow] = rot(Vec3::Z, 0.5 * (1.0 - (2.0 * ph).cos()) * 0.6);
        p.slides[slide] = Vec3::new(0.09 * (1.0 - (3.0 * ph).cos()), 0.0, 0.0);
        let grip = 0.25 * (1.0 - (4.0 * ph).cos());
        p.rotations[finger_a] = rot(Vec3::Y, -grip);
        p.rotations[finger_b] = rot(Vec3::Y, grip);
        p
    });
    let mut c = Creature::new("robotarm", skeleton, mesh, 2.0, motion)?;
    c.static_joints = vec![base, wrist];
    c.prismatic_joints = vec![slide];
    Ok(c)
}

/// Capsule radius for a BVH bone, by the usual mocap joint names, as a fraction of height.
fn bone_radius(name: &str) -> f32 {
    let n = name.to_ascii_lowercase();
    let table: [(&str, f32); 14] = [
        ("finger", 0.011),
        ("index", 0.011),
        ("thumb", 0.011),
        ("hand", 0.022),
        ("forearm", 0.024),
        ("arm", 0.03),
        ("shoulder", 0.03),
        ("neck", 0.03),
        ("head", 0.06),
        ("toe", 0.02),
        ("foot", 0.028),
        ("upleg", 0.045),
        ("leg", 0.034),
        ("hip", 0.05),
    ];
    table
        .iter()
        .find(|(k, _)| n.contains(k))
        .map_or(0.06, |&(_, r)| r)
}

fn walker(path: &Path) -> Result<Creature, SynthError> {
    if !path.is_file() {
        return Err(SynthError::MissingBvh(path.to_path_buf()));
    }
    let bvh = crate::io::bvh::read(path)?;
    walker_from(&bvh).map_err(|e| match e {
        SynthError::Option(m) => SynthError::Option(format!("{}: {m}", path.display())),
        e => e,
    })
}

/// A body of capsules along the bones of `bvh`, scaled to 1.7 units tall and driven by it.
pub fn walker_from(bvh: &Bvh) -> Result<Creature, SynthError> {
    let rest = bvh.rest_positions();
    let (lo, hi) = crate::scene::bbox(&rest);
    let height = (hi[1] - lo[1]).max(1e-6);
    let scale = 1.7 / height;
    let first = reference_frames(bvh);
    let poses: Vec<_> = (first..bvh.frames).map(|t| bvh.pose(t)).collect();
    if poses.len() < 2 {
        return Err(SynthError::Option(format!(
            "the BVH clip has {} moving frame(s); the walker needs at least 2",
            poses.len()
        )));
    }
    // Walk on a treadmill: remove the straight-line progress over the clip (keeping sway
    // and bob) and centre the root's mean position, so the body stays large in view.
    let n = poses.len();
    let (r0, r1) = (poses[0].root_translation, poses[n - 1].root_translation);
    let drift = |k: usize| (r1 - r0) * Vec3::new(1.0, 0.0, 1.0) * (k as f32 / (n - 1) as f32);
    let roots: Vec<Vec3> = (0..n)
        .map(|k| poses[k].root_translation - drift(k))
        .collect();
    let mean = roots.iter().copied().sum::<Vec3>() / n as f32;
    let mut b = Builder::default();
    let mut ends: Vec<Vec<Vec3>> = vec![Vec::new(); bvh.len()];
    for ((name, &parent), &r) in bvh.names.iter().zip(&bvh.parents).zip(&rest) {
        b.joint(name, parent, Vec3::from(r) * scale);
        if let Some(p) = parent {
            ends[p].push(Vec3::from(r) * scale);
        }
    }
    for &(j, o) in &bvh.end_sites {
        ends[j].push((Vec3::from(rest[j]) + Vec3::from(o)) * scale);
    }
    for (j, to) in ends.iter().enumerate() {
        let r = bone_radius(&bvh.names[j]) * 1.7;
        let from = b.at(j);
        let color = PALETTE[j % PALETTE.len()];
        let mut any = false;
        for &t in to {
            if (t - from).length() > 0.2 * r {
                b.limb(j, t, r, color, true);
                any = true;
            }
        }
        if !any && to.is_empty() {
            b.blob(j, from, Vec3::splat(r), color);
        }
    }
    let (skeleton, mesh) = b.finish();
    let duration = bvh.frame_time * (n - 1) as f32;
    let motion = Box::new(move |u: f32| {
        let f = u.clamp(0.0, 1.0) * (n - 1) as f32;
        let i = (f.floor() as usize).min(n - 2);
        let a = f - i as f32;
        let (p0, p1) = (&poses[i], &poses[i + 1]);
        let mut p = Pose::rest(p0.rotations.len());
        for (k, r) in p.rotations.iter_mut().enumerate() {
            *r = p0.rotations[k].slerp(p1.rotations[k], a);
        }
        p.root = (roots[i].lerp(roots[i + 1], a) - mean) * scale;
        p
    });
    Creature::new("walker", skeleton, mesh, duration, motion)
}

/// Leading frames to skip: mocap exports often start with a reference pose (a T-pose)
/// that the second frame leaves in one jump far larger than any later step.
fn reference_frames(bvh: &Bvh) -> usize {
    let c = bvh.channel_count();
    if bvh.frames < 3 || c == 0 {
        return 0;
    }
    let step = |t: usize| {
        let (a, b) = (
            &bvh.values[t * c..(t + 1) * c],
            &bvh.values[(t + 1) * c..(t + 2) * c],
        );
        bvh.channels
            .iter()
            .flatten()
            .zip(a.iter().zip(b))
            .filter(|(ch, _)| {
                matches!(
                    ch,
                    Channel::Xrotation | Channel::Yrotation | Channel::Zrotation
                )
            })
            .map(|(_, (x, y))| (x - y).abs())
            .fold(0.0f32, f32::max)
    };
    let mut later: Vec<f32> = (1..bvh.frames - 1).map(step).collect();
    later.sort_by(f32::total_cmp);
    let typical = later[later.len() / 2];
    usize::from(step(0) > 10.0 * typical.max(0.1))
}
