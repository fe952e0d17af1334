//! Drives training: fresh or resumed from a checkpoint, progress with loss and PSNR,
//! checkpoints every N iterations, a logged training curve.

use super::checkpoint;
use super::data::View;
use super::train::{LogEntry, TrainConfig, TrainError, Trainer};
use crate::io::IoError;
use crate::progress::{Event, Progress};
use std::path::PathBuf;
use std::time::Instant;

/// Why reconstruction stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReconError {
    /// Training failed.
    #[error(transparent)]
    Train(#[from] TrainError),
    /// A checkpoint could not be read or written.
    #[error(transparent)]
    Io(#[from] IoError),
    /// A checkpoint belongs to another run.
    #[error("{path}: {problem}")]
    Resume {
        /// The checkpoint.
        path: PathBuf,
        /// What does not match.
        problem: String,
    },
}

/// How to drive a run.
#[derive(Clone, Debug)]
pub struct FitOptions {
    /// Checkpoint file; None for no checkpoints.
    pub checkpoint: Option<PathBuf>,
    /// Iterations between checkpoints (rounded up to a multiple of the rebind interval,
    /// where the node binding is recomputed anyway, so a resumed run continues exactly).
    pub checkpoint_every: usize,
    /// Continue from the checkpoint when it exists.
    pub resume: bool,
    /// Iterations between training-curve entries.
    pub log_every: usize,
    /// Stop after this many iterations in this process (a simulated kill, for tests).
    pub stop_after: Option<usize>,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            checkpoint: None,
            checkpoint_every: 500,
            resume: false,
            log_every: 50,
            stop_after: None,
        }
    }
}

/// Trains on `views` (fresh, or resumed when asked and a checkpoint exists), reporting
/// each iteration to `progress`.
pub fn fit(
    config: TrainConfig,
    views: &[View],
    o: &FitOptions,
    progress: Progress,
) -> Result<Trainer, ReconError> {
    fit_probed(config, views, o, 0, &mut |_| Ok(()), progress)
}

/// [`fit`], calling `probe` every `probe_every` iterations (0: never) and once on the finished
/// model; the probe's time is left out of the training seconds, and it cannot change the
/// run (the same settings give the same model with or without probes).
pub fn fit_probed(
    config: TrainConfig,
    views: &[View],
    o: &FitOptions,
    probe_every: usize,
    probe: &mut dyn FnMut(&Trainer) -> Result<(), ReconError>,
    progress: Progress,
) -> Result<Trainer, ReconError> {
    let mut tr = match (&o.checkpoint, o.resume) {
        (Some(p), true) if p.exists() => {
            let t = checkpoint::load(p)?;
            if t.config != config {
                return Err(ReconError::Resume {
                    path: p.clone(),
                    problem: "the checkpoint was made with other settings; rerun without --resume or with the same preset".into(),
                });
            }
            if t.proj.last.len() != views.len() {
                return Err(ReconError::Resume {
                    path: p.clone(),
                    problem: format!(
                        "the checkpoint was trained on {} views, this dataset has {}",
                        t.proj.last.len(),
                        views.len()
                    ),
                });
            }
            t
        }
        _ => Trainer::new(config, views)?,
    };
    let total = tr.config.iterations;
    let rb = tr.config.rebind_every.max(1);
    let every = o.checkpoint_every.max(1).div_ceil(rb) * rb;
    const STEP: &str = "reconstruct";
    progress(Event::Start {
        step: STEP,
        total: total as u64,
    });
    progress(Event::Advance {
        step: STEP,
        done: tr.iteration as u64,
        status: None,
    });
    let start = Instant::now();
    let base = tr.seconds;
    // Seconds spent in probes, left out of the training time.
    let mut probing = 0.0f64;
    let (mut acc_l, mut acc_p, mut acc_n) = (0.0f64, 0.0f64, 0usize);
    let mut done_here = 0;
    while tr.iteration < total {
        if o.stop_after.is_some_and(|s| done_here >= s) {
            break;
        }
        let s = tr.step(views)?;
        done_here += 1;
        acc_l += s.loss;
        acc_p += s.psnr.min(99.0);
        acc_n += 1;
        tr.seconds = base + start.elapsed().as_secs_f64() - probing;
        if tr.iteration % o.log_every.max(1) == 0 || tr.iteration == total {
            let e = LogEntry {
                iteration: tr.iteration,
                seconds: tr.seconds,
                loss: acc_l / acc_n as f64,
                psnr: acc_p / acc_n as f64,
                gaussians: tr.model.gaussians.len(),
            };
            progress(Event::Advance {
                step: STEP,
                done: tr.iteration as u64,
                status: Some(format!("loss {:.4} psnr {:.2} dB", e.loss, e.psnr)),
            });
            tr.log.push(e);
            (acc_l, acc_p, acc_n) = (0.0, 0.0, 0);
        } else {
            progress(Event::Advance {
                step: STEP,
                done: tr.iteration as u64,
                status: None,
            });
        }
        if let Some(p) = &o.checkpoint {
            if tr.iteration % every == 0 || tr.iteration == total {
                checkpoint::save(&tr, p)?;
            }
        }
        if probe_every > 0 && tr.iteration % probe_every == 0 && tr.iteration < total {
            let t = Instant::now();
            probe(&tr)?;
            probing += t.elapsed().as_secs_f64();
        }
    }
    progress(Event::Finish { step: STEP });
    // A checkpoint loads bound to the nodes where they ended (`checkpoint::load` rebinds); the
    // run in memory was bound at the last rebind interval. Rebinding here makes a finished run
    // and its reloaded checkpoint the same model, so `--resume` repeats the rig exactly
    // (jumpingjack: 15 joints fresh, 19 from its own final checkpoint before this). A call
    // that trained nothing holds the model as loaded or built, already bound.
    if done_here > 0 {
        tr.model.rebind();
    }
    if probe_every > 0 {
        probe(&tr)?;
    }
    Ok(tr)
}
