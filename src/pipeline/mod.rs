//! The whole product as a library: a video (a D-NeRF dataset folder) in, a rigged,
//! animated asset out.
//!
//! [`run`] calls the stages in order, each a public function a caller may also use alone:
//! [`load`] (views, up axis, clip length) -> [`reconstruct`] (RigGS stage 1) -> [`rig`]
//! (skeleton, weights, poses from the reconstruction's motion) -> [`finetune_rig`] (RigGS
//! stage 2) -> [`score`] (against ground truth, when the dataset has one) -> export (GLB,
//! USD, preview). Settings come from one [`RunConfig`], whose presets own every preset
//! setting; progress goes to a callback ([`crate::progress`]), so nothing is drawn here.
//!
//! ```no_run
//! use riggs::pipeline::{run, Preset, RunConfig};
//! let report = run(
//!     "out/jumpingjack".as_ref(),
//!     "out/jumpingjack-run".as_ref(),
//!     &RunConfig::preset(Preset::Quick),
//!     &riggs::progress::silent,
//! )?;
//! println!("{} joints, skinned PSNR {:?} dB", report.joints, report.psnr_skinned);
//! # Ok::<(), riggs::pipeline::PipelineError>(())
//! ```

pub mod bench;
mod config;
mod dataset;
pub mod prepare;
mod reconstruct;
mod rigging;
mod surface;

pub use config::{Preset, ReconConfig, RunConfig};
pub use dataset::{clip_duration, load, Duration, Loaded};
pub use reconstruct::{finite, reconstruct, write_json, ReconReport, Reconstruction};
pub use rigging::{evaluate_skinned, finetune_rig, rig, score, Finetuned};
pub use surface::{surface, SurfaceConfig, SurfaceReport};

use crate::asset::export::{export, ExportError, Summary, Targets};
use crate::io::IoError;
use crate::progress::{Event, Progress};
use crate::recon::finetune::FinetuneStats;
use crate::rig::Metrics;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Why a run stopped; each names the file or folder at fault.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// A setting is out of range.
    #[error("{0}")]
    Setting(String),
    /// The dataset's transforms could not be read.
    #[error("{path}: cannot read the dataset: {source}")]
    Dataset {
        /// The dataset folder.
        path: PathBuf,
        /// Why.
        source: IoError,
    },
    /// A split's frames could not be loaded.
    #[error("{path}: cannot load the {split} frames: {source}")]
    Frames {
        /// The dataset folder.
        path: PathBuf,
        /// Which split.
        split: String,
        /// Why.
        source: crate::recon::data::DataError,
    },
    /// The ground truth beside the frames could not be read.
    #[error("cannot read the ground truth: {0}")]
    GroundTruth(IoError),
    /// Training failed.
    #[error("{path}: reconstruction failed: {source}")]
    Reconstruct {
        /// The dataset folder.
        path: PathBuf,
        /// Why.
        source: crate::recon::driver::ReconError,
    },
    /// The reconstruction could not be rigged.
    #[error("{path}: cannot rig the reconstruction: {source}")]
    Rig {
        /// The dataset folder.
        path: PathBuf,
        /// Why.
        source: crate::rig::RigError,
    },
    /// Fine-tuning failed.
    #[error("{path}: fine-tuning: {source}")]
    Finetune {
        /// The dataset folder.
        path: PathBuf,
        /// Why.
        source: crate::recon::finetune::FinetuneError,
    },
    /// The rig could not be compared with the ground truth.
    #[error("{path}: ground truth: {source}")]
    Score {
        /// The ground-truth folder.
        path: PathBuf,
        /// Why.
        source: crate::rig::RigError,
    },
    /// No surface could be made from the rig.
    #[error("proxy mesh: {0}")]
    Surface(#[from] crate::asset::proxy::ProxyError),
    /// Rendering for an evaluation failed.
    #[error(transparent)]
    Render(#[from] crate::render::RenderError),
    /// The asset could not be written.
    #[error("{path}: {source}")]
    Export {
        /// The rig folder.
        path: PathBuf,
        /// Why.
        source: ExportError,
    },
    /// An output file could not be written.
    #[error(transparent)]
    Io(#[from] IoError),
}

/// What a run measured: `metrics.json`, and what `riggs run --json` prints.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    /// Node-driven test PSNR (RigGS stage 1).
    pub psnr_nodes: Option<f64>,
    /// Node-driven test SSIM.
    pub ssim_nodes: Option<f64>,
    /// Rig-driven test PSNR after fine-tuning.
    pub psnr_skinned: Option<f64>,
    /// Rig-driven test SSIM after fine-tuning.
    pub ssim_skinned: Option<f64>,
    /// Joints of the rig.
    pub joints: usize,
    /// CD-J2J against the ground truth, % of the diagonal (null without one).
    pub cd_j2j_pct: Option<f64>,
    /// CD-J2J without the leaf bones' tips.
    pub cd_j2j_heads_pct: Option<f64>,
    /// Share of the truth's leaf joints with a rig joint within 5 % of the diagonal.
    pub leaf_recall: Option<f64>,
    /// The truth's leaf farthest from the rig, % of the diagonal.
    pub leaf_worst_pct: Option<f64>,
    /// Seconds for the whole run.
    pub seconds: f64,
    /// Seconds of training.
    pub reconstruction_seconds: f64,
    /// The initial hull chosen.
    pub hull: crate::recon::train::HullChoice,
    /// Gaussians of the reconstruction.
    pub gaussians: usize,
    /// Seconds per unit of normalised time.
    pub duration_seconds: f64,
    /// Where the clip length came from.
    pub duration_source: &'static str,
    /// The dataset's up axis and the rotation applied.
    pub up: serde_json::Value,
    /// Width and height of the test views the PSNRs are taken on.
    pub test_size: [u32; 2],
    /// Background the views are composited on.
    pub background: [f32; 3],
    /// Rig-driven test PSNR before fine-tuning.
    pub psnr_skinned_before_finetune: Option<f64>,
    /// Rig-driven test SSIM before fine-tuning.
    pub ssim_skinned_before_finetune: Option<f64>,
    /// What fine-tuning did.
    pub finetune: FinetuneStats,
    /// The rig's own metrics.
    pub rig: Metrics,
    /// Why a ground-truth metric is missing, when one is.
    pub note: Option<String>,
    /// The textured surface the asset carries.
    pub surface: SurfaceReport,
    /// What the export wrote and the error of the asset as written.
    pub export: Summary,
    /// Metres per riggs unit the asset was written at.
    pub export_scale: f32,
    /// Metres per riggs unit of the capture, when its file is metric (None: arbitrary units).
    pub metres_per_unit: Option<f64>,
}

/// Runs the whole product on the dataset folder `dataset`, writing into `out`:
/// `recon/` (checkpoint, renders, `recon.json`, `training.png`), `rig/` (the rig and its
/// pictures), `asset.glb`, `asset.usda` with `asset_texture.png`, `asset.png`, `skinned_*.png`
/// and `metrics.json`.
pub fn run(
    dataset: &Path,
    out: &Path,
    cfg: &RunConfig,
    progress: Progress,
) -> Result<RunReport, PipelineError> {
    let t0 = std::time::Instant::now();
    let data = load(dataset, &cfg.recon, &cfg.dataset_options(), cfg.duration)?;
    progress(Event::Note(format!("up axis: {}", data.world.describe())));
    let recon_dir = out.join("recon");
    let rec = reconstruct(&data, &cfg.recon, Some(&recon_dir), progress)?;
    rec.write(&recon_dir, &data)?;
    let res = rig(&rec, &data, &cfg.rig, progress)?;
    let mut rig = res.rig.clone();
    let ft = finetune_rig(&mut rig, &rec, &data, &cfg.finetune, progress)?;
    let mut metrics = res.metrics.clone();
    let note = score(&res, &rig, &data, &mut metrics)?;
    if let Some(n) = &note {
        progress(Event::Note(n.clone()));
    }
    let (sf, surface_report) = surface(&rig, &data, &cfg.surface, progress)?;
    rig.surface = Some(sf);
    let scale = cfg
        .scale
        .map(f64::from)
        .or(data.metres_per_unit)
        .unwrap_or(1.0);
    // A re-export of the rig folder keeps the size this run's asset has.
    rig.metres_per_unit = (scale != 1.0).then_some(scale);
    let rig_dir = out.join("rig");
    rig.save(&rig_dir)?;
    crate::rig::plot::write_pictures(&rig, &rig_dir)?;
    let joints = rig.skeleton.len();
    let export_err = |source| PipelineError::Export {
        path: rig_dir.clone(),
        source,
    };
    let input = crate::asset::report::input_from_rig(rig, "rig", &rig_dir, &cfg.proxy)
        .map_err(|e| export_err(e.into()))?;
    let targets = Targets {
        glb: Some(out.join("asset.glb")),
        usd: Some(out.join("asset.usda")),
        preview: Some(out.join("asset.png")),
        preview_width: cfg.preview_width,
    };
    let mut settings = cfg.export.clone();
    settings.export.scale = scale as f32;
    let (_, summary) = export(&input, &rig_dir, &settings, &targets).map_err(export_err)?;
    let bg = rec.trainer.config.background;
    let (ps, ss) = evaluate_skinned(&ft.model, &data.test, bg, data.duration.seconds, Some(out))?;
    let report = RunReport {
        psnr_nodes: finite(rec.psnr),
        ssim_nodes: finite(rec.ssim),
        psnr_skinned: finite(ps),
        ssim_skinned: finite(ss),
        joints,
        cd_j2j_pct: metrics.cd_j2j_pct,
        cd_j2j_heads_pct: metrics.cd_j2j_heads_pct,
        leaf_recall: metrics.leaf_recall,
        leaf_worst_pct: metrics.leaf_worst_pct,
        seconds: t0.elapsed().as_secs_f64(),
        reconstruction_seconds: rec.trainer.seconds,
        hull: rec.trainer.hull.clone(),
        gaussians: rec.trainer.model.gaussians.len(),
        duration_seconds: data.duration.seconds,
        duration_source: data.duration.source,
        up: data.world.to_json(),
        test_size: data
            .test
            .first()
            .map_or([0, 0], |v| [v.camera.width, v.camera.height]),
        background: bg,
        psnr_skinned_before_finetune: finite(ft.before.0),
        ssim_skinned_before_finetune: finite(ft.before.1),
        finetune: ft.stats,
        rig: metrics,
        note,
        surface: surface_report,
        export: summary,
        export_scale: settings.export.scale,
        metres_per_unit: data.metres_per_unit,
    };
    write_json(&out.join("metrics.json"), &report)?;
    Ok(report)
}
