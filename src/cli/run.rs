use super::progress::Ui;
use super::reconstruct::Common;

/// Arguments of `riggs run`.
#[derive(clap::Args)]
#[command(
    after_help = "The whole product: reconstruct (RigGS stage 1) -> rig (skeleton, weights, poses fitted to\nthe reconstruction's motion) -> fine-tune the rigged Gaussians by rendering (stage 2) -> export.\nWrites OUT/recon (checkpoint, renders, recon.json, training.png), OUT/skinned_*.png (rig-driven\ntest renders beside the truth), OUT/rig (rig + pictures), OUT/asset.glb, OUT/asset.usda,\nOUT/asset.png (the exported asset at two frames) and OUT/metrics.json (psnr_nodes, ssim_nodes,\npsnr_skinned, ssim_skinned, joints, cd_j2j_pct (null without ground truth; cd_j2j_heads_pct\nleaves the leaf bones' tips out), seconds, up; psnr_skinned_before_finetune and finetune say\nwhat stage 2 changed; export says what was written).\n\nExamples:\n  riggs synth --creature snake --out out/snake && riggs run out/snake --out out/snake-run --quick\n  riggs run ../shared/data/video/cesiumman --out out/cesium --json"
)]
pub struct Args {
    /// What to reconstruct and how (as `riggs reconstruct`; its files go to OUT/recon).
    #[command(flatten)]
    pub common: Common,
    /// Print the metrics as one JSON object (and nothing else on stdout).
    #[arg(long)]
    pub json: bool,
    /// Iterations of rig-driven fine-tuning (RigGS stage 2; 0: none). Default: 1500, --quick 800.
    #[arg(long)]
    pub finetune: Option<usize>,
    /// Also learn a per-frame rigid correction of the root while fine-tuning (off by
    /// default: on the jumping jack it lowered what fine-tuning gains).
    #[arg(long, help_heading = "Advanced")]
    pub root_correction: bool,
    /// Metres per riggs unit in the exported asset (glTF root scale, USD metersPerUnit).
    /// Default: the capture's own size when its file is metric (D-NeRF, nerfstudio from a
    /// capture app), else 1 (a COLMAP reconstruction has no real scale: `riggs info` says).
    #[arg(long)]
    pub scale: Option<f32>,
}

/// Runs `riggs run`.
pub fn run(a: Args, ui: &Ui) -> anyhow::Result<()> {
    let mut cfg = a.common.config()?;
    if let Some(n) = a.finetune {
        cfg.finetune.iterations = n;
    }
    cfg.finetune.root |= a.root_correction;
    if let Some(s) = a.scale {
        anyhow::ensure!(
            s.is_finite() && s > 0.0,
            "--scale {s} must be a positive number of metres"
        );
        cfg.scale = Some(s);
    }
    let r = riggs::pipeline::run(&a.common.dataset, &a.common.out, &cfg, &ui.sink())?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        let e = &r.export;
        eprintln!(
            "keys {} -> {}; as written vs the rig's motion: RMSE {:.2e} % of the diagonal",
            e.keys_before, e.keys_after, e.rmse_percent_diagonal
        );
        eprintln!(
            "node-driven PSNR {:.2} dB, skinned PSNR {:.2} dB, {} joints, {:.1} s: {}",
            r.psnr_nodes.unwrap_or(f64::NAN),
            r.psnr_skinned.unwrap_or(f64::NAN),
            r.joints,
            r.seconds,
            a.common.out.join("asset.glb").display()
        );
    }
    Ok(())
}
