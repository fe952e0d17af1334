use clap::Parser;
use std::path::PathBuf;

/// Arguments of `riggs demo`.
#[derive(clap::Args)]
#[command(
    after_help = "The main job on a built-in example: render a synthetic creature's video, then `riggs run\n--quick` on it (reconstruct -> rig -> export). Writes OUT/dataset (D-NeRF video + ground\ntruth), OUT/recon, OUT/rig (skeleton/weights/poses PNGs), OUT/asset.glb, OUT/asset.usda and\nOUT/metrics.json.\n\nExamples:\n  riggs demo --out out/demo\n  riggs demo --creature snake --out out/snake"
)]
pub struct Args {
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Which creature of the zoo (`riggs synth --list`).
    #[arg(long, default_value = "jumpingjack")]
    pub creature: String,
    /// Override the quick preset's reconstruction iterations (smaller is faster and blurrier).
    #[arg(long)]
    pub iterations: Option<usize>,
}

/// Runs `riggs demo`: `synth` then `run --quick`, as a user would type them.
pub fn run(a: Args) -> anyhow::Result<()> {
    let out = a.out.to_string_lossy().into_owned();
    let dataset = format!("{out}/dataset");
    let iterations = a.iterations.map(|n| n.to_string());
    let mut run = vec!["run", &dataset, "--out", &out, "--quick"];
    if let Some(n) = &iterations {
        run.extend(["--iterations", n]);
    }
    let steps: [Vec<&str>; 2] = [
        vec!["synth", "--creature", &a.creature, "--out", &dataset],
        run,
    ];
    let t0 = std::time::Instant::now();
    for s in steps {
        eprintln!("riggs {}", s.join(" "));
        let cli = super::Cli::try_parse_from(std::iter::once("riggs").chain(s.iter().copied()))?;
        super::run(cli.command)?;
    }
    eprintln!(
        "demo done in {:.1} s: open {out}/asset.glb in Blender, or {out}/asset.usda in usdview",
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
