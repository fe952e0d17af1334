use super::reconstruct::{self, finite};
use anyhow::Context;
use clap::Parser;
use riggs::recon::data::View;
use riggs::recon::finetune::{finetune, FinetuneConfig, SkinnedModel};
use riggs::recon::photo;
use riggs::render::{self, loss};
use riggs::rig::{compare_ground_truth, plot, rig_motion, RigOptions};

/// Arguments of `riggs run`.
#[derive(clap::Args)]
#[command(
    after_help = "The whole product: reconstruct (RigGS stage 1) -> rig (skeleton, weights, poses fitted to\nthe reconstruction's motion) -> fine-tune the rigged Gaussians by rendering (stage 2) -> export. Writes OUT/recon (checkpoint, renders, recon.json, training.png),\nOUT/skinned_*.png (rig-driven test renders beside the truth),\nOUT/rig (rig + pictures), OUT/asset.glb, OUT/asset.usda, OUT/asset.png (the exported asset at two\nframes) and OUT/metrics.json (psnr_nodes,\nssim_nodes, psnr_skinned, ssim_skinned, joints, cd_j2j_pct (null without ground truth; cd_j2j_heads_pct leaves the leaf bones'\ntips out), seconds;\npsnr_skinned_before_finetune and finetune say what stage 2 changed).\n\nExamples:\n  riggs synth --creature snake --out out/snake && riggs run out/snake --out out/snake-run --quick\n  riggs run ../shared/data/video/cesiumman --out out/cesium --json"
)]
pub struct Args {
    /// What to reconstruct and how (as `riggs reconstruct`; its files go to OUT/recon).
    #[command(flatten)]
    pub common: reconstruct::Common,
    /// Print the metrics as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Iterations of rig-driven fine-tuning (RigGS stage 2; 0: none). Default: 1500, --quick 800.
    #[arg(long)]
    pub finetune: Option<usize>,
    /// Also learn a per-frame rigid correction of the root while fine-tuning (off by
    /// default: on jumpingjack it lowered the test PSNR gain from fine-tuning).
    #[arg(long)]
    pub root_correction: bool,
}

/// Mean test PSNR and SSIM of the rig-driven Gaussians; with `dir`, the first three
/// renders beside the truth go there.
fn evaluate_skinned(
    model: &SkinnedModel,
    views: &[View],
    bg: [f32; 3],
    duration: f64,
    dir: Option<&std::path::Path>,
) -> anyhow::Result<(f64, f64)> {
    let (mut p, mut s) = (0.0, 0.0);
    for (i, v) in views.iter().enumerate() {
        let t = (v.time as f64 * duration) as f32;
        let out = render::forward(&model.posed(t), &v.camera, bg)?;
        let (w, h) = (v.camera.width, v.camera.height);
        if let Some(dir) = dir.filter(|_| i < 3) {
            // Skinned render beside the truth, as recon/test_*.png has the node-driven one.
            let wu = w as usize;
            let mut both = Vec::with_capacity(2 * out.rgb.len());
            for y in 0..h as usize {
                both.extend_from_slice(&out.rgb[y * wu..(y + 1) * wu]);
                both.extend_from_slice(&v.rgb[y * wu..(y + 1) * wu]);
            }
            render::png::save_png(&dir.join(format!("skinned_{i}.png")), 2 * w, h, &both, None)?;
        }
        p += loss::psnr(&out.rgb, &v.rgb, w, h)?.min(99.0);
        s += photo::ssim(&out.rgb, &v.rgb, w, h)?.0 as f64;
    }
    let n = views.len().max(1) as f64;
    Ok((p / n, s / n))
}

/// Runs `riggs run`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let rec = reconstruct::reconstruct(&reconstruct::Args {
        common: reconstruct::Common {
            out: a.common.out.join("recon"),
            ..a.common.clone()
        },
        checkpoint_every: 500,
        json: a.json,
    })?;
    let duration = rec.duration;
    let model = &rec.trainer.model;
    // Hand-off: the distinct training times; deformed nodes are the skeleton candidates,
    // the Gaussians the elements. The rig's clip runs in seconds.
    let mut times: Vec<f32> = rec.train.iter().map(|v| v.time).collect();
    times.dedup();
    let (mut seq, mut nodes) = model.trajectories(&times);
    let seconds: Vec<f32> = times
        .iter()
        .map(|&t| (t as f64 * duration.seconds) as f32)
        .collect();
    seq.times.clone_from(&seconds);
    nodes.times = seconds;
    let res = rig_motion(
        &seq,
        Some(&nodes),
        None,
        Some(model.canonical()),
        // Reconstructed motion is noisy, and re-fitting the poses in the polish fits the
        // noise (held-out rig error jumpingjack 1.06 -> 1.54 %, walker 3.45 -> 4.95 %):
        // only the rest shape and weights are polished.
        // A 100x stronger temporal prior once the skeleton is fixed keeps thin parts from
        // turning about their axis between frames (see RigOptions::pose_smooth).
        &RigOptions {
            polish_rounds: 1,
            pose_smooth: Some(1e-2),
            ..RigOptions::default()
        },
    )
    .with_context(|| {
        format!(
            "{}: cannot rig the reconstruction",
            a.common.dataset.display()
        )
    })?;
    let mut rig = res.rig;
    if let Some(g) = &mut rig.gaussians {
        // Splats at the rig's rest pose, not the canonical space of the reconstruction.
        g.positions = rig.rest_points.clone();
    }
    // Stage 2: the rigged Gaussians fine-tuned by rendering the training views.
    let bg = rec.trainer.config.background;
    let mut skinned = SkinnedModel::from_rig(&rig)
        .with_context(|| format!("{}: fine-tuning", a.common.dataset.display()))?;
    let (ps0, ss0) = if rec.test.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        evaluate_skinned(&skinned, &rec.test, bg, duration.seconds, None)?
    };
    let mut ft_cfg = if a.common.quick {
        FinetuneConfig::quick()
    } else {
        FinetuneConfig::default()
    };
    if let Some(n) = a.finetune {
        ft_cfg.iterations = n;
    }
    ft_cfg.root |= a.root_correction;
    ft_cfg.background = bg;
    ft_cfg.mask_weight = rec.trainer.config.mask_weight;
    // One seed for the whole run, so that --seed repeats or varies all of it.
    ft_cfg.seed = rec.trainer.config.seed;
    let ft = finetune(&mut skinned, &rec.train, duration.seconds, &ft_cfg)
        .with_context(|| format!("{}: fine-tuning", a.common.dataset.display()))?;
    skinned.write_into(&mut rig);
    let mut metrics = res.metrics;
    let gt_dir = a.common.dataset.join("gt");
    let mut gt_note = None;
    if gt_dir.is_dir() {
        match riggs::io::ground_truth::read(&gt_dir) {
            Ok(mut gt) if gt.sequence.frames() == times.len() => {
                // The truth is in the dataset's world; the rig in riggs' (Y up).
                gt.turn(&rec.world);
                compare_ground_truth(&rig, &gt, Some(&res.nodes), &mut metrics)
                    .with_context(|| format!("{}: ground truth", gt_dir.display()))?;
            }
            Ok(gt) => {
                gt_note = Some(format!(
                    "ground truth has {} frames, the training split {} times: no rig metrics",
                    gt.sequence.frames(),
                    times.len()
                ))
            }
            Err(e) => gt_note = Some(format!("ground truth not readable ({e}): no rig metrics")),
        }
    }
    let joints_json = gt_dir.join("joints.json");
    if metrics.cd_j2j_pct.is_none() && joints_json.is_file() {
        // A Blender-rendered video (CesiumMan): joint heads in the cameras' world space, taken
        // from the training frame nearest the rig's rest time.
        let mut jg = riggs::recon::joints_gt::read(&joints_json)?;
        jg.turn(&rec.world);
        let rest_time = times[rig.rest_frame.min(times.len() - 1)];
        match jg.compare(
            "train",
            rest_time,
            &rig.skeleton.rest,
            &rig.skeleton.parents,
        ) {
            Some([j2j, j2b, b2b, heads]) => {
                let d = if metrics.diagonal > 0.0 {
                    metrics.diagonal
                } else {
                    1.0
                };
                metrics.cd_j2j_pct = Some(100.0 * j2j / d);
                metrics.cd_j2b_pct = Some(100.0 * j2b / d);
                metrics.cd_b2b_pct = Some(100.0 * b2b / d);
                metrics.cd_j2j_heads_pct = Some(100.0 * heads / d);
                metrics.gt_moving_joints = Some(jg.moving_joints("train", 1e-4 * d as f32));
                gt_note = None;
            }
            None => {
                gt_note = Some(format!(
                    "{}: no train split: no rig metrics",
                    joints_json.display()
                ))
            }
        }
    }
    if let Some(n) = &gt_note {
        eprintln!("note: {n}");
    }
    let rig_dir = a.common.out.join("rig");
    rig.save(&rig_dir)
        .with_context(|| format!("{}: cannot write the rig", rig_dir.display()))?;
    plot::write_pictures(&rig, &rig_dir)?;
    let glb = a.common.out.join("asset.glb");
    let usd = a.common.out.join("asset.usda");
    let (r, g, u) = (
        rig_dir.to_string_lossy().into_owned(),
        glb.to_string_lossy().into_owned(),
        usd.to_string_lossy().into_owned(),
    );
    let preview = a
        .common
        .out
        .join("asset.png")
        .to_string_lossy()
        .into_owned();
    let export = super::Cli::try_parse_from([
        "riggs",
        "export",
        &r,
        "--glb",
        &g,
        "--usd",
        &u,
        "--preview",
        &preview,
    ])?;
    super::run(export.command)?;
    let (ps, ss) = if rec.test.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        evaluate_skinned(
            &skinned,
            &rec.test,
            bg,
            duration.seconds,
            Some(&a.common.out),
        )?
    };
    let json = serde_json::json!({
        "psnr_nodes": finite(rec.psnr),
        "ssim_nodes": finite(rec.ssim),
        "psnr_skinned": finite(ps),
        "ssim_skinned": finite(ss),
        "joints": rig.skeleton.len(),
        "cd_j2j_pct": metrics.cd_j2j_pct,
        "cd_j2j_heads_pct": metrics.cd_j2j_heads_pct,
        "seconds": t0.elapsed().as_secs_f64(),
        "reconstruction_seconds": rec.seconds,
        "hull": rec.trainer.hull,
        "gaussians": model.gaussians.len(),
        "duration_seconds": duration.seconds,
        "duration_source": duration.source,
        "up": rec.world.to_json(),
        "psnr_skinned_before_finetune": finite(ps0),
        "ssim_skinned_before_finetune": finite(ss0),
        "finetune": ft,
        "rig": metrics,
        "note": gt_note,
    });
    let text = serde_json::to_string_pretty(&json)?;
    riggs::io::write_atomic(&a.common.out.join("metrics.json"), text.as_bytes())?;
    if a.json {
        println!("{}", serde_json::to_string(&json)?);
    } else {
        eprintln!(
            "node-driven PSNR {:.2} dB, skinned PSNR {ps:.2} dB, {} joints, {:.1} s: {}",
            rec.psnr,
            rig.skeleton.len(),
            t0.elapsed().as_secs_f64(),
            glb.display()
        );
    }
    Ok(())
}
