use clap::Parser;
use std::path::PathBuf;

/// Arguments of `riggs demo`.
#[derive(clap::Args)]
#[command(
    after_help = "The main job on a built-in example: render a synthetic creature, rig its motion and\nexport the asset. Writes OUT/dataset (D-NeRF video + ground truth), OUT/rig (rig, metrics.json,\nskeleton/weights/poses PNGs), OUT/<creature>.glb and OUT/<creature>.usda.\n\nExamples:\n  riggs demo --out out/demo\n  riggs demo --creature snake --out out/snake"
)]
pub struct Args {
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Which creature of the zoo (`riggs synth --list`).
    #[arg(long, default_value = "jumpingjack")]
    pub creature: String,
}

/// Runs `riggs demo`: `synth`, `rig` and `export` in turn, as a user would type them.
pub fn run(a: Args) -> anyhow::Result<()> {
    let out = a.out.to_string_lossy().into_owned();
    let dataset = format!("{out}/dataset");
    let rig = format!("{out}/rig");
    let glb = format!("{out}/{}.glb", a.creature);
    let usd = format!("{out}/{}.usda", a.creature);
    let steps: [Vec<&str>; 3] = [
        vec!["synth", "--creature", &a.creature, "--out", &dataset],
        vec!["rig", &dataset, "--out", &rig],
        vec!["export", &rig, "--glb", &glb, "--usd", &usd],
    ];
    let t0 = std::time::Instant::now();
    for s in steps {
        eprintln!("riggs {}", s.join(" "));
        let cli = super::Cli::try_parse_from(std::iter::once("riggs").chain(s.iter().copied()))?;
        super::run(cli.command)?;
    }
    eprintln!(
        "demo done in {:.1} s: open {glb} in Blender, or {usd} in usdview",
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
