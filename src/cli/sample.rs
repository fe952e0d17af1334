use anyhow::Context;
use riggs::io::{gltf, ground_truth};
use std::path::PathBuf;

/// Arguments of `riggs sample`.
#[derive(clap::Args)]
#[command(
    after_help = "Turns a rigged, animated glTF into a ground-truth sequence with a known answer.\n\nExamples:\n  riggs sample ../shared/data/gltf/CesiumMan.glb --out out/cesiumman-gt\n  riggs sample RiggedFigure.glb --fps 30 --clip 0 --out gt"
)]
pub struct Args {
    /// A skinned, animated .glb or .gltf.
    pub input: PathBuf,
    /// Frames per second, from the clip's first key to its last.
    #[arg(long, default_value_t = 24.0)]
    pub fps: f32,
    /// Clip name or index (the first clip by default).
    #[arg(long)]
    pub clip: Option<String>,
    /// Output ground-truth folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `riggs sample`.
pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.fps.is_finite() && a.fps > 0.0 && a.fps <= 10_000.0,
        "--fps {} must be in (0, 10000]",
        a.fps
    );
    let g = gltf::read(&a.input)?;
    for n in &g.notes {
        eprintln!("note: {}: {n}", a.input.display());
    }
    let clip = gltf::pick_clip(&g.asset, a.clip.as_deref())
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.input.display()))?;
    let times = gltf::sample_times(clip, a.fps)
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.input.display()))?;
    let gt = gltf::to_ground_truth(&g.asset, clip, &times)
        .with_context(|| format!("{}: cannot sample", a.input.display()))?;
    ground_truth::write(&a.out, &gt)?;
    eprintln!(
        "{}: {} frames of {} vertices and {} joints -> {}",
        a.input.display(),
        times.len(),
        gt.sequence.n,
        gt.skeleton.len(),
        a.out.display()
    );
    Ok(())
}
