//! A tiny reconstruction end to end: views rendered from a known moving Gaussian scene at
//! 32x32, training improves PSNR, a killed run resumes from its checkpoint.

use riggs::progress::silent;
use riggs::recon::checkpoint;
use riggs::recon::data::View;
use riggs::recon::driver::{fit, FitOptions};
use riggs::recon::silhouette::{Mask, Skeleton2d};
use riggs::recon::train::{evaluate, TrainConfig, Trainer};
use riggs::render::{self, LogScales, Params};
use riggs::scene::Camera;

/// A small seeded generator for the test scene (splitmix64, Box-Muller normals).
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Rng(seed)
    }
    fn uniform(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }
    fn normal(&mut self) -> f32 {
        let (u, v) = (self.uniform().max(1e-7), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
    }
}

/// Two blobs: a red body that stays, a blue arm that swings with time.
fn scene(t: f32) -> Params<f32> {
    let mut rng = Rng::new(11);
    let mut means = Vec::new();
    let mut sh = Vec::new();
    for _ in 0..150 {
        means.push([
            0.25 * rng.normal(),
            0.25 * rng.normal(),
            0.25 * rng.normal(),
        ]);
        sh.push([1.5, -1.5, -1.5]);
    }
    let a = 1.2 * t - 0.6;
    for _ in 0..100 {
        let s = 0.3 + 0.5 * rng.uniform();
        means.push([
            s * a.cos() + 0.05 * rng.normal(),
            s * a.sin() + 0.05 * rng.normal(),
            0.05 * rng.normal(),
        ]);
        sh.push([-1.5, -1.5, 1.5]);
    }
    let n = means.len();
    Params {
        means,
        log_scales: LogScales::Isotropic(vec![(0.07f32).ln(); n]),
        rotations: vec![[1.0, 0.0, 0.0, 0.0]; n],
        opacity_logits: vec![3.0; n],
        sh_degree: 0,
        sh,
    }
}

fn views(count: usize, offset: f32) -> Vec<View> {
    (0..count)
        .map(|i| {
            let t = i as f32 / (count - 1) as f32;
            let az = offset + 2.5 * t;
            let eye = glam::Vec3::new(3.0 * az.cos(), 0.8, 3.0 * az.sin());
            let camera = Camera::look_at(32, 32, 0.8, eye, glam::Vec3::ZERO, glam::Vec3::Y);
            let out = render::forward(&scene(t), &camera, [1.0; 3]).unwrap();
            let mask = Mask {
                width: 32,
                height: 32,
                data: out.alpha.iter().map(|a| *a > 0.5).collect(),
            };
            View {
                time: t,
                camera,
                rgb: out.rgb,
                alpha: out.alpha,
                skeleton: Skeleton2d::from_silhouette(&mask),
            }
        })
        .collect()
}

fn tiny() -> TrainConfig {
    TrainConfig {
        iterations: 80,
        nodes: 16,
        init_gaussians: 300,
        max_gaussians: 600,
        mlp_width: 32,
        mlp_depth: 2,
        pos_freqs: 4,
        time_freqs: 3,
        densify_every: 20,
        rebind_every: 10,
        hull_resolution: 24,
        ..TrainConfig::default()
    }
}

#[test]
fn training_improves_psnr_on_held_out_views() {
    let train = views(16, 0.0);
    let test = views(4, 1.3);
    let cfg = tiny();
    let before = Trainer::new(cfg.clone(), &train).unwrap();
    let (p0, _) = evaluate(&before.model, &test, cfg.background).unwrap();
    let tr = fit(cfg.clone(), &train, &FitOptions::default(), &silent).unwrap();
    let (p1, s1) = evaluate(&tr.model, &test, cfg.background).unwrap();
    println!(
        "test PSNR {p0:.2} -> {p1:.2} dB, SSIM {s1:.3}, {} Gaussians",
        tr.model.gaussians.len()
    );
    assert!(p1 > p0 + 1.0, "PSNR {p0} -> {p1}");
    assert_eq!(tr.iteration, cfg.iterations);
    assert!(!tr.log.is_empty() && tr.log.iter().all(|e| e.loss.is_finite()));
    assert!(
        tr.resampled,
        "nodes were not re-sampled in trajectory space"
    );
    let (g, n) = tr.model.trajectories(&[0.0, 0.5, 1.0]);
    assert_eq!((g.n, n.n), (tr.model.gaussians.len(), tr.model.nodes.len()));
}

#[test]
fn killed_run_resumes_from_its_checkpoint() {
    let train = views(12, 0.0);
    let dir = std::env::temp_dir().join(format!("riggs-recon-resume-{}", std::process::id()));
    let ck = dir.join("checkpoint.bin");
    let mut cfg = tiny();
    cfg.iterations = 40;
    let opts = FitOptions {
        checkpoint: Some(ck.clone()),
        checkpoint_every: 10,
        resume: true,
        log_every: 5,
        stop_after: Some(25),
    };
    let killed = fit(cfg.clone(), &train, &opts, &silent).unwrap();
    assert_eq!(killed.iteration, 25);
    // The file holds the last whole interval: at most one interval is lost.
    let saved = checkpoint::load(&ck).unwrap();
    assert_eq!(saved.iteration, 20);
    // Round trip keeps every learnt value.
    checkpoint::save(&saved, &dir.join("again.bin")).unwrap();
    let again = checkpoint::load(&dir.join("again.bin")).unwrap();
    assert_eq!(again.model.gaussians, saved.model.gaussians);
    assert_eq!(again.model.nodes, saved.model.nodes);
    assert_eq!(again.model.mlp, saved.model.mlp);
    assert_eq!(again.adam, saved.adam);
    assert_eq!(again.hull, saved.hull);
    assert!(saved.hull.window_coverage.is_some() || saved.hull.every_view_coverage.is_some());
    let resumed = fit(
        cfg.clone(),
        &train,
        &FitOptions {
            stop_after: None,
            ..opts.clone()
        },
        &silent,
    )
    .unwrap();
    assert_eq!(resumed.iteration, 40);
    assert!(
        resumed.log.iter().any(|e| e.iteration == 20)
            && resumed.log.last().unwrap().iteration == 40
    );
    // Other settings are refused rather than silently mixed.
    let mut other = cfg.clone();
    other.iterations = 99;
    let e = fit(other, &train, &opts, &silent).unwrap_err();
    assert!(e.to_string().contains("other settings"), "{e}");
    // A NaN in an array is refused by name rather than resumed from.
    let mut bytes = std::fs::read(&ck).unwrap();
    let hlen = u64::from_le_bytes(bytes[12..20].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[20..20 + hlen]).unwrap();
    assert_eq!(header["arrays"][0][0], "means", "means come first");
    bytes[20 + hlen + 4..20 + hlen + 8].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&ck, &bytes).unwrap();
    let e = checkpoint::load(&ck).unwrap_err().to_string();
    assert!(
        e.contains("checkpoint.bin") && e.contains("array means") && e.contains("value 1 is NaN"),
        "{e}"
    );
    // A corrupt checkpoint is a clear error naming the file.
    std::fs::write(&ck, b"RIGGSCKP garbage").unwrap();
    let e = checkpoint::load(&ck).unwrap_err();
    assert!(e.to_string().contains("checkpoint.bin"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_finished_run_and_its_final_checkpoint_are_one_model() {
    let train = views(12, 0.0);
    let dir = std::env::temp_dir().join(format!("riggs-recon-final-{}", std::process::id()));
    let ck = dir.join("checkpoint.bin");
    // Fast-moving positions, so that the nearest nodes change between rebinds.
    let cfg = TrainConfig {
        iterations: 40,
        lr_position: 0.05,
        lr_node: 0.05,
        ..tiny()
    };
    let opts = FitOptions {
        checkpoint: Some(ck.clone()),
        checkpoint_every: 10,
        ..FitOptions::default()
    };
    let done = fit(cfg, &train, &opts, &silent).unwrap();
    let reloaded = checkpoint::load(&ck).unwrap();
    assert_eq!(reloaded.iteration, done.iteration);
    assert_eq!(reloaded.model.binding, done.model.binding);
    let times = [0.0, 0.5, 1.0];
    assert_eq!(
        reloaded.model.trajectories(&times),
        done.model.trajectories(&times)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn random_background_still_learns_the_object() {
    let train = views(16, 0.0);
    let test = views(4, 1.3);
    let cfg = TrainConfig {
        random_background: true,
        ..tiny()
    };
    let before = Trainer::new(cfg.clone(), &train).unwrap();
    let (p0, _) = evaluate(&before.model, &test, cfg.background).unwrap();
    let tr = fit(cfg.clone(), &train, &FitOptions::default(), &silent).unwrap();
    // Evaluated on the preset's background it learnt from the recomposited targets.
    let (p1, _) = evaluate(&tr.model, &test, cfg.background).unwrap();
    assert!(p1 > p0 + 1.0, "PSNR {p0} -> {p1}");
}
