use super::progress::Ui;
use anyhow::Context;
use riggs::synth::DatasetOptions;
use riggs_exporters::reduce::{reduce, ReduceOptions};
use riggs_exporters::{
    Channel, ChannelValues, Clip, ExportOptions, Influences, Joint, SkinnedAsset, Splats, Trs,
};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `riggs bench`.
#[derive(clap::Args)]
pub struct Args {
    /// What to time.
    #[command(subcommand)]
    pub what: Bench,
}

/// The benchmarks.
#[derive(clap::Subcommand)]
pub enum Bench {
    /// Export a synthetic splat asset to GLB and USDA (goal: 100k splats, 50 joints x 200 frames under 1 s on 2 cores).
    Export(ExportArgs),
    /// Renderer forward and backward ms per frame over image and scene sizes and CPU threads.
    Render(super::render::BenchArgs),
    /// Motion-MLP forward + backward ms over widths 64/128/256 and depths 2/4/8.
    Mlp(MlpArgs),
    /// Rigging time, memory and error over 1k-100k elements x 20-200 frames and solver effort, plus the glTF assets.
    Rig(super::rig::BenchArgs),
    /// Reconstruction speed against error: test PSNR against iterations and training seconds per preset (table, JSON, plot).
    Recon(ReconArgs),
}

/// Arguments of `riggs bench export`.
#[derive(clap::Args)]
pub struct ExportArgs {
    /// Splats.
    #[arg(long, default_value_t = 100_000)]
    pub splats: usize,
    /// Joints (a chain with side branches).
    #[arg(long, default_value_t = 50)]
    pub joints: usize,
    /// Frames.
    #[arg(long, default_value_t = 200)]
    pub frames: usize,
    /// SH degree of the splats.
    #[arg(long, default_value_t = 0)]
    pub sh_degree: u8,
}

/// Runs `riggs bench`.
pub fn run(a: Args, ui: &Ui) -> anyhow::Result<()> {
    match a.what {
        Bench::Export(e) => export(e),
        Bench::Render(r) => super::render::bench(r),
        Bench::Rig(r) => super::rig::bench(r),
        Bench::Mlp(m) => mlp(m),
        Bench::Recon(r) => recon(r, ui),
    }
}

/// Arguments of `riggs bench mlp`.
#[derive(clap::Args)]
pub struct MlpArgs {
    /// Rows per batch (4096: the figure; 512: one time of the default node count).
    #[arg(long, default_value_t = 4096)]
    pub batch: usize,
    /// Repetitions (the best is reported).
    #[arg(long, default_value_t = 10)]
    pub reps: usize,
}

/// Prints forward + backward milliseconds of the motion MLP over widths and depths.
fn mlp(a: MlpArgs) -> anyhow::Result<()> {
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

/// A preset on the command line.
#[derive(Clone, Copy, Debug, PartialEq, clap::ValueEnum)]
pub enum PresetArg {
    /// `--quick`.
    Quick,
    /// The default preset.
    Default,
}

/// Arguments of `riggs bench recon`.
#[derive(clap::Args)]
pub struct ReconArgs {
    /// D-NeRF dataset to train on. Default: the synthetic `--creature`, written to OUT/data.
    pub dataset: Option<PathBuf>,
    /// Creature of the synthetic dataset (see `riggs synth --list`).
    #[arg(long, value_name = "NAME", default_value = "jumpingjack")]
    pub creature: String,
    /// Image side of the synthetic dataset (200: the zoo's benchmark).
    #[arg(long, value_name = "PX", default_value_t = DatasetOptions::default().size)]
    pub size: u32,
    /// Train times of the synthetic dataset.
    #[arg(long, value_name = "N", default_value_t = DatasetOptions::default().frames)]
    pub frames: usize,
    /// Presets to compare, each a fresh run.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = vec![PresetArg::Quick, PresetArg::Default])]
    pub presets: Vec<PresetArg>,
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

/// Runs `riggs bench recon`: test PSNR and SSIM against iterations and training seconds for
/// each preset, as a table, a JSON file and a plot.
fn recon(a: ReconArgs, ui: &Ui) -> anyhow::Result<()> {
    use riggs::pipeline::{bench, Preset};
    let presets: Vec<Preset> = a
        .presets
        .iter()
        .map(|p| match p {
            PresetArg::Quick => Preset::Quick,
            PresetArg::Default => Preset::Default,
        })
        .collect();
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("{}: cannot create", a.out.display()))?;
    let dataset = match &a.dataset {
        Some(d) => d.clone(),
        None => {
            let dir = a.out.join("data");
            let opt = DatasetOptions {
                frames: a.frames,
                size: a.size,
                ..DatasetOptions::default()
            };
            let bvh = std::path::Path::new(riggs::synth::DEFAULT_BVH);
            super::synth::write(&a.creature, &opt, bvh, &dir, &ui.sink())?;
            dir
        }
    };
    println!(
        "{:<8} {:>10} {:>10} {:>9} {:>7} {:>10} {:>9}",
        "preset", "iteration", "train s", "test dB", "SSIM", "gaussians", "peak MiB"
    );
    let opts = bench::BenchOptions {
        presets: presets.clone(),
        evals: a.evals,
        iterations: a.iterations,
        seed: a.seed,
        test_side: a.test_side,
    };
    let mut print = |r: &bench::BenchRow| {
        ui.println(&format!(
            "{:<8} {:>10} {:>10.1} {:>9.2} {:>7.4} {:>10} {:>9.0}",
            r.preset, r.iteration, r.seconds, r.psnr, r.ssim, r.gaussians, r.peak_mib
        ));
    };
    let rows = bench::recon(&dataset, &opts, &mut print, &ui.sink())?;
    let series: Vec<Vec<(usize, f64, f64)>> = presets
        .iter()
        .map(|p| {
            rows.iter()
                .filter(|r| r.preset == p.name())
                .map(|r| (r.iteration, r.seconds, r.psnr))
                .collect()
        })
        .collect();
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
        presets
            .iter()
            .zip(riggs::recon::curve::SERIES_COLOURS.iter().cycle())
            .map(|(p, (_, c))| format!("{} {c}", p.name()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

fn export(a: ExportArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.joints >= 1 && a.joints <= 1000,
        "--joints must be in 1..=1000"
    );
    anyhow::ensure!(
        a.frames >= 2 && a.sh_degree <= 3 && a.splats >= 1,
        "need >= 2 frames, >= 1 splat, SH degree <= 3"
    );
    let asset = synthetic(a.splats, a.joints, a.frames, a.sh_degree);
    let opts = ExportOptions::default();
    let t0 = Instant::now();
    riggs_exporters::check(&asset)?;
    let t_check = t0.elapsed();
    let mut reduced = asset.clone();
    let t1 = Instant::now();
    let rep = reduce(
        &mut reduced,
        &ReduceOptions {
            tolerance: 1e-4,
            ..Default::default()
        },
    );
    let t_reduce = t1.elapsed();
    let t2 = Instant::now();
    let glb = riggs_exporters::write_glb(&reduced, &opts)?;
    let t_glb = t2.elapsed();
    let t3 = Instant::now();
    let usd = riggs_exporters::write_usda(&reduced, &opts, None)?;
    let t_usd = t3.elapsed();
    let total = t_check + t_reduce + t_glb + t_usd;
    println!(
        "riggs bench export: {} splats (SH {}), {} joints x {} frames, {} threads",
        a.splats,
        a.sh_degree,
        a.joints,
        a.frames,
        rayon::current_num_threads()
    );
    println!("{:<10} {:>10} {:>14}", "stage", "ms", "bytes");
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    println!("{:<10} {:>10.1} {:>14}", "check", ms(t_check), "-");
    println!(
        "{:<10} {:>10.1} {:>14}",
        "reduce",
        ms(t_reduce),
        format!("{} keys -> {}", rep.keys_before, rep.keys_after)
    );
    println!("{:<10} {:>10.1} {:>14}", "glb", ms(t_glb), glb.len());
    println!("{:<10} {:>10.1} {:>14}", "usda", ms(t_usd), usd.len());
    println!(
        "{:<10} {:>10.1} {:>14}  (goal < 1000 ms)",
        "total",
        ms(total),
        glb.len() + usd.len()
    );
    Ok(())
}

/// A chain of joints along +Y (every 4th with a side joint), splats spread along it bound
/// to their two nearest chain joints, and a swaying clip on every joint plus root motion.
fn synthetic(n: usize, nj: usize, frames: usize, degree: u8) -> SkinnedAsset {
    let mut joints = Vec::with_capacity(nj);
    let mut chain = Vec::new();
    for j in 0..nj {
        let side = j % 4 == 3 && j > 0;
        let (parent, t) = if j == 0 {
            (None, [0.0, 0.0, 0.0])
        } else if side {
            (Some(*chain.last().unwrap_or(&0)), [0.3, 0.0, 0.0])
        } else {
            (Some(*chain.last().unwrap_or(&0)), [0.0, 0.1, 0.0])
        };
        if !side {
            chain.push(j);
        }
        joints.push(Joint {
            name: format!("j{j}"),
            parent,
            rest: Trs {
                translation: t,
                ..Trs::default()
            },
        });
    }
    let height = 0.1 * (chain.len().max(2) - 1) as f32;
    let coeffs = (degree as usize + 1).pow(2);
    let mut s = Splats {
        sh_degree: degree,
        ..Default::default()
    };
    let mut hash = 0x9E37_79B9u32;
    let mut rnd = || {
        hash ^= hash << 13;
        hash ^= hash >> 17;
        hash ^= hash << 5;
        hash as f32 / u32::MAX as f32
    };
    let (mut ij, mut iw) = (Vec::with_capacity(2 * n), Vec::with_capacity(2 * n));
    for _ in 0..n {
        let y = rnd() * height;
        s.positions.push([rnd() * 0.2 - 0.1, y, rnd() * 0.2 - 0.1]);
        s.rotations.push([0.0, 0.0, 0.0, 1.0]);
        s.scales.push([0.01, 0.01 + 0.01 * rnd(), 0.01]);
        s.opacities.push(rnd());
        s.sh.extend((0..coeffs).map(|_| [rnd() - 0.5, rnd() - 0.5, rnd() - 0.5]));
        let c = ((y / 0.1) as usize).min(chain.len() - 1);
        let f = (y / 0.1 - c as f32).clamp(0.0, 1.0);
        let next = chain[(c + 1).min(chain.len() - 1)];
        ij.extend([chain[c] as u16, next as u16]);
        if next == chain[c] {
            iw.extend([1.0, 0.0]);
        } else {
            iw.extend([1.0 - f, f]);
        }
    }
    s.influences = Influences {
        k: 2,
        joints: ij,
        weights: iw,
    };
    let times: Vec<f32> = (0..frames).map(|f| f as f32 / 30.0).collect();
    let mut channels: Vec<Channel> = (0..nj)
        .map(|j| {
            let rot = times
                .iter()
                .map(|t| {
                    let h = 0.5 * 0.3 * (t * 2.0 + j as f32 * 0.4).sin();
                    [0.0, 0.0, h.sin(), h.cos()]
                })
                .collect();
            Channel {
                joint: j,
                times: times.clone(),
                values: ChannelValues::Rotation(rot),
            }
        })
        .collect();
    channels.push(Channel {
        joint: 0,
        times: times.clone(),
        values: ChannelValues::Translation(times.iter().map(|t| [0.2 * t, 0.0, 0.0]).collect()),
    });
    let mut a = SkinnedAsset {
        name: "bench".into(),
        joints,
        inverse_binds: Vec::new(),
        mesh: None,
        splats: Some(s),
        clips: vec![Clip {
            name: "sway".into(),
            channels,
            morph_weights: None,
        }],
    };
    a.inverse_binds = a.inverse_binds_from_rest();
    a
}
