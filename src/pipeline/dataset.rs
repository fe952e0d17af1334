//! Stage 0: a dataset folder read into training and test views, turned upright, with the
//! clip's length in seconds.

use super::{PipelineError, ReconConfig};
use crate::io::{dnerf, ground_truth, IoError};
use crate::recon::data::{factor_for, load_views, View};
use crate::recon::joints_gt;
use crate::scene::up::WorldUp;
use std::path::{Path, PathBuf};

/// The clip length (seconds per unit of normalised time) and where it came from.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Duration {
    /// Seconds per unit of normalised time.
    pub seconds: f64,
    /// "--duration", "the capture's frame rate", "gt/ground_truth.json", "gt/joints.json" or
    /// "default (1 s per unit)".
    pub source: &'static str,
}

/// A dataset ready to train on.
#[derive(Clone, Debug)]
pub struct Loaded {
    /// The dataset folder.
    pub root: PathBuf,
    /// Training views at the preset's image size.
    pub train: Vec<View>,
    /// Test views (the test split, else val; empty when neither has frames).
    pub test: Vec<View>,
    /// How the dataset's world was turned upright.
    pub world: WorldUp,
    /// The clip length.
    pub duration: Duration,
    /// The similarity that moved the file's world to the object's (applied before `world`).
    pub placement: crate::io::placement::Similarity,
    /// Metres per riggs unit, when the file's unit is a metre (None: arbitrary units).
    pub metres_per_unit: Option<f64>,
}

impl Loaded {
    /// The distinct training times, in order: the times the rig's clip has keys at.
    pub fn train_times(&self) -> Vec<f32> {
        let mut t: Vec<f32> = self.train.iter().map(|v| v.time).collect();
        t.dedup();
        t
    }
}

/// Reads `root` (D-NeRF or nerfstudio transforms, frames with their masks) with the training
/// views downscaled to `recon.max_side` and the test views to `recon.test_side`.
pub fn load(
    root: &Path,
    recon: &ReconConfig,
    opts: &dnerf::DatasetOptions,
    duration: Option<f64>,
) -> Result<Loaded, PipelineError> {
    recon.check()?;
    let dataset_err = |source: IoError| PipelineError::Dataset {
        path: root.to_path_buf(),
        source,
    };
    let ds = dnerf::read_with(root, opts).map_err(dataset_err)?;
    let side = ds.width.max(ds.height);
    let bg = recon.train.background;
    let frames_err = |split: &str, e: crate::recon::data::DataError| PipelineError::Frames {
        path: root.to_path_buf(),
        split: split.to_string(),
        source: e,
    };
    let train = load_views(&ds, "train", factor_for(side, recon.max_side), bg, true)
        .map_err(|e| frames_err("training", e))?;
    let test_split = if ds.split("test").is_empty() {
        "val"
    } else {
        "test"
    };
    let test = if ds.split(test_split).is_empty() {
        Vec::new()
    } else {
        let f = factor_for(side, recon.test_side.unwrap_or(recon.max_side));
        load_views(&ds, test_split, f, bg, false).map_err(|e| frames_err(test_split, e))?
    };
    let times: Vec<f32> = train.iter().map(|v| v.time).collect();
    let duration = clip_duration(
        root,
        &times,
        duration
            .map(|d| (d, "--duration"))
            .or(ds.seconds_per_unit.map(|d| (d, "the capture's frame rate"))),
    )?;
    Ok(Loaded {
        root: root.to_path_buf(),
        train,
        test,
        world: ds.world,
        duration,
        placement: ds.placement,
        metres_per_unit: ds.metres_per_unit,
    })
}

/// D-NeRF times are normalised to [0, 1]; the clip's seconds come from `explicit` (seconds
/// per unit and where they came from: `--duration`, a frame rate), else the ground truth's
/// own times or duration, else 1 s per unit of time.
pub fn clip_duration(
    dataset: &Path,
    train_times: &[f32],
    explicit: Option<(f64, &'static str)>,
) -> Result<Duration, PipelineError> {
    if let Some((d, source)) = explicit {
        if !(d.is_finite() && d > 0.0) {
            return Err(PipelineError::Setting(format!(
                "--duration must be a positive number of seconds, not {d}"
            )));
        }
        return Ok(Duration { seconds: d, source });
    }
    let gt = dataset.join("gt");
    if gt.join(ground_truth::JSON_NAME).is_file() {
        let g = ground_truth::read(&gt).map_err(PipelineError::GroundTruth)?;
        let (s, n) = (&g.sequence.times, train_times);
        if let (Some(s0), Some(s1), Some(n0), Some(n1)) = (s.first(), s.last(), n.first(), n.last())
        {
            if n1 > n0 && s1 > s0 {
                return Ok(Duration {
                    seconds: (s1 - s0) as f64 / (n1 - n0) as f64,
                    source: "gt/ground_truth.json",
                });
            }
        }
    }
    let joints = gt.join("joints.json");
    if joints.is_file() {
        let j = joints_gt::read(&joints).map_err(PipelineError::GroundTruth)?;
        if let Some(d) = j.duration {
            return Ok(Duration {
                seconds: d,
                source: "gt/joints.json",
            });
        }
    }
    Ok(Duration {
        seconds: 1.0,
        source: "default (1 s per unit)",
    })
}
