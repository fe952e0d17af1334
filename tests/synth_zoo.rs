//! The creature zoo: every creature builds with valid weights, starts in its rest pose,
//! moves the joints it claims to move, and the rasterizer's mask covers its surface.

use glam::Vec3;
use riggs::scene::Camera;
use riggs::synth::{self, raster, SynthError};
use std::path::{Path, PathBuf};

const PROCEDURAL: [&str; 4] = ["snake", "jumpingjack", "quadruped", "robotarm"];

fn walk_bvh() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/bvh/walk.bvh");
    if p.is_file() {
        Some(p)
    } else {
        eprintln!("skipping the walker: {} is absent", p.display());
        None
    }
}

#[test]
fn every_creature_builds_with_normalised_weights_and_sane_size() {
    let mut names: Vec<&str> = PROCEDURAL.to_vec();
    let bvh = walk_bvh();
    if bvh.is_some() {
        names.push("walker");
    }
    for name in names {
        let c = synth::build(name, bvh.as_deref().unwrap_or(Path::new("-"))).unwrap();
        c.skeleton.validate().unwrap();
        c.weights.validate(c.skeleton.len()).unwrap();
        assert_eq!(c.weights.len(), c.mesh.len(), "{name}");
        for i in 0..c.weights.len() {
            let s: f32 = c.weights.slots(i).map(|(_, w)| w).sum();
            assert!((s - 1.0).abs() < 1e-5, "{name}: vertex {i} sums to {s}");
        }
        let gt = c.ground_truth(24).unwrap();
        let (lo, hi) = riggs::scene::bbox(&gt.sequence.positions);
        let extent = Vec3::from(hi) - Vec3::from(lo);
        let centre = (Vec3::from(hi) + Vec3::from(lo)) * 0.5;
        assert!(
            extent.max_element() > 1.0 && extent.max_element() < 2.6,
            "{name}: {extent}"
        );
        assert!(centre.length() < 0.6, "{name}: centred at {centre}");
        assert!(extent.y > 0.1, "{name}");
        assert!(c
            .mesh
            .faces
            .iter()
            .flatten()
            .all(|&v| (v as usize) < c.mesh.len()));
    }
}

#[test]
fn frame_zero_is_the_rest_mesh_and_later_frames_move() {
    for name in PROCEDURAL {
        let c = synth::build(name, Path::new("-")).unwrap();
        let gt = c.ground_truth(30).unwrap();
        for (p, r) in gt.sequence.frame(0).iter().zip(&c.mesh.vertices) {
            assert!((Vec3::from(*p) - *r).length() < 1e-6, "{name}");
        }
        for (p, r) in gt.joint_positions[..c.skeleton.len()]
            .iter()
            .zip(&c.skeleton.rest)
        {
            assert!((Vec3::from(*p) - Vec3::from(*r)).length() < 1e-6, "{name}");
        }
        let moved = gt
            .sequence
            .frame(10)
            .iter()
            .zip(&c.mesh.vertices)
            .map(|(p, r)| (Vec3::from(*p) - *r).length())
            .fold(0.0f32, f32::max);
        assert!(moved > 0.05, "{name} barely moves ({moved})");
        assert_eq!(gt.sequence.times[29], c.duration);
    }
}

#[test]
fn robot_arm_static_parts_are_not_moving_and_the_slider_slides() {
    let c = synth::build("robotarm", Path::new("-")).unwrap();
    let gt = c.ground_truth(40).unwrap();
    let j = c.skeleton.len();
    assert_eq!(c.static_joints.len(), 2);
    assert_eq!(gt.moving_joints(1e-5), j - c.static_joints.len());
    // The slide joint translates along its parent's axis without rotating relative to it.
    let s = c.prismatic_joints[0];
    let p = c.skeleton.parents[s].unwrap();
    let m = |f: usize, k: usize| glam::Mat4::from_cols_array(&gt.joint_transforms[f * j + k]);
    let rel = m(0, p).inverse() * m(0, s);
    let mut slid = 0.0f32;
    for f in 1..40 {
        let r = m(f, p).inverse() * m(f, s);
        let d = r * rel.inverse();
        assert!(glam::Mat3::from_mat4(d).abs_diff_eq(glam::Mat3::IDENTITY, 1e-4));
        slid = slid.max(d.w_axis.truncate().length());
    }
    assert!(slid > 0.1, "the slider moved only {slid}");
    for name in ["snake", "jumpingjack", "quadruped"] {
        let c = synth::build(name, Path::new("-")).unwrap();
        assert_eq!(
            c.ground_truth(40).unwrap().moving_joints(1e-5),
            c.skeleton.len(),
            "{name}"
        );
    }
}

#[test]
fn walker_follows_the_bvh_and_reports_a_missing_clip() {
    let e = synth::build("walker", Path::new("/nonexistent/walk.bvh"))
        .err()
        .unwrap();
    assert!(matches!(e, SynthError::MissingBvh(_)));
    assert!(e.to_string().contains("/nonexistent/walk.bvh") && e.to_string().contains("--bvh"));
    let e = synth::build("dragon", Path::new("-")).err().unwrap();
    assert!(e.to_string().contains("robotarm"), "{e}");
    let Some(p) = walk_bvh() else { return };
    let c = synth::build("walker", &p).unwrap();
    assert_eq!(c.skeleton.len(), 31);
    let bvh = riggs::io::bvh::read(&p).unwrap();
    // The first BVH frame is a reference T-pose and is skipped: 343 frames at 120 Hz.
    assert!((c.duration - 342.0 / 120.0).abs() < 1e-3, "{}", c.duration);
    // Bone directions follow the BVH's own forward kinematics at a frame of the clip.
    let gt = c.ground_truth(343).unwrap();
    let (jp, bw) = (
        &gt.joint_positions[100 * 31..101 * 31],
        bvh.world_positions(101),
    );
    for j in 1..31 {
        let q = bvh.parents[j].unwrap();
        let a = Vec3::from(jp[j]) - Vec3::from(jp[q]);
        let b = Vec3::from(bw[j]) - Vec3::from(bw[q]);
        if b.length() > 1e-3 {
            assert!(a.normalize().dot(b.normalize()) > 0.9999, "joint {j}");
        }
    }
}

#[test]
fn rasterized_mask_covers_the_projected_surface() {
    for name in ["jumpingjack", "robotarm"] {
        let c = synth::build(name, Path::new("-")).unwrap();
        let verts = c.vertices_at(0.3);
        let size = 96;
        let cam = Camera::look_at(
            size,
            size,
            0.69,
            Vec3::new(1.5, 1.2, 3.5),
            Vec3::ZERO,
            Vec3::Y,
        );
        let opt = raster::RasterOptions::default();
        let img = raster::render(&cam, &verts, &c.mesh.faces, &c.mesh.colors, &opt);
        let alpha = |x: i64, y: i64| {
            if x < 0 || y < 0 || x >= size as i64 || y >= size as i64 {
                0.0
            } else {
                img.pixels[(y * size as i64 + x) as usize][3]
            }
        };
        let (mut lo, mut hi) = ([i64::MAX; 2], [i64::MIN; 2]);
        for &v in &verts {
            let (uv, d) = cam.project(v);
            assert!(d > 0.0);
            let (x, y) = (uv.x.floor() as i64, uv.y.floor() as i64);
            let near = (-1..=1).any(|dy| (-1..=1).any(|dx| alpha(x + dx, y + dy) > 0.0));
            assert!(
                near,
                "{name}: vertex at pixel ({x}, {y}) has no coverage near it"
            );
            lo = [lo[0].min(x), lo[1].min(y)];
            hi = [hi[0].max(x), hi[1].max(y)];
        }
        // Nothing is drawn far outside the projected points.
        for y in 0..size as i64 {
            for x in 0..size as i64 {
                if alpha(x, y) > 0.0 {
                    assert!(x >= lo[0] - 1 && x <= hi[0] + 1 && y >= lo[1] - 1 && y <= hi[1] + 1);
                }
            }
        }
        assert!(
            img.pixels.iter().filter(|p| p[3] == 1.0).count() > 200,
            "{name}"
        );
    }
}
