//! The renderer benchmark behind `riggs bench render`: a synthetic object (Gaussians
//! on and near a unit sphere, sized to cover it about once), timed per frame.

use super::{backward, forward, project, raster, LogScales, Params, RenderError};
use crate::scene::Camera;
use std::time::Instant;

/// Floating-point operations of one blend-loop evaluation (a Gaussian at a pixel):
/// offset 2, power 9, exp 10 (its polynomial), alpha 3, transmittance 2, weight 1,
/// colour and depth 8.
pub const FLOPS_PER_EVAL: f64 = 35.0;

/// What to time.
#[derive(Clone, Debug)]
pub struct Config {
    /// Image sides in pixels (square images).
    pub sizes: Vec<u32>,
    /// Scene sizes.
    pub gaussians: Vec<usize>,
    /// CPU thread counts.
    pub threads: Vec<usize>,
    /// Timed repeats per row (after one warm-up); the median is reported.
    pub repeats: usize,
    /// SH degree of the scene.
    pub sh_degree: u8,
    /// Anisotropic instead of isotropic Gaussians.
    pub anisotropic: bool,
}

/// One measured configuration.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Gaussians in the scene.
    pub gaussians: usize,
    /// Backend: "cpu" or "wgpu".
    pub backend: &'static str,
    /// CPU threads.
    pub threads: usize,
    /// Forward pass, ms per frame.
    pub forward_ms: f64,
    /// Backward pass alone, ms per frame.
    pub backward_ms: f64,
    /// Peak resident memory of the process during the row, MiB.
    pub peak_mib: f64,
    /// Projection of every Gaussian, ms per frame (CPU rows; 0 for wgpu, whose stages run
    /// in one submission).
    pub project_ms: f64,
    /// Depth sort and tile binning, ms per frame (CPU rows; 0 for wgpu).
    pub bin_ms: f64,
    /// Blend loop alone (forward, after projection and binning), ms per frame (CPU rows).
    pub blend_ms: f64,
    /// Gaussian-pixel evaluations of the forward blend loop (CPU rows).
    pub blend_evals: u64,
    /// Achieved fraction of the machine's f32 arithmetic peak in the forward blend loop
    /// (CPU rows).
    pub peak_fraction: f64,
}

/// A deterministic test object of `n` Gaussians.
pub fn scene(n: usize, anisotropic: bool, sh_degree: u8, seed: u64) -> Params<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f32 / (1u64 << 53) as f32
    };
    let nc = (sh_degree as usize + 1).pow(2);
    let sigma = 2.0 / (n.max(1) as f32).sqrt();
    let mut means = Vec::with_capacity(n);
    for _ in 0..n {
        let z = 2.0 * rnd() - 1.0;
        let phi = std::f32::consts::TAU * rnd();
        let r = (1.0 - z * z).max(0.0).sqrt();
        let rad = 1.0 + 0.05 * (rnd() - 0.5);
        means.push([rad * r * phi.cos(), rad * z, rad * r * phi.sin()]);
    }
    let ls = sigma.ln();
    Params {
        means,
        log_scales: if anisotropic {
            LogScales::Anisotropic(
                (0..n)
                    .map(|_| [ls + rnd() - 0.5, ls + rnd() - 0.5, ls - 1.0])
                    .collect(),
            )
        } else {
            LogScales::Isotropic((0..n).map(|_| ls + 0.5 * (rnd() - 0.5)).collect())
        },
        rotations: (0..n)
            .map(|_| [rnd() + 0.1, rnd() - 0.5, rnd() - 0.5, rnd() - 0.5])
            .collect(),
        opacity_logits: (0..n).map(|_| 3.0 * rnd() - 0.5).collect(),
        sh_degree,
        sh: (0..n * nc)
            .map(|k| {
                if k % nc == 0 {
                    [rnd() - 0.5, rnd() - 0.5, rnd() - 0.5]
                } else {
                    [0.1 * (rnd() - 0.5); 3]
                }
            })
            .collect(),
    }
}

/// The benchmark camera: 3 units from the object, 40 degrees field of view.
pub fn camera(size: u32) -> Camera {
    Camera::look_at(
        size,
        size,
        40f32.to_radians(),
        glam::Vec3::new(0.0, 1.0, 2.8),
        glam::Vec3::ZERO,
        glam::Vec3::Y,
    )
}

/// Peak f32 operations per second of `threads` cores, from the CPU's vector width and clock
/// (two FMA units per core, an FMA counted as two operations).
pub fn machine_peak_flops(threads: usize) -> f64 {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let lanes = if info.contains(" avx512f") {
        16.0
    } else if info.contains(" avx") {
        8.0
    } else {
        4.0
    };
    let fma = if info.contains(" fma") { 2.0 } else { 1.0 };
    let mhz = info
        .lines()
        .find(|l| l.starts_with("cpu MHz"))
        .and_then(|l| l.split(':').nth(1))
        .and_then(|v| v.trim().parse::<f64>().ok())
        .unwrap_or(2000.0);
    threads as f64 * mhz * 1e6 * lanes * fma * 2.0
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Times the CPU backend for every configuration, calling `row` as each finishes.
pub fn run_cpu(cfg: &Config, mut row: impl FnMut(Row)) -> Result<(), RenderError> {
    for &n in &cfg.gaussians {
        let params = scene(n, cfg.anisotropic, cfg.sh_degree, 1);
        for &size in &cfg.sizes {
            let cam = camera(size);
            for &threads in &cfg.threads {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .map_err(|e| RenderError::Invalid(format!("thread pool: {e}")))?;
                crate::memory::reset_peak();
                let r = pool.install(|| time_cpu(&params, &cam, cfg.repeats.max(1)))?;
                let gflops = r.evals as f64 * FLOPS_PER_EVAL / (r.blend_ms * 1e-3);
                row(Row {
                    width: size,
                    height: size,
                    gaussians: n,
                    backend: "cpu",
                    threads,
                    forward_ms: r.forward_ms,
                    backward_ms: r.backward_ms,
                    peak_mib: crate::memory::peak_mib(),
                    project_ms: r.project_ms,
                    bin_ms: r.bin_ms,
                    blend_ms: r.blend_ms,
                    blend_evals: r.evals,
                    peak_fraction: gflops / machine_peak_flops(threads),
                });
            }
        }
    }
    Ok(())
}

/// Times the wgpu backend (the whole frame on the adapter; the times include uploads and
/// read-backs) for every image and scene size, calling `row` as each finishes.
pub fn run_wgpu(
    cfg: &Config,
    gpu: &super::gpu::Gpu,
    mut row: impl FnMut(Row),
) -> Result<(), RenderError> {
    for &n in &cfg.gaussians {
        let params = scene(n, cfg.anisotropic, cfg.sh_degree, 1);
        for &size in &cfg.sizes {
            let cam = camera(size);
            let bg = [1.0f32; 3];
            let npix = (size * size) as usize;
            let d_rgb = vec![[1.0f32, -0.5, 0.25]; npix];
            let d_alpha = vec![0.1f32; npix];
            crate::memory::reset_peak();
            let out = gpu.forward(&params, &cam, bg)?;
            gpu.backward(&params, &cam, &out, &d_rgb, &d_alpha)?;
            let (mut f, mut b) = (Vec::new(), Vec::new());
            for _ in 0..cfg.repeats.max(1) {
                let t0 = Instant::now();
                let out = gpu.forward(&params, &cam, bg)?;
                f.push(t0.elapsed().as_secs_f64() * 1e3);
                let t0 = Instant::now();
                gpu.backward(&params, &cam, &out, &d_rgb, &d_alpha)?;
                b.push(t0.elapsed().as_secs_f64() * 1e3);
            }
            row(Row {
                width: size,
                height: size,
                gaussians: n,
                backend: "wgpu",
                threads: rayon::current_num_threads(),
                forward_ms: median(f),
                backward_ms: median(b),
                peak_mib: crate::memory::peak_mib(),
                project_ms: 0.0,
                bin_ms: 0.0,
                blend_ms: 0.0,
                blend_evals: 0,
                peak_fraction: 0.0,
            });
        }
    }
    Ok(())
}

struct Timing {
    forward_ms: f64,
    backward_ms: f64,
    project_ms: f64,
    bin_ms: f64,
    blend_ms: f64,
    evals: u64,
}

fn time_cpu(params: &Params<f32>, cam: &Camera, repeats: usize) -> Result<Timing, RenderError> {
    let bg = [1.0f32; 3];
    let npix = (cam.width * cam.height) as usize;
    let d_rgb = vec![[1.0f32, -0.5, 0.25]; npix];
    let d_alpha = vec![0.1f32; npix];
    let out = forward(params, cam, bg)?;
    backward(params, cam, &out, &d_rgb, &d_alpha)?;
    let view = project::View::new(cam);
    let (mut f, mut b, mut blend) = (Vec::new(), Vec::new(), Vec::new());
    let (mut proj, mut bins) = (Vec::new(), Vec::new());
    let mut evals = 0;
    for _ in 0..repeats {
        let t0 = Instant::now();
        let out = forward(params, cam, bg)?;
        f.push(t0.elapsed().as_secs_f64() * 1e3);
        let t0 = Instant::now();
        backward(params, cam, &out, &d_rgb, &d_alpha)?;
        b.push(t0.elapsed().as_secs_f64() * 1e3);
        // The blend loop alone: the same splats, binned and blended, minus the binning.
        let t0 = Instant::now();
        let splats = project::project_all(params, &view);
        proj.push(t0.elapsed().as_secs_f64() * 1e3);
        let t0 = Instant::now();
        raster::bin(&splats, cam.width, cam.height);
        let bin_ms = t0.elapsed().as_secs_f64() * 1e3;
        bins.push(bin_ms);
        let t0 = Instant::now();
        let o = raster::forward(&view, splats, bg);
        blend.push((t0.elapsed().as_secs_f64() * 1e3 - bin_ms).max(1e-6));
        evals = o.state.blend_evals;
    }
    Ok(Timing {
        forward_ms: median(f),
        backward_ms: median(b),
        project_ms: median(proj),
        bin_ms: median(bins),
        blend_ms: median(blend),
        evals,
    })
}
