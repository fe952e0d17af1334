//! Stages 2-4: the reconstruction's motion handed to the rig, the rigged Gaussians
//! fine-tuned by rendering (RigGS stage 2), and the result scored against ground truth.

use super::dataset::Loaded;
use super::reconstruct::{save_beside, Reconstruction};
use super::PipelineError;
use crate::progress::{Event, Progress};
use crate::recon::data::View;
use crate::recon::finetune::{finetune, FinetuneConfig, FinetuneStats, SkinnedModel};
use crate::recon::joints_gt;
use crate::rig::{compare_ground_truth, rig_motion, Metrics, RigOptions, RigResult};
use std::path::Path;

/// Hands the reconstruction to the rig: its deformed nodes at the distinct training times
/// are the skeleton candidates, its Gaussians the elements, and the clip runs in seconds.
/// The rig's splats sit at its rest pose, not the reconstruction's canonical space.
pub fn rig(
    rec: &Reconstruction,
    data: &Loaded,
    opts: &RigOptions,
    progress: Progress,
) -> Result<RigResult, PipelineError> {
    const STEP: &str = "rig";
    progress(Event::Start {
        step: STEP,
        total: 0,
    });
    let model = &rec.trainer.model;
    let times = data.train_times();
    let (mut seq, mut nodes) = model.trajectories(&times);
    let seconds: Vec<f32> = times
        .iter()
        .map(|&t| (t as f64 * data.duration.seconds) as f32)
        .collect();
    seq.times.clone_from(&seconds);
    nodes.times = seconds;
    let mut res =
        rig_motion(&seq, Some(&nodes), None, Some(model.canonical()), opts).map_err(|source| {
            PipelineError::Rig {
                path: data.root.clone(),
                source,
            }
        })?;
    if let Some(g) = &mut res.rig.gaussians {
        g.positions = res.rig.rest_points.clone();
    }
    progress(Event::Finish { step: STEP });
    Ok(res)
}

/// What fine-tuning did.
pub struct Finetuned {
    /// The rig-driven Gaussians after fine-tuning.
    pub model: SkinnedModel,
    /// Iterations, seconds, training PSNR before and after.
    pub stats: FinetuneStats,
    /// Skinned test PSNR and SSIM before fine-tuning (NaN without test views).
    pub before: (f64, f64),
}

/// Fine-tunes the rig's Gaussians on the training views and writes them back into `rig`.
/// The reconstruction's background, mask weight and seed are used, so one seed repeats or
/// varies the whole run.
pub fn finetune_rig(
    rig: &mut crate::rig::Rig,
    rec: &Reconstruction,
    data: &Loaded,
    cfg: &FinetuneConfig,
    progress: Progress,
) -> Result<Finetuned, PipelineError> {
    let err = |source| PipelineError::Finetune {
        path: data.root.clone(),
        source,
    };
    let train = &rec.trainer.config;
    let mut model = SkinnedModel::from_rig(rig).map_err(err)?;
    let before = evaluate_skinned(
        &model,
        &data.test,
        train.background,
        data.duration.seconds,
        None,
    )?;
    let cfg = FinetuneConfig {
        background: train.background,
        mask_weight: train.mask_weight,
        seed: train.seed,
        ..cfg.clone()
    };
    let stats = finetune(
        &mut model,
        &data.train,
        data.duration.seconds,
        &cfg,
        progress,
    )
    .map_err(err)?;
    model.write_into(rig);
    Ok(Finetuned {
        model,
        stats,
        before,
    })
}

/// Mean test PSNR and SSIM of the rig-driven Gaussians (NaN without views); with `dir`,
/// the first three renders beside the truth go there as `skinned_*.png`.
pub fn evaluate_skinned(
    model: &SkinnedModel,
    views: &[View],
    bg: [f32; 3],
    duration: f64,
    dir: Option<&Path>,
) -> Result<(f64, f64), PipelineError> {
    if views.is_empty() {
        return Ok((f64::NAN, f64::NAN));
    }
    let (mut p, mut s) = (0.0, 0.0);
    for (i, v) in views.iter().enumerate() {
        let t = (v.time as f64 * duration) as f32;
        let out = crate::render::forward(&model.posed(t), &v.camera, bg)?;
        let (w, h) = (v.camera.width, v.camera.height);
        if let Some(dir) = dir.filter(|_| i < 3) {
            save_beside(&dir.join(format!("skinned_{i}.png")), &out.rgb, v)?;
        }
        p += crate::render::loss::psnr(&out.rgb, &v.rgb, w, h)?.min(99.0);
        s += crate::recon::photo::ssim(&out.rgb, &v.rgb, w, h)?.0 as f64;
    }
    let n = views.len() as f64;
    Ok((p / n, s / n))
}

/// Fills `metrics` with the rig against the dataset's ground truth, turned into riggs'
/// world as the cameras were: the synthetic zoo's `gt/` (skeleton, skinning, motion) or a
/// Blender video's `gt/joints.json` (joint heads, taken at the training frame nearest the
/// rig's rest time). Returns a note when there is a truth that could not be used.
pub fn score(
    res: &RigResult,
    rig: &crate::rig::Rig,
    data: &Loaded,
    metrics: &mut Metrics,
) -> Result<Option<String>, PipelineError> {
    let times = data.train_times();
    let gt_dir = data.root.join("gt");
    let mut note = None;
    if gt_dir.is_dir() {
        match crate::io::ground_truth::read(&gt_dir) {
            Ok(mut gt) if gt.sequence.frames() == times.len() => {
                gt.place(&data.placement);
                gt.turn(&data.world);
                compare_ground_truth(rig, &gt, Some(&res.nodes), metrics).map_err(|source| {
                    PipelineError::Score {
                        path: gt_dir.clone(),
                        source,
                    }
                })?;
            }
            Ok(gt) => {
                note = Some(format!(
                    "ground truth has {} frames, the training split {} times: no rig metrics",
                    gt.sequence.frames(),
                    times.len()
                ))
            }
            Err(e) => note = Some(format!("ground truth not readable ({e}): no rig metrics")),
        }
    }
    let joints_json = gt_dir.join("joints.json");
    if metrics.cd_j2j_pct.is_none() && joints_json.is_file() {
        let mut jg = joints_gt::read(&joints_json).map_err(PipelineError::GroundTruth)?;
        jg.place(&data.placement);
        jg.turn(&data.world);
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
                let v = |p: &[f32; 3]| glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                let truth: Vec<Vec<glam::DVec3>> = times
                    .iter()
                    .filter_map(|&t| jg.heads_near("train", t))
                    .map(|h| h.iter().map(v).collect())
                    .collect();
                crate::rig::fill_leaf_reach(
                    metrics,
                    &crate::rig::posed_joints(rig),
                    &truth,
                    &jg.parents,
                    d,
                );
                note = None;
            }
            None => {
                note = Some(format!(
                    "{}: no train split: no rig metrics",
                    joints_json.display()
                ))
            }
        }
    }
    Ok(note)
}
