use anyhow::Context;
use riggs::io::{load_motion, LoadOptions};
use riggs::rig::{compare_ground_truth, rig_rmse, Metrics, Rig};
use std::path::PathBuf;

/// Arguments of `riggs eval`.
#[derive(clap::Args)]
#[command(
    after_help = "Prints joints, rmse_pct, rmse_heldout_pct, cd_j2j_pct, cd_j2b_pct, cd_b2b_pct (null\nwithout ground truth), cd_j2j_heads_pct (CD-J2J over the bone heads: the tips of leaf bones,\nwhich ground truths with joints at heads lack, left out), leaf_recall (the share of the truth's
leaf joints with a rig joint within 5 % of the diagonal, over the frames), leaf_worst_pct and seconds. With --gt, RMSE is recomputed against that motion.\n\nExamples:\n  riggs eval out/cesium-rig --gt ../shared/data/gltf/CesiumMan.glb --json\n  riggs eval out/snake-rig --gt out/snake --json"
)]
pub struct Args {
    /// A rig folder written by `riggs rig`.
    pub rig: PathBuf,
    /// Ground truth: a ground-truth or synth folder, or a skinned glTF (sampled at --fps).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Frames per second when the ground truth is a glTF.
    #[arg(long, default_value_t = 24.0)]
    pub fps: f32,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `riggs eval`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let rig = Rig::load(&a.rig)?;
    let mp = a.rig.join("metrics.json");
    let mut m: Metrics = if mp.is_file() {
        let text = std::fs::read(&mp).with_context(|| format!("{}", mp.display()))?;
        serde_json::from_slice(&text)
            .with_context(|| format!("{}: not a metrics file", mp.display()))?
    } else {
        Metrics {
            joints: rig.skeleton.len(),
            elements: rig.rest_points.len(),
            frames: rig.animation.frames(),
            rest_frame: rig.rest_frame,
            diagonal: riggs::scene::bbox_diagonal(&rig.rest_points) as f64,
            ..Metrics::default()
        }
    };
    m.joints = rig.skeleton.len();
    m.sliding_joints = rig.animation.sliding().iter().filter(|s| **s).count();
    if let Some(g) = &a.gt {
        let motion = load_motion(
            g,
            &LoadOptions {
                fps: a.fps,
                ..LoadOptions::default()
            },
        )?;
        let gt = motion
            .ground_truth
            .with_context(|| format!("{}: holds no ground truth", g.display()))?;
        let d = if m.diagonal > 0.0 { m.diagonal } else { 1.0 };
        m.rmse_pct = 100.0
            * rig_rmse(&rig, &motion.sequence).with_context(|| format!("{}", g.display()))?
            / d;
        compare_ground_truth(&rig, &gt, None, &mut m)?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&m)?);
    } else {
        let f = |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{x:.4} %"));
        println!(
            "{}: {} joints, RMSE {:.4} % (held-out {}), CD-J2J {} (bone heads {}), CD-J2B {}, CD-B2B {}, leaves reached {} (farthest {}), {:.2} s",
            a.rig.display(),
            m.joints,
            m.rmse_pct,
            f(m.rmse_heldout_pct),
            f(m.cd_j2j_pct),
            f(m.cd_j2j_heads_pct),
            f(m.cd_j2b_pct),
            f(m.cd_b2b_pct),
            m.leaf_recall
                .map_or("n/a".to_string(), |r| format!("{:.0} %", 100.0 * r)),
            f(m.leaf_worst_pct),
            m.seconds
        );
    }
    Ok(())
}
