//! Calls the riggs pipeline from Rust: writes a small synthetic video of the jumping jack,
//! runs reconstruction -> rig -> export on it with the quick preset, and prints the report.
//!
//!     cargo run --release --example rig_a_video -- out/example

use riggs::pipeline::{run, Preset, RunConfig};
use riggs::progress::Event;
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "out/example".into()),
    );
    let video = out.join("video");
    let creature = riggs::synth::build("jumpingjack", std::path::Path::new("-"))?;
    let opt = riggs::synth::DatasetOptions {
        frames: 24,
        size: 96,
        ..Default::default()
    };
    riggs::synth::write(&video, &creature, &opt, &riggs::progress::silent)?;

    // The quick preset, shortened; every setting is a field of RunConfig.
    let mut cfg = RunConfig::preset(Preset::Quick);
    cfg.recon.train.iterations = 1000;
    let show = |e: Event| match e {
        Event::Start { step, total } => eprintln!("{step}: {total} steps"),
        Event::Note(n) => eprintln!("note: {n}"),
        _ => {}
    };
    let report = run(&video, &out, &cfg, &show)?;
    println!(
        "{} joints, node-driven PSNR {:.2} dB, skinned {:.2} dB, CD-J2J {:.2} % -> {}",
        report.joints,
        report.psnr_nodes.unwrap_or(f64::NAN),
        report.psnr_skinned.unwrap_or(f64::NAN),
        report.cd_j2j_pct.unwrap_or(f64::NAN),
        out.join("asset.glb").display()
    );
    Ok(())
}
