use anyhow::Context;
use riggs::io::{load_motion, LoadOptions};
use riggs::rig::{compare_ground_truth, plot, rig_motion, RigOptions};
use std::path::PathBuf;

/// Arguments of `riggs rig`; every default is `RigOptions::default()`'s.
#[derive(clap::Args)]
#[command(
    after_help = "Writes DIR/rig.json + binaries (read by `riggs export DIR`), DIR/metrics.json and\nskeleton.png, weights.png, poses.png.\n\nExamples:\n  riggs rig ../shared/data/gltf/CesiumMan.glb --out out/cesium-rig\n  riggs rig out/snake --out out/snake-rig --k 4 --json"
)]
pub struct Args {
    /// Any motion input: skinned .glb/.gltf, mesh-sequence folder, Gaussian PLY sequence, ground-truth or synth folder.
    pub input: PathBuf,
    /// Output rig folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Skinning influences per element.
    #[arg(long, default_value_t = RigOptions::default().fit.k)]
    pub k: usize,
    /// Outer solver iterations (poses then weights) before the pivots are refined.
    #[arg(long, default_value_t = RigOptions::default().fit.iters)]
    pub iters: usize,
    /// Frames per second when sampling a glTF clip or a frame folder.
    #[arg(long, default_value_t = LoadOptions::default().fps)]
    pub fps: f32,
    /// glTF clip by name or index.
    #[arg(long)]
    pub clip: Option<String>,
    /// Up axis of a dataset with cameras (auto: read off the cameras; x, y, z, -x, -y, -z).
    /// The rig is written Y up. Inputs without cameras keep their own axes.
    #[arg(long, default_value = "auto", allow_hyphen_values = true)]
    pub up: riggs::scene::up::UpChoice,
    /// Print the metrics as one JSON object (and nothing else on stdout).
    #[arg(long)]
    pub json: bool,
    /// Most elements the poses are fitted on (an even spread; 0: all).
    #[arg(long, default_value_t = RigOptions::default().fit.pose_elements)]
    pub pose_elements: usize,
    /// Pivot refinement rounds (0: keep the medial pivots).
    #[arg(long, default_value_t = RigOptions::default().refine_rounds)]
    pub refine_rounds: usize,
    /// Rounds of bone splits where the fit is worst (joints the skeleton missed; 0: none).
    #[arg(long, default_value_t = RigOptions::default().split_rounds)]
    pub split_rounds: usize,
    /// Outer iterations of the warm refit after each pivot refinement and merge round.
    #[arg(long, default_value_t = RigOptions::default().refine_iters)]
    pub refine_iters: usize,
    /// Relative RMSE increase that merging bones may cost (plus 0.02 % of the diagonal).
    #[arg(long, default_value_t = RigOptions::default().merge_rel)]
    pub merge_rel: f64,
    /// Final rounds of rest shape and weights of every element, poses re-fitted between
    /// them, once the skeleton is fixed (0: keep the sampled rest frame as the rest shape).
    #[arg(long, default_value_t = RigOptions::default().polish_rounds)]
    pub polish_rounds: usize,
    /// Tip joints at the ends of the leaf bones whose elements reach at least this % of the
    /// diagonal past their pivot (the hands and feet beyond the last pivot; `riggs run`
    /// uses 6). Default: none.
    #[arg(long)]
    pub leaf_tips: Option<f64>,
    /// Temporal prior on the poses once the skeleton is fixed (the search uses 1e-4). For
    /// noisy captures, such as another tool's Gaussian sequence: `riggs run` uses 1e-2 on
    /// its reconstructions, where thin parts otherwise turn about their axis between keys.
    #[arg(long)]
    pub pose_smooth: Option<f64>,
    /// Candidate bones per element beyond --k that the weight solve may choose from.
    #[arg(long, default_value_t = RigOptions::default().fit.extra_candidates, help_heading = "Advanced")]
    pub extra_candidates: usize,
    /// Solve the rest shape with the poses and weights (toward the bind pose) in every
    /// alternation of the structure search too, not only in the final polish.
    #[arg(long, help_heading = "Advanced")]
    pub solve_rest: bool,
    /// Part labels for the symmetry step (motion: clusters of phase-free motion features;
    /// it raises the joint count on most of the zoo, so it is off by default).
    #[arg(long, value_enum, default_value_t = Labels::None, help_heading = "Advanced")]
    pub labels: Labels,
}

/// Where the symmetry step's part labels come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Labels {
    /// No labels: no symmetry step.
    None,
    /// Clusters of the candidates' motion.
    Motion,
}

impl Args {
    /// The library's options with these arguments, after range checks.
    pub fn options(&self) -> anyhow::Result<RigOptions> {
        anyhow::ensure!(
            (1..=16).contains(&self.k),
            "--k {} must be in 1..=16",
            self.k
        );
        anyhow::ensure!(
            (1..=100).contains(&self.iters),
            "--iters {} must be in 1..=100",
            self.iters
        );
        anyhow::ensure!(
            self.extra_candidates <= 16,
            "--extra-candidates {} must be at most 16",
            self.extra_candidates
        );
        anyhow::ensure!(
            self.polish_rounds <= 100,
            "--polish-rounds {} must be at most 100",
            self.polish_rounds
        );
        anyhow::ensure!(
            self.merge_rel.is_finite() && self.merge_rel >= 0.0,
            "--merge-rel {} must be a number >= 0",
            self.merge_rel
        );
        if let Some(t) = self.leaf_tips {
            anyhow::ensure!(
                t.is_finite() && (0.0..=100.0).contains(&t),
                "--leaf-tips {t} must be a percentage in 0..=100"
            );
        }
        if let Some(p) = self.pose_smooth {
            anyhow::ensure!(
                p.is_finite() && p >= 0.0,
                "--pose-smooth {p} must be a number >= 0"
            );
        }
        let mut o = RigOptions::default();
        o.fit.k = self.k;
        o.fit.iters = self.iters;
        o.fit.pose_elements = self.pose_elements;
        o.fit.solve_rest = self.solve_rest;
        o.fit.extra_candidates = self.extra_candidates;
        o.motion_labels = self.labels == Labels::Motion;
        o.refine_rounds = self.refine_rounds;
        o.split_rounds = self.split_rounds;
        o.refine_iters = self.refine_iters;
        o.polish_rounds = self.polish_rounds;
        o.merge_rel = self.merge_rel;
        o.pose_smooth = self.pose_smooth;
        o.leaf_tips = self.leaf_tips.map(|t| t / 100.0);
        Ok(o)
    }
}

/// Runs `riggs rig`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let o = a.options()?;
    let m = load_motion(
        &a.input,
        &LoadOptions {
            fps: a.fps,
            clip: a.clip.clone(),
            up: a.up,
        },
    )?;
    let res = rig_motion(&m.sequence, None, None, m.gaussians.clone(), &o)
        .with_context(|| format!("{}: cannot rig", a.input.display()))?;
    let mut metrics = res.metrics;
    if let Some(gt) = &m.ground_truth {
        compare_ground_truth(&res.rig, gt, Some(&res.nodes), &mut metrics)
            .with_context(|| format!("{}: ground truth", a.input.display()))?;
    }
    res.rig
        .save(&a.out)
        .with_context(|| format!("{}: cannot write the rig", a.out.display()))?;
    let json = serde_json::to_string_pretty(&metrics)?;
    riggs::io::write_atomic(&a.out.join("metrics.json"), json.as_bytes())?;
    plot::write_pictures(&res.rig, &a.out)?;
    if a.json {
        println!("{json}");
    } else {
        println!(
            "{}: {} elements x {} frames -> {} joints ({}from {}), RMSE {:.4} % of the diagonal (held-out {}), {:.2} s; rig in {}",
            a.input.display(),
            metrics.elements,
            metrics.frames,
            metrics.joints,
            match metrics.sliding_joints {
                0 => String::new(),
                n => format!("{n} sliding, "),
            },
            metrics.joints_before_merge,
            metrics.rmse_pct,
            metrics
                .rmse_heldout_pct
                .map_or("n/a".to_string(), |v| format!("{v:.4} %")),
            metrics.seconds,
            a.out.display()
        );
    }
    Ok(())
}

/// Arguments of `riggs bench rig`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Element counts to sweep (synthetic bending chain).
    #[arg(long, value_delimiter = ',', default_values_t = vec![1_000, 10_000, 100_000])]
    pub elements: Vec<usize>,
    /// Frame counts to sweep.
    #[arg(long, value_delimiter = ',', default_values_t = vec![20, 200])]
    pub frames: Vec<usize>,
    /// Solver efforts (outer iterations) to sweep.
    #[arg(long, value_delimiter = ',', default_values_t = vec![1, 4])]
    pub iters: Vec<usize>,
    /// Rounds of bone splits (as `riggs rig --split-rounds`).
    #[arg(long, default_value_t = RigOptions::default().split_rounds)]
    pub split_rounds: usize,
    /// Also rig the shared glTF assets (CesiumMan, RiggedFigure) when ../shared is present
    /// (`--assets false` skips them).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set, num_args = 0..=1, default_missing_value = "true")]
    pub assets: bool,
    /// Where to write the plot of seconds against elements x frames.
    #[arg(long, default_value = "bench-rig.png")]
    pub plot: PathBuf,
}

/// A bending 8-segment tube with `n` surface points over `t` frames, skinned rigidly per segment.
fn synthetic_chain(n: usize, t: usize) -> anyhow::Result<riggs::scene::Sequence> {
    use glam::{DQuat, DVec3};
    use riggs::rig::fit::{globals, Bones, Pose};
    let segs = 8usize;
    let joints: Vec<DVec3> = (0..=segs).map(|i| DVec3::X * i as f64 * 0.25).collect();
    let b = Bones::new((0..=segs).map(|i| i.checked_sub(1)).collect(), joints);
    let around = 16usize;
    let rings = n.div_ceil(around).max(1);
    let pts: Vec<(DVec3, usize)> = (0..n)
        .map(|i| {
            let (ring, a) = (i / around, i % around);
            let x = (ring as f64 + 0.5) / rings as f64 * 2.0;
            let phi = a as f64 / around as f64 * std::f64::consts::TAU;
            let seg = ((x / 0.25) as usize).min(segs - 1);
            (DVec3::new(x, 0.06 * phi.cos(), 0.06 * phi.sin()), seg + 1)
        })
        .collect();
    let frames: Vec<Vec<[f32; 3]>> = (0..t)
        .map(|f| {
            let s = f as f64 / t as f64 * std::f64::consts::TAU;
            let pose = Pose::new(
                (0..=segs)
                    .map(|j| DQuat::from_axis_angle(DVec3::Z, 0.4 * (s + j as f64 * 0.6).sin()))
                    .collect(),
                DVec3::new(0.1 * s.sin(), 0.0, 0.0),
            );
            let g = globals(&b, &pose);
            pts.iter()
                .map(|(x, j)| g[*j].apply(*x).as_vec3().to_array())
                .collect()
        })
        .collect();
    let times = (0..t).map(|f| f as f32 / 24.0).collect();
    Ok(riggs::scene::Sequence::from_frames(times, frames, vec![])?)
}

/// Runs `riggs bench rig`: a table of time, memory and error over sizes and efforts, and a plot.
pub fn bench(a: BenchArgs) -> anyhow::Result<()> {
    println!(
        "{:<14} {:>8} {:>6} {:>5} {:>6} {:>9} {:>10} {:>9} {:>9} {:>12}",
        "case",
        "elements",
        "frames",
        "iters",
        "joints",
        "seconds",
        "peak MiB",
        "rmse %",
        "held %",
        "ns/elem/frm"
    );
    let mut pts: Vec<(f64, f64)> = Vec::new();
    let mut row = |name: &str,
                   seq: &riggs::scene::Sequence,
                   iters: usize,
                   plot: bool|
     -> anyhow::Result<()> {
        let mut o = RigOptions::default();
        o.fit.iters = iters;
        o.split_rounds = a.split_rounds;
        let r = rig_motion(seq, None, None, None, &o)?;
        let m = &r.metrics;
        let work = (seq.n * seq.frames()) as f64;
        println!(
            "{:<14} {:>8} {:>6} {:>5} {:>6} {:>9.3} {:>10.0} {:>9.4} {:>9} {:>12.0}",
            name,
            seq.n,
            seq.frames(),
            iters,
            m.joints,
            m.seconds,
            riggs::memory::peak_mib(),
            m.rmse_pct,
            m.rmse_heldout_pct.map_or("-".into(), |v| format!("{v:.4}")),
            m.seconds * 1e9 / work
        );
        if plot {
            pts.push((work, m.seconds));
        }
        Ok(())
    };
    if a.assets {
        for name in ["CesiumMan", "RiggedFigure"] {
            let p = PathBuf::from(format!("../shared/data/gltf/{name}.glb"));
            if !p.is_file() {
                println!("{name}: {} not found, skipped", p.display());
                continue;
            }
            let m = load_motion(&p, &LoadOptions::default())?;
            for &it in &a.iters {
                row(name, &m.sequence, it, false)?;
            }
        }
    }
    for &n in &a.elements {
        for &t in &a.frames {
            let seq = synthetic_chain(n, t)?;
            for &it in &a.iters {
                row("chain", &seq, it, it == *a.iters.last().unwrap_or(&1))?;
            }
        }
    }
    // Log-log plot of seconds against elements x frames; a slope of 1 is linear cost.
    let (w, h) = (640u32, 480u32);
    let mut c = plot::Canvas::new(w, h);
    if pts.len() >= 2 {
        let lx: Vec<f64> = pts.iter().map(|p| p.0.log10()).collect();
        let ly: Vec<f64> = pts.iter().map(|p| p.1.max(1e-6).log10()).collect();
        let (x0, x1) = (
            lx.iter().cloned().fold(f64::MAX, f64::min),
            lx.iter().cloned().fold(f64::MIN, f64::max),
        );
        let (y0, y1) = (
            ly.iter().cloned().fold(f64::MAX, f64::min),
            ly.iter().cloned().fold(f64::MIN, f64::max),
        );
        let px = |x: f64, y: f64| {
            (
                40.0 + (x - x0) / (x1 - x0).max(1e-9) * (w as f64 - 80.0),
                h as f64 - 40.0 - (y - y0) / (y1 - y0).max(1e-9) * (h as f64 - 80.0),
            )
        };
        c.line(px(x0, y0), px(x1, y0), [0, 0, 0]);
        c.line(px(x0, y0), px(x0, y1), [0, 0, 0]);
        // Reference slope 1 through the smallest case.
        c.line(
            px(lx[0], ly[0]),
            px(x1, ly[0] + (x1 - lx[0])),
            [120, 120, 220],
        );
        for (x, y) in lx.iter().zip(&ly) {
            let (u, v) = px(*x, *y);
            c.dot(u, v, 4, [200, 30, 30]);
        }
        let n = lx.len() as f64;
        let (mx, my) = (lx.iter().sum::<f64>() / n, ly.iter().sum::<f64>() / n);
        let slope = lx
            .iter()
            .zip(&ly)
            .map(|(x, y)| (x - mx) * (y - my))
            .sum::<f64>()
            / lx.iter().map(|x| (x - mx).powi(2)).sum::<f64>().max(1e-12);
        println!("log-log slope of seconds against elements x frames: {slope:.2} (1 = linear)");
    }
    c.save(&a.plot)?;
    println!("plot: {} (red: runs, blue: slope 1)", a.plot.display());
    Ok(())
}
