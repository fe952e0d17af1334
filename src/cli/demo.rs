use super::progress::Ui;
use riggs::pipeline::{Preset, RunConfig};
use riggs::progress::Event;
use std::path::PathBuf;

/// Arguments of `riggs demo`.
#[derive(clap::Args)]
#[command(
    after_help = "The main job on a built-in example: render a synthetic creature's video (as `riggs synth`),\nthen the whole product on it with the quick preset (as `riggs run --quick`: reconstruct -> rig\n-> export). Writes OUT/dataset (D-NeRF video + ground truth), OUT/recon, OUT/rig\n(skeleton/weights/poses PNGs), OUT/asset.glb, OUT/asset.usda, OUT/asset.png and OUT/metrics.json.\n\nExamples:\n  riggs demo --out out/demo\n  riggs demo --creature snake --out out/snake"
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

/// Runs `riggs demo`: the synthetic dataset, then the quick run on it.
pub fn run(a: Args, ui: &Ui) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let dataset = a.out.join("dataset");
    let progress = ui.sink();
    progress(Event::Note(format!(
        "writing the {} video to {}",
        a.creature,
        dataset.display()
    )));
    super::synth::write(
        &a.creature,
        &riggs::synth::DatasetOptions::default(),
        std::path::Path::new(riggs::synth::DEFAULT_BVH),
        &dataset,
        &progress,
    )?;
    let mut cfg = RunConfig::preset(Preset::Quick);
    if let Some(n) = a.iterations {
        cfg.recon.train.iterations = n;
    }
    let r = riggs::pipeline::run(&dataset, &a.out, &cfg, &progress)?;
    eprintln!(
        "demo done in {:.1} s: node-driven PSNR {:.2} dB, skinned {:.2} dB, {} joints; open {} in Blender, or {} in usdview",
        t0.elapsed().as_secs_f64(),
        r.psnr_nodes.unwrap_or(f64::NAN),
        r.psnr_skinned.unwrap_or(f64::NAN),
        r.joints,
        a.out.join("asset.glb").display(),
        a.out.join("asset.usda").display()
    );
    Ok(())
}
