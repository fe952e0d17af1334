use anyhow::Context;
use riggs::io::{load_motion, LoadOptions};
use riggs::rig::{compare_ground_truth, plot, rig_motion, RigOptions};
use std::path::PathBuf;

/// Arguments of `riggs rig`.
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
    #[arg(long, default_value_t = 4)]
    pub k: usize,
    /// Outer solver iterations (poses then weights).
    #[arg(long, default_value_t = 6)]
    pub iters: usize,
    /// Frames per second when sampling a glTF clip or a frame folder.
    #[arg(long, default_value_t = 24.0)]
    pub fps: f32,
    /// glTF clip by name or index.
    #[arg(long)]
    pub clip: Option<String>,
    /// Print the metrics as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `riggs rig`.
pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::ensure!((1..=16).contains(&a.k), "--k {} must be in 1..=16", a.k);
    anyhow::ensure!(
        (1..=100).contains(&a.iters),
        "--iters {} must be in 1..=100",
        a.iters
    );
    let m = load_motion(
        &a.input,
        &LoadOptions {
            fps: a.fps,
            clip: a.clip.clone(),
        },
    )?;
    let mut o = RigOptions::default();
    o.fit.k = a.k;
    o.fit.iters = a.iters;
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
            "{}: {} elements x {} frames -> {} joints (from {}), RMSE {:.4} % of the diagonal (held-out {}), {:.2} s; rig in {}",
            a.input.display(),
            metrics.elements,
            metrics.frames,
            metrics.joints,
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
