use std::path::PathBuf;

/// Arguments of `riggs info`.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  riggs info ../shared/data/gltf/CesiumMan.glb\n  riggs info out/snake --json"
)]
pub struct Args {
    /// A D-NeRF dataset folder, mesh-sequence folder, Gaussian PLY (file or folder), glTF/GLB, BVH, rig or ground-truth folder.
    pub path: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs `riggs info`.
pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::bail!("{}: riggs info is being built", a.path.display())
}
