use anyhow::Context;
use riggs::io::dnerf;
use riggs::recon::data::{factor_for, load_views, View};
use riggs::recon::pipeline::{fit, fit_probed, FitOptions};
use riggs::recon::train::{evaluate, TrainConfig, Trainer};
use std::path::{Path, PathBuf};

/// Arguments of `riggs reconstruct`.
#[derive(clap::Args, Clone)]
#[command(
    after_help = "Trains dynamic Gaussians driven by control nodes (RigGS stage 1) on a D-NeRF dataset.\nWrites DIR/checkpoint.bin (every --checkpoint-every iterations; --resume continues from it),\nDIR/recon.json (test PSNR/SSIM, training curve, the initial hull chosen),\nDIR/gaussians.ply (canonical), DIR/test_*.png (renders of test views beside the truth) and\nDIR/training.png (loss and PSNR against iterations and seconds).\n\nExamples:\n  riggs reconstruct out/snake --out out/snake-recon --quick\n  riggs reconstruct ../shared/data/video/cesiumman --out out/cesium-recon --resume"
)]
pub struct Args {
    /// What to reconstruct and how (shared with `riggs run`).
    #[command(flatten)]
    pub common: Common,
    /// Iterations between checkpoints.
    #[arg(long, default_value_t = 500)]
    pub checkpoint_every: usize,
    /// Print the metrics as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// The reconstruction options `riggs reconstruct` and `riggs run` share.
#[derive(clap::Args, Clone)]
pub struct Common {
    /// D-NeRF dataset folder (transforms_train.json, ...; RGBA frames); a `gt/` folder beside the
    /// frames (as `riggs synth` writes) adds metrics against ground truth.
    pub dataset: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// The short preset (demos, quick looks) instead of the default.
    #[arg(long)]
    pub quick: bool,
    /// Override the preset's iteration count.
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Downscale frames so their longer side is at most this (0: full size).
    #[arg(long)]
    pub max_side: Option<u32>,
    /// Continue an interrupted reconstruction from its checkpoint when it exists.
    #[arg(long)]
    pub resume: bool,
    /// Seconds per unit of the dataset's normalised time (the clip length). Default: from the
    /// ground truth (gt/ground_truth.json times, gt/joints.json duration_s), else 1 s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// ARAP weight on the nodes, decaying over the whole run instead of the first quarter.
    #[arg(long)]
    pub arap: Option<f32>,
    /// Train on a random background colour each iteration (less overfitting of the
    /// background; evaluation stays on the preset's colour).
    #[arg(long)]
    pub random_background: bool,
    /// Random seed (initial Gaussians, view order, densification). The same seed and
    /// settings repeat a run exactly; other seeds show how much a result owes to chance.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Up axis of the dataset's world: auto reads it off the cameras (the mean of their
    /// image-up vectors, snapped to an axis within 25 degrees); x, y, z, -x, -y or -z force
    /// one. Everything riggs writes is turned to +Y up (glTF's).
    #[arg(long, default_value = "auto", allow_hyphen_values = true)]
    pub up: riggs::scene::up::UpChoice,
    /// Carve the initial hull from the views of the clip's first N times (0: every view).
    /// Default: the first 13 times, or every view when that hull covers its silhouettes
    /// better (recon.json's "hull" says which).
    #[arg(long)]
    pub hull_times: Option<usize>,
}

/// The clip length (seconds per unit of normalised time) and where it came from.
#[derive(Clone, Copy, Debug)]
pub struct Duration {
    /// Seconds per unit of normalised time.
    pub seconds: f64,
    /// "--duration", "gt/ground_truth.json", "gt/joints.json" or "default (1 s per unit)".
    pub source: &'static str,
}

/// D-NeRF times are normalised to [0, 1]; the clip's seconds come from `--duration`, else
/// the ground truth's own times or duration, else 1 s per unit of time.
pub fn clip_duration(
    dataset: &Path,
    train_times: &[f32],
    explicit: Option<f64>,
) -> anyhow::Result<Duration> {
    if let Some(d) = explicit {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration must be a positive number of seconds, not {d}"
        );
        return Ok(Duration {
            seconds: d,
            source: "--duration",
        });
    }
    let gt = dataset.join("gt");
    if gt.join("ground_truth.json").is_file() {
        let g = riggs::io::ground_truth::read(&gt)
            .with_context(|| format!("{}: cannot read the ground truth", gt.display()))?;
        let (s, n) = (&g.sequence.times, train_times);
        if let (Some(s0), Some(s1), Some(n0), Some(n1)) = (s.first(), s.last(), n.first(), n.last())
        {
            if n1 > n0 && s1 > s0 {
                return Ok(Duration {
                    seconds: (s1 - s0) as f64 / (n1 - n0) as f64,
                    source: "gt/ground_truth.json",
                });
            }
        }
    }
    let joints = gt.join("joints.json");
    if joints.is_file() {
        let j = riggs::recon::joints_gt::read(&joints)?;
        if let Some(d) = j.duration {
            return Ok(Duration {
                seconds: d,
                source: "gt/joints.json",
            });
        }
    }
    Ok(Duration {
        seconds: 1.0,
        source: "default (1 s per unit)",
    })
}

/// What a reconstruction produced, for `riggs run`.
pub struct Outcome {
    /// The trained state.
    pub trainer: Trainer,
    /// The training views (their distinct times are the hand-off times).
    pub train: Vec<View>,
    /// Test views (test split, else val).
    pub test: Vec<View>,
    /// Node-driven test PSNR and SSIM.
    pub psnr: f64,
    /// SSIM.
    pub ssim: f64,
    /// Seconds of training (all runs of a resumed reconstruction).
    pub seconds: f64,
    /// The clip length.
    pub duration: Duration,
    /// How the dataset's world was turned upright.
    pub world: riggs::scene::up::WorldUp,
}

/// Settings of a preset after the overrides.
pub fn config(a: &Args) -> TrainConfig {
    let mut c = if a.common.quick {
        TrainConfig::quick()
    } else {
        TrainConfig::default()
    };
    if let Some(i) = a.common.iterations {
        c.iterations = i;
    }
    c.random_background |= a.common.random_background;
    if let Some(s) = a.common.seed {
        c.seed = s;
    }
    if let Some(n) = a.common.hull_times {
        c.hull_times = n;
        c.hull_compare = false;
    }
    if let Some(w) = a.common.arap {
        c.arap_weight = w;
        c.arap_until = 1.0;
    }
    c
}

/// Loads, trains, evaluates and writes the reconstruction's files.
pub fn reconstruct(a: &Args) -> anyhow::Result<Outcome> {
    anyhow::ensure!(
        a.common.iterations != Some(0),
        "--iterations must be at least 1"
    );
    if let Some(w) = a.common.arap {
        anyhow::ensure!(
            w.is_finite() && w >= 0.0,
            "--arap {w} must be a finite weight >= 0"
        );
    }
    let cfg = config(a);
    let (train, test, world) = load(a, &cfg, max_side(&a.common))?;
    if !a.json {
        eprintln!("up axis: {}", world.describe());
    }
    let times: Vec<f32> = train.iter().map(|v| v.time).collect();
    let duration = clip_duration(&a.common.dataset, &times, a.common.duration)?;
    std::fs::create_dir_all(&a.common.out)
        .with_context(|| format!("{}: cannot create", a.common.out.display()))?;
    let opts = FitOptions {
        checkpoint: Some(a.common.out.join("checkpoint.bin")),
        checkpoint_every: a.checkpoint_every,
        resume: a.common.resume,
        ..FitOptions::default()
    };
    let trainer = fit(cfg.clone(), &train, &opts)
        .with_context(|| format!("{}: reconstruction failed", a.common.dataset.display()))?;
    let (psnr, ssim) = if test.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        evaluate(&trainer.model, &test, cfg.background)?
    };
    write_outputs(&a.common.out, &trainer, &test, psnr, ssim, duration, &world)?;
    let seconds = trainer.seconds;
    if test.is_empty() {
        eprintln!("note: the dataset has no test or val frames: no test PSNR or SSIM");
    }
    if !a.json {
        eprintln!(
            "{} iterations, {} Gaussians, {} nodes, {:.1} s ({:.0} ms/iteration at {}x{}); test PSNR {psnr:.2} dB, SSIM {ssim:.4}",
            trainer.iteration,
            trainer.model.gaussians.len(),
            trainer.model.nodes.len(),
            seconds,
            1e3 * seconds / trainer.iteration.max(1) as f64,
            train[0].camera.width,
            train[0].camera.height,
        );
    }
    Ok(Outcome {
        trainer,
        train,
        test,
        psnr,
        ssim,
        seconds,
        duration,
        world,
    })
}

/// The longer image side a preset trains at unless `--max-side` says otherwise.
fn max_side(c: &Common) -> u32 {
    c.max_side.unwrap_or(if c.quick { 100 } else { 200 })
}

/// The training views and the test views (test split, else val; none when neither has
/// frames) of `a`'s dataset, the training views at the preset's image size and the test
/// views downscaled to at most `test_side`, with how the dataset's world was turned upright.
fn load(
    a: &Args,
    cfg: &TrainConfig,
    test_side: u32,
) -> anyhow::Result<(Vec<View>, Vec<View>, riggs::scene::up::WorldUp)> {
    let ds = dnerf::read(&a.common.dataset, a.common.up)
        .with_context(|| format!("{}: cannot read the dataset", a.common.dataset.display()))?;
    let side = ds.width.max(ds.height);
    let factor = factor_for(side, max_side(&a.common));
    let train = load_views(&ds, "train", factor, cfg.background, true).with_context(|| {
        format!(
            "{}: cannot load the training frames",
            a.common.dataset.display()
        )
    })?;
    let test_split = if ds.split("test").is_empty() {
        "val"
    } else {
        "test"
    };
    let test = if ds.split(test_split).is_empty() {
        Vec::new()
    } else {
        let factor = factor_for(side, test_side);
        load_views(&ds, test_split, factor, cfg.background, false).with_context(|| {
            format!(
                "{}: cannot load the {test_split} frames",
                a.common.dataset.display()
            )
        })?
    };
    Ok((train, test, ds.world))
}

fn write_outputs(
    out: &Path,
    tr: &Trainer,
    test: &[View],
    psnr: f64,
    ssim: f64,
    duration: Duration,
    world: &riggs::scene::up::WorldUp,
) -> anyhow::Result<()> {
    let bg = tr.config.background;
    for (i, v) in test.iter().take(3).enumerate() {
        let b = tr.model.motion(&[v.time]);
        let r = riggs::render::forward(&tr.model.deformed_gaussians(&b.motions[0]), &v.camera, bg)?;
        // Render and truth side by side.
        let (w, h) = (v.camera.width as usize, v.camera.height as usize);
        let mut both = Vec::with_capacity(2 * w * h);
        for y in 0..h {
            both.extend_from_slice(&r.rgb[y * w..(y + 1) * w]);
            both.extend_from_slice(&v.rgb[y * w..(y + 1) * w]);
        }
        riggs::render::png::save_png(
            &out.join(format!("test_{i}.png")),
            2 * w as u32,
            h as u32,
            &both,
            None,
        )?;
    }
    riggs::io::gaussian_ply::write(&out.join("gaussians.ply"), &tr.model.canonical())?;
    if !tr.log.is_empty() {
        riggs::recon::curve::plot_training(&tr.log, &out.join("training.png"))?;
    }
    let json = serde_json::json!({
        "psnr_nodes": finite(psnr),
        "ssim_nodes": finite(ssim),
        "seconds": tr.seconds,
        "iterations": tr.iteration,
        "gaussians": tr.model.gaussians.len(),
        "nodes": tr.model.nodes.len(),
        "duration_seconds": duration.seconds,
        "duration_source": duration.source,
        "up": world.to_json(),
        "config": tr.config,
        "hull": tr.hull,
        "log": tr.log,
    });
    riggs::io::write_atomic(
        &out.join("recon.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    Ok(())
}

/// JSON has no NaN: absent values are null.
pub fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// Runs `riggs reconstruct`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let o = reconstruct(&a)?;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "psnr_nodes": finite(o.psnr),
                "ssim_nodes": finite(o.ssim),
                "seconds": o.seconds,
                "iterations": o.trainer.iteration,
                "gaussians": o.trainer.model.gaussians.len(),
                "hull": o.trainer.hull,
            })
        );
    }
    Ok(())
}

/// Arguments of `riggs bench mlp`.
#[derive(clap::Args)]
pub struct MlpBenchArgs {
    /// Rows per batch (4096: the figure; 512: one time of the default node count).
    #[arg(long, default_value_t = 4096)]
    pub batch: usize,
    /// Repetitions (the best is reported).
    #[arg(long, default_value_t = 10)]
    pub reps: usize,
}

/// Prints forward + backward milliseconds of the motion MLP over widths and depths.
pub fn bench_mlp(a: MlpBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.batch >= 1 && a.reps >= 1,
        "--batch and --reps must be at least 1"
    );
    println!(
        "{:>6} {:>6} {:>8} {:>10}",
        "width", "depth", "params", "fwd+bwd ms"
    );
    for depth in [2usize, 4, 8] {
        for width in [64usize, 128, 256] {
            let c = riggs::recon::model::mlp_config(10, 6, width, depth);
            let params = riggs::recon::mlp::Mlp::new(c.clone(), 0).num_params();
            let ms = riggs::recon::mlp::time_forward_backward(&c, a.batch, a.reps);
            println!("{width:>6} {depth:>6} {params:>8} {ms:>10.2}");
        }
    }
    Ok(())
}

/// The presets `riggs bench recon` compares.
#[derive(Clone, Copy, Debug, PartialEq, clap::ValueEnum)]
pub enum Preset {
    /// `--quick`.
    Quick,
    /// The default preset.
    Default,
}

impl Preset {
    /// The name in tables and on the command line.
    fn name(self) -> &'static str {
        match self {
            Preset::Quick => "quick",
            Preset::Default => "default",
        }
    }
}

/// Arguments of `riggs bench recon`.
#[derive(clap::Args)]
pub struct ReconBenchArgs {
    /// D-NeRF dataset to train on. Default: the synthetic `--creature`, written to OUT/data.
    pub dataset: Option<PathBuf>,
    /// Creature of the synthetic dataset (see `riggs synth --list`).
    #[arg(long, value_name = "NAME", default_value = "jumpingjack")]
    pub creature: String,
    /// Image side of the synthetic dataset (200: the zoo's benchmark).
    #[arg(long, value_name = "PX", default_value_t = 200)]
    pub size: u32,
    /// Train times of the synthetic dataset.
    #[arg(long, value_name = "N", default_value_t = 60)]
    pub frames: usize,
    /// Presets to compare, each a fresh run.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = vec![Preset::Quick, Preset::Default])]
    pub presets: Vec<Preset>,
    /// Test evaluations per preset, evenly spaced over its iterations (the last on the finished model).
    #[arg(long, default_value_t = 10)]
    pub evals: usize,
    /// Override every preset's iteration count.
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Random seed (as `riggs reconstruct --seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Longer side of the test views every preset is evaluated on (0: full size), so that
    /// presets that train at different sizes are compared on the same images (`riggs
    /// reconstruct` tests at its training size: 100 quick, 200 default).
    #[arg(long, value_name = "PX", default_value_t = 200)]
    pub test_side: u32,
    /// Output folder: bench-recon.png (test PSNR against iterations and seconds, one colour
    /// per preset in the order given: red, blue), bench-recon.json, and data/ for the
    /// synthetic dataset.
    #[arg(long, value_name = "DIR", default_value = "bench-recon")]
    pub out: PathBuf,
}

/// One evaluation of a preset's run.
#[derive(Clone, Debug, serde::Serialize)]
struct BenchRow {
    preset: &'static str,
    iteration: usize,
    seconds: f64,
    psnr: f64,
    ssim: f64,
    gaussians: usize,
    peak_mib: f64,
}

/// Runs `riggs bench recon`: test PSNR and SSIM against iterations and training seconds for
/// each preset, as a table, a JSON file and a plot.
pub fn bench_recon(a: ReconBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.evals >= 1, "--evals must be at least 1");
    anyhow::ensure!(!a.presets.is_empty(), "--presets names no preset");
    anyhow::ensure!(a.iterations != Some(0), "--iterations must be at least 1");
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("{}: cannot create", a.out.display()))?;
    let dataset = match &a.dataset {
        Some(d) => d.clone(),
        None => {
            let dir = a.out.join("data");
            super::synth::run(super::synth::Args {
                creature: a.creature.clone(),
                frames: a.frames,
                size: a.size,
                views_per_time: 1,
                background: super::synth::Bg::White,
                seed: 0,
                samples: 3,
                bvh: PathBuf::from(riggs::synth::DEFAULT_BVH),
                up: glam::DVec3::Y,
                out: Some(dir.clone()),
                list: false,
            })?;
            dir
        }
    };
    println!(
        "{:<8} {:>10} {:>10} {:>9} {:>7} {:>10} {:>9}",
        "preset", "iteration", "train s", "test dB", "SSIM", "gaussians", "peak MiB"
    );
    let mut rows: Vec<BenchRow> = Vec::new();
    let mut series = Vec::new();
    for &preset in &a.presets {
        let name = preset.name();
        let args = Args {
            common: Common {
                dataset: dataset.clone(),
                out: a.out.clone(),
                quick: preset == Preset::Quick,
                iterations: a.iterations,
                max_side: None,
                resume: false,
                duration: None,
                arap: None,
                random_background: false,
                seed: a.seed,
                hull_times: None,
                up: riggs::scene::up::UpChoice::Auto,
            },
            checkpoint_every: 0,
            json: false,
        };
        let cfg = config(&args);
        let (train, test, _) = load(&args, &cfg, a.test_side)?;
        anyhow::ensure!(
            !test.is_empty(),
            "{}: no test or val frames to evaluate",
            dataset.display()
        );
        riggs::memory::reset_peak();
        let every = cfg.iterations.div_ceil(a.evals).max(1);
        let mut points = Vec::new();
        let bg = cfg.background;
        let mut probe = |tr: &Trainer| -> Result<(), riggs::recon::pipeline::ReconError> {
            let (psnr, ssim) = evaluate(&tr.model, &test, bg)?;
            let r = BenchRow {
                preset: name,
                iteration: tr.iteration,
                seconds: tr.seconds,
                psnr,
                ssim,
                gaussians: tr.model.gaussians.len(),
                peak_mib: riggs::memory::peak_mib(),
            };
            println!(
                "{:<8} {:>10} {:>10.1} {:>9.2} {:>7.4} {:>10} {:>9.0}",
                r.preset, r.iteration, r.seconds, r.psnr, r.ssim, r.gaussians, r.peak_mib
            );
            points.push((r.iteration, r.seconds, r.psnr));
            rows.push(r);
            Ok(())
        };
        fit_probed(cfg, &train, &FitOptions::default(), every, &mut probe)
            .with_context(|| format!("{}: reconstruction failed", dataset.display()))?;
        series.push(points);
    }
    let plot = a.out.join("bench-recon.png");
    riggs::recon::curve::plot_speed_error(&series, &plot)?;
    let json = serde_json::json!({
        "dataset": dataset,
        "rows": rows,
    });
    riggs::io::write_atomic(
        &a.out.join("bench-recon.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    println!(
        "wrote {} (test PSNR against iterations and training seconds; {}) and bench-recon.json",
        plot.display(),
        a.presets
            .iter()
            .zip(riggs::recon::curve::SERIES_COLOURS.iter().cycle())
            .map(|(p, (_, c))| format!("{} {c}", p.name()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}
