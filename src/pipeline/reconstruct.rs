//! Stage 1: dynamic Gaussians driven by control nodes, trained on the views, evaluated on
//! the test views, written to a folder (checkpoint, canonical Gaussians, renders, curve).

use super::dataset::{Duration, Loaded};
use super::{PipelineError, ReconConfig};
use crate::progress::{Event, Progress};
use crate::recon::data::View;
use crate::recon::driver::{fit, FitOptions};
use crate::recon::train::{evaluate, HullChoice, LogEntry, TrainConfig, Trainer};
use crate::scene::up::WorldUp;
use serde::Serialize;
use std::path::Path;

/// A trained reconstruction and how it scores on the test views.
pub struct Reconstruction {
    /// The trained state.
    pub trainer: Trainer,
    /// Node-driven test PSNR (NaN without test views).
    pub psnr: f64,
    /// Node-driven test SSIM (NaN without test views).
    pub ssim: f64,
}

/// What `recon.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct ReconReport {
    /// Node-driven test PSNR (null without test views).
    pub psnr_nodes: Option<f64>,
    /// Node-driven test SSIM.
    pub ssim_nodes: Option<f64>,
    /// Seconds of training (all runs of a resumed reconstruction).
    pub seconds: f64,
    /// Iterations trained.
    pub iterations: usize,
    /// Gaussians at the end.
    pub gaussians: usize,
    /// Control nodes.
    pub nodes: usize,
    /// Seconds per unit of normalised time.
    pub duration_seconds: f64,
    /// Where the clip length came from.
    pub duration_source: &'static str,
    /// The dataset's up axis and the rotation applied.
    pub up: serde_json::Value,
    /// The training settings.
    pub config: TrainConfig,
    /// The initial hull chosen.
    pub hull: HullChoice,
    /// The training curve.
    pub log: Vec<LogEntry>,
}

/// JSON has no NaN: absent values are null.
pub fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// Trains on `data` (resuming from `dir/checkpoint.bin` when asked and present, writing
/// checkpoints there when `dir` is given) and evaluates on its test views.
pub fn reconstruct(
    data: &Loaded,
    cfg: &ReconConfig,
    dir: Option<&Path>,
    progress: Progress,
) -> Result<Reconstruction, PipelineError> {
    cfg.check()?;
    if let Some(d) = dir {
        std::fs::create_dir_all(d).map_err(|e| crate::io::IoError::os(d, e))?;
    }
    let opts = FitOptions {
        checkpoint: dir
            .filter(|_| cfg.checkpoint_every > 0)
            .map(|d| d.join("checkpoint.bin")),
        checkpoint_every: cfg.checkpoint_every.max(1),
        resume: cfg.resume,
        ..FitOptions::default()
    };
    let trainer = fit(cfg.train.clone(), &data.train, &opts, progress).map_err(|source| {
        PipelineError::Reconstruct {
            path: data.root.clone(),
            source,
        }
    })?;
    let (psnr, ssim) = if data.test.is_empty() {
        progress(Event::Note(
            "the dataset has no test or val frames: no test PSNR or SSIM".into(),
        ));
        (f64::NAN, f64::NAN)
    } else {
        evaluate(&trainer.model, &data.test, cfg.train.background).map_err(|e| {
            PipelineError::Reconstruct {
                path: data.root.clone(),
                source: e.into(),
            }
        })?
    };
    Ok(Reconstruction {
        trainer,
        psnr,
        ssim,
    })
}

impl Reconstruction {
    /// What `recon.json` records.
    pub fn report(&self, duration: Duration, world: &WorldUp) -> ReconReport {
        let tr = &self.trainer;
        ReconReport {
            psnr_nodes: finite(self.psnr),
            ssim_nodes: finite(self.ssim),
            seconds: tr.seconds,
            iterations: tr.iteration,
            gaussians: tr.model.gaussians.len(),
            nodes: tr.model.nodes.len(),
            duration_seconds: duration.seconds,
            duration_source: duration.source,
            up: world.to_json(),
            config: tr.config.clone(),
            hull: tr.hull.clone(),
            log: tr.log.clone(),
        }
    }

    /// Writes into `dir`: `test_*.png` (the first three test views rendered beside the
    /// truth), `gaussians.ply` (canonical), `training.png` (the curve) and `recon.json`.
    pub fn write(&self, dir: &Path, data: &Loaded) -> Result<ReconReport, PipelineError> {
        let tr = &self.trainer;
        let bg = tr.config.background;
        for (i, v) in data.test.iter().take(3).enumerate() {
            let b = tr.model.motion(&[v.time]);
            let r =
                crate::render::forward(&tr.model.deformed_gaussians(&b.motions[0]), &v.camera, bg)?;
            save_beside(&dir.join(format!("test_{i}.png")), &r.rgb, v)?;
        }
        crate::io::gaussian_ply::write(&dir.join("gaussians.ply"), &tr.model.canonical())?;
        if !tr.log.is_empty() {
            crate::recon::curve::plot_training(&tr.log, &dir.join("training.png"))?;
        }
        let report = self.report(data.duration, &data.world);
        write_json(&dir.join("recon.json"), &report)?;
        Ok(report)
    }
}

/// A render and its view's truth side by side, as a PNG.
pub fn save_beside(path: &Path, render: &[[f32; 3]], v: &View) -> Result<(), PipelineError> {
    let (w, h) = (v.camera.width as usize, v.camera.height as usize);
    let mut both = Vec::with_capacity(2 * w * h);
    for y in 0..h {
        both.extend_from_slice(&render[y * w..(y + 1) * w]);
        both.extend_from_slice(&v.rgb[y * w..(y + 1) * w]);
    }
    crate::render::png::save_png(path, 2 * w as u32, h as u32, &both, None)?;
    Ok(())
}

/// Pretty JSON, written atomically.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<(), PipelineError> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| crate::io::IoError::format(path, "encode", e.to_string()))?;
    crate::io::write_atomic(path, text.as_bytes())?;
    Ok(())
}
