//! Scene builders shared by the renderer tests (CPU and wgpu).

use glam::Vec3;
use riggs::render::{LogScales, Params};
use riggs::scene::Camera;

pub mod lcg;
pub use lcg::Lcg;

/// The test camera: a little above and to the side of the origin, looking at it.
pub fn camera(w: u32, h: u32) -> Camera {
    Camera::look_at(w, h, 0.9, Vec3::new(0.3, 0.4, 3.0), Vec3::ZERO, Vec3::Y)
}

/// `n` random Gaussians around the origin (anisotropic or not, SH of `degree`), in f64.
pub fn scene(n: usize, aniso: bool, degree: u8, seed: u64) -> Params<f64> {
    let mut r = Lcg(seed);
    let nc = (degree as usize + 1).pow(2);
    Params {
        means: (0..n)
            .map(|_| [r.range(-0.6, 0.6), r.range(-0.5, 0.5), r.range(-0.6, 0.6)])
            .collect(),
        log_scales: if aniso {
            LogScales::Anisotropic(
                (0..n)
                    .map(|_| {
                        [
                            r.range(-2.6, -1.6),
                            r.range(-2.6, -1.6),
                            r.range(-2.6, -1.6),
                        ]
                    })
                    .collect(),
            )
        } else {
            LogScales::Isotropic((0..n).map(|_| r.range(-2.6, -1.8)).collect())
        },
        rotations: (0..n)
            .map(|_| {
                [
                    r.range(0.2, 1.0),
                    r.range(-1.0, 1.0),
                    r.range(-1.0, 1.0),
                    r.range(-1.0, 1.0),
                ]
            })
            .collect(),
        opacity_logits: (0..n).map(|_| r.range(-1.0, 2.5)).collect(),
        sh_degree: degree,
        sh: (0..n * nc)
            .map(|k| {
                let s = if k % nc == 0 { 1.2 } else { 0.3 };
                [r.range(-s, s), r.range(-s, s), r.range(-s, s)]
            })
            .collect(),
    }
}

/// One isotropic, SH-degree-0 Gaussian (f32) at `mean`.
pub fn one(mean: [f32; 3], log_scale: f32, logit: f32) -> Params<f32> {
    Params {
        means: vec![mean],
        log_scales: LogScales::Isotropic(vec![log_scale]),
        rotations: vec![[1.0, 0.0, 0.0, 0.0]],
        opacity_logits: vec![logit],
        sh_degree: 0,
        sh: vec![[1.0, 0.0, -1.0]],
    }
}
