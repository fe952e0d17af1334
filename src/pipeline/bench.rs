//! Reconstruction speed against error: each preset trained afresh on one dataset and
//! evaluated on the same test views several times along its run.

use super::{load, PipelineError, Preset, ReconConfig};
use crate::progress::Progress;
use crate::recon::driver::{fit_probed, FitOptions, ReconError};
use crate::recon::train::{evaluate, Trainer};
use std::path::Path;

/// One evaluation of a preset's run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BenchRow {
    /// The preset.
    pub preset: &'static str,
    /// Iterations trained.
    pub iteration: usize,
    /// Training seconds so far (evaluations left out).
    pub seconds: f64,
    /// Node-driven test PSNR.
    pub psnr: f64,
    /// Node-driven test SSIM.
    pub ssim: f64,
    /// Gaussians.
    pub gaussians: usize,
    /// Peak resident memory since the preset started, MiB.
    pub peak_mib: f64,
}

/// What to compare.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Presets, each a fresh run.
    pub presets: Vec<Preset>,
    /// Evaluations per preset, evenly spaced (the last on the finished model).
    pub evals: usize,
    /// Iterations instead of each preset's.
    pub iterations: Option<usize>,
    /// Random seed instead of the presets'.
    pub seed: Option<u64>,
    /// Longer side of the test views every preset is evaluated on (0: full size), so that
    /// presets that train at different sizes are compared on the same images.
    pub test_side: u32,
}

/// Trains each preset on `dataset`, calling `row` at every evaluation; returns the rows.
pub fn recon(
    dataset: &Path,
    o: &BenchOptions,
    row: &mut dyn FnMut(&BenchRow),
    progress: Progress,
) -> Result<Vec<BenchRow>, PipelineError> {
    if o.evals == 0 {
        return Err(PipelineError::Setting("--evals must be at least 1".into()));
    }
    if o.presets.is_empty() {
        return Err(PipelineError::Setting("--presets names no preset".into()));
    }
    if o.iterations == Some(0) {
        return Err(PipelineError::Setting(
            "--iterations must be at least 1".into(),
        ));
    }
    let mut rows = Vec::new();
    for &preset in &o.presets {
        let mut cfg = ReconConfig::preset(preset);
        if let Some(n) = o.iterations {
            cfg.train.iterations = n;
        }
        if let Some(s) = o.seed {
            cfg.train.seed = s;
        }
        cfg.test_side = Some(o.test_side);
        let data = load(dataset, &cfg, &Default::default(), None)?;
        if data.test.is_empty() {
            return Err(PipelineError::Setting(format!(
                "{}: no test or val frames to evaluate",
                dataset.display()
            )));
        }
        crate::memory::reset_peak();
        let every = cfg.train.iterations.div_ceil(o.evals).max(1);
        let bg = cfg.train.background;
        let mut probe = |tr: &Trainer| -> Result<(), ReconError> {
            let (psnr, ssim) = evaluate(&tr.model, &data.test, bg)?;
            let r = BenchRow {
                preset: preset.name(),
                iteration: tr.iteration,
                seconds: tr.seconds,
                psnr,
                ssim,
                gaussians: tr.model.gaussians.len(),
                peak_mib: crate::memory::peak_mib(),
            };
            row(&r);
            rows.push(r);
            Ok(())
        };
        fit_probed(
            cfg.train.clone(),
            &data.train,
            &FitOptions::default(),
            every,
            &mut probe,
            progress,
        )
        .map_err(|source| PipelineError::Reconstruct {
            path: dataset.to_path_buf(),
            source,
        })?;
    }
    Ok(rows)
}
