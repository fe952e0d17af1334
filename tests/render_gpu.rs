//! wgpu backend against the CPU backend: images, binning counts and gradients agree
//! within 1e-4 on small scenes and the hard cases, and each backend's backward accepts
//! the other's forward output. Without a wgpu adapter (no GPU and no lavapipe) each
//! test says so and returns.

mod common;

use common::{camera, one, Lcg};
use glam::Vec3;
use riggs::render::{self, gpu::Gpu, LogScales, Params};
use riggs::scene::Camera;
use std::sync::OnceLock;

fn gpu() -> Option<&'static Gpu> {
    static GPU: OnceLock<Option<Gpu>> = OnceLock::new();
    let g = GPU
        .get_or_init(|| match Gpu::new() {
            Ok(g) => g,
            Err(e) => panic!("an adapter exists but the device failed: {e}"),
        })
        .as_ref();
    match g {
        Some(g) => eprintln!("wgpu adapter: {}", g.adapter),
        None => eprintln!("SKIPPED: no wgpu adapter (install mesa-vulkan-drivers for lavapipe)"),
    }
    g
}

fn scene(n: usize, aniso: bool, degree: u8, seed: u64) -> Params<f32> {
    common::scene(n, aniso, degree, seed).cast()
}

/// Largest difference of two arrays, relative to the larger of 1 and their largest magnitude.
fn rel_diff(what: &str, a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let scale = a.iter().chain(b).fold(1.0f64, |m, v| m.max(v.abs() as f64));
    let d = a
        .iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .fold(0.0, f64::max);
    assert!(
        a.iter().chain(b).all(|v| v.is_finite()),
        "{what}: not finite"
    );
    d / scale
}

fn flat(p: &Params<f32>) -> Vec<(&'static str, Vec<f32>)> {
    vec![
        ("means", p.means.iter().flatten().copied().collect()),
        (
            "log_scales",
            match &p.log_scales {
                LogScales::Isotropic(s) => s.clone(),
                LogScales::Anisotropic(s) => s.iter().flatten().copied().collect(),
            },
        ),
        ("rotations", p.rotations.iter().flatten().copied().collect()),
        ("opacity_logits", p.opacity_logits.clone()),
        ("sh", p.sh.iter().flatten().copied().collect()),
    ]
}

/// Renders and differentiates `p` on both backends (and across them: the backward of
/// one on the forward output of the other) and asserts they agree within 1e-4.
fn agree(g: &Gpu, p: &Params<f32>, cam: &Camera, bg: [f32; 3]) {
    let cpu = render::forward(p, cam, bg).unwrap();
    let gpu = g.forward(p, cam, bg).unwrap();
    // The GPU's projection culls and bins exactly as the CPU's.
    assert_eq!(cpu.stats(), gpu.stats(), "binning counts");
    let rgb = |o: &render::RenderOutput<f32>| o.rgb.iter().flatten().copied().collect::<Vec<_>>();
    for (what, d) in [
        ("rgb", rel_diff("rgb", &rgb(&cpu), &rgb(&gpu))),
        ("alpha", rel_diff("alpha", &cpu.alpha, &gpu.alpha)),
        ("depth", rel_diff("depth", &cpu.depth, &gpu.depth)),
    ] {
        assert!(d <= 1e-4, "{what}: CPU and GPU differ by {d:e}");
    }
    let npix = cpu.alpha.len();
    let mut r = Lcg(5);
    let d_rgb: Vec<[f32; 3]> = (0..npix)
        .map(|_| {
            [
                r.rangef(-1.0, 1.0),
                r.rangef(-1.0, 1.0),
                r.rangef(-1.0, 1.0),
            ]
        })
        .collect();
    let d_alpha: Vec<f32> = (0..npix).map(|_| r.rangef(-1.0, 1.0)).collect();
    let gc = render::backward(p, cam, &cpu, &d_rgb, &d_alpha).unwrap();
    let gg = g.backward(p, cam, &gpu, &d_rgb, &d_alpha).unwrap();
    let g_cpu_of_gpu = render::backward(p, cam, &gpu, &d_rgb, &d_alpha).unwrap();
    let g_gpu_of_cpu = g.backward(p, cam, &cpu, &d_rgb, &d_alpha).unwrap();
    for (pair, other) in [
        ("GPU", &gg),
        ("CPU backward of the GPU forward", &g_cpu_of_gpu),
        ("GPU backward of the CPU forward", &g_gpu_of_cpu),
    ] {
        for ((what, a), (_, b)) in flat(&gc).into_iter().zip(flat(other)) {
            let d = rel_diff(what, &a, &b);
            assert!(d <= 1e-4, "d {what}: CPU and {pair} differ by {d:e}");
        }
    }
}

#[test]
fn small_scenes_agree() {
    let Some(g) = gpu() else { return };
    agree(g, &scene(40, false, 0, 1), &camera(37, 29), [0.2, 0.5, 0.9]);
    agree(g, &scene(40, false, 1, 2), &camera(48, 48), [0.0; 3]);
    agree(g, &scene(30, true, 3, 3), &camera(33, 40), [1.0; 3]);
}

#[test]
fn workgroup_reduction_agrees() {
    // The backward's reduction for adapters without subgroups.
    if gpu().is_none() {
        return;
    }
    let plain = Gpu::open(false)
        .expect("the adapter opened once already")
        .expect("an adapter exists");
    agree(&plain, &scene(30, true, 3, 3), &camera(33, 40), [1.0; 3]);
    agree(&plain, &scene(300, false, 1, 13), &camera(40, 40), [0.0; 3]);
}

#[test]
fn larger_scenes_agree() {
    let Some(g) = gpu() else { return };
    // Many tiles with lists of hundreds, SH degree 2, both covariance kinds.
    agree(
        g,
        &scene(1500, false, 2, 11),
        &camera(70, 52),
        [0.3, 0.3, 0.3],
    );
    agree(g, &scene(1500, true, 2, 12), &camera(52, 70), [0.0; 3]);
}

#[test]
fn near_plane_off_screen_and_ties_agree() {
    let Some(g) = gpu() else { return };
    let cam = camera(40, 40);
    let eye = Vec3::new(0.3, 0.4, 3.0);
    let ahead = (Vec3::ZERO - eye).normalize();
    let at = |depth: f32, side: f32| {
        let p = eye + depth * ahead + side * Vec3::X;
        [p.x, p.y, p.z]
    };
    // Just in front of and just behind the near plane (0.01): the one in front covers
    // the whole image through the clamped Jacobian.
    let mut p = one(at(0.0101, 0.0), -4.0, 1.0);
    p.means.push(at(0.0099, 0.0));
    // Far to the side (|x/z| beyond the Jacobian's limit) but large enough to reach in.
    p.means.push(at(2.0, 3.0));
    // Far off screen: culled.
    p.means.push(at(2.0, 40.0));
    let n = p.means.len();
    p.log_scales = LogScales::Isotropic(vec![-4.0, -4.0, 0.5, -2.0]);
    p.rotations = vec![[1.0, 0.0, 0.0, 0.0]; n];
    p.opacity_logits = vec![0.5; n];
    p.sh = vec![[0.5, -0.2, 0.1]; n];
    let out = render::forward(&p, &cam, [0.0; 3]).unwrap();
    assert_eq!(
        out.stats().visible,
        2,
        "the near one and the side one are visible"
    );
    agree(g, &p, &cam, [0.1, 0.2, 0.3]);
    // Equal depths: both backends order ties by index, so the images match.
    let n = 6;
    let mut p = scene(n, false, 0, 9);
    p.means = vec![[0.0, 0.0, 0.0]; n];
    p.opacity_logits = vec![0.3; n];
    agree(g, &p, &cam, [0.0; 3]);
}

#[test]
fn hard_cases_agree() {
    let Some(g) = gpu() else { return };
    let cam = camera(40, 40);
    // At and behind the camera.
    let eye = [0.3, 0.4, 3.0];
    let mut p = one(eye, -1.0, 2.0);
    p.means.push([0.3, 0.4, 4.0]);
    p.means.push([0.0; 3]);
    p.log_scales = LogScales::Isotropic(vec![-1.0, -1.0, -2.0]);
    p.rotations = vec![[1.0, 0.0, 0.0, 0.0]; 3];
    p.opacity_logits = vec![2.0; 3];
    p.sh = vec![[1.0, 0.0, -1.0]; 3];
    agree(g, &p, &cam, [0.1, 0.2, 0.3]);
    // Scales of 1e-6 and 1e3 of the scene, opacity 0 and 1 (clamped alpha).
    agree(g, &one([0.0; 3], (1e-6f32).ln(), 3.0), &cam, [0.0; 3]);
    agree(g, &one([0.0; 3], (1e3f32).ln(), 0.0), &cam, [0.0; 3]);
    agree(g, &one([0.0; 3], -1.0, -80.0), &cam, [0.5; 3]);
    agree(g, &one([0.0; 3], 0.0, 80.0), &cam, [0.5; 3]);
    // A degenerate covariance and rotation.
    let deg = Params {
        means: vec![[0.0; 3], [0.1, 0.0, 0.0]],
        log_scales: LogScales::Anisotropic(vec![[-60.0, -1.0, -1.0], [-60.0, -60.0, -60.0]]),
        rotations: vec![[0.0; 4], [0.5, 0.5, 0.5, 0.5]],
        opacity_logits: vec![2.0, 2.0],
        sh_degree: 0,
        sh: vec![[1.0; 3], [1.0; 3]],
    };
    agree(g, &deg, &cam, [0.0; 3]);
    // An empty scene and a 1x1 image.
    agree(g, &scene(0, false, 3, 4), &cam, [0.1, 0.2, 0.3]);
    agree(g, &one([0.0; 3], -1.0, 2.0), &camera(1, 1), [0.0; 3]);
}

#[test]
fn many_gaussians_in_one_tile_agree() {
    let Some(g) = gpu() else { return };
    // Thousands in one 16x16 tile: saturates every pixel (early termination).
    let cam = Camera::look_at(16, 16, 0.5, Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y);
    let n = 5000;
    let mut p = scene(n, false, 0, 6);
    let mut r = Lcg(8);
    p.means = (0..n)
        .map(|_| {
            [
                r.rangef(-0.8, 0.8),
                r.rangef(-0.8, 0.8),
                r.rangef(-0.3, 0.3),
            ]
        })
        .collect();
    p.log_scales = LogScales::Isotropic(vec![-1.5; n]);
    p.opacity_logits = vec![0.0; n];
    let cpu = render::forward(&p, &cam, [0.0; 3]).unwrap();
    let saturated = cpu.alpha.iter().filter(|&&a| a > 0.999).count();
    assert!(saturated > 200, "{saturated} saturated pixels");
    agree(g, &p, &cam, [0.0; 3]);
}
