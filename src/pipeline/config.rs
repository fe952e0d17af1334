//! What a run does: one typed configuration whose presets own every preset setting, so the
//! CLI, the benches and a library user start from the same defaults.

use crate::asset::report::Settings as ExportSettings;
use crate::asset::ProxyOptions;
use crate::recon::finetune::FinetuneConfig;
use crate::recon::train::TrainConfig;
use crate::rig::RigOptions;
use crate::scene::up::UpChoice;

/// The two presets.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// A short run for demos and quick looks (100 px, 3000 iterations).
    Quick,
    /// The full run (200 px, 9000 iterations).
    #[default]
    Default,
}

impl Preset {
    /// The preset's name in tables and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Quick => "quick",
            Preset::Default => "default",
        }
    }
}

/// Stage 1: how the dynamic Gaussians are trained and on what images.
#[derive(Clone, Debug, PartialEq)]
pub struct ReconConfig {
    /// The training settings.
    pub train: TrainConfig,
    /// Longer side the training views are downscaled to (0: full size).
    pub max_side: u32,
    /// Longer side of the test views (None: as the training views).
    pub test_side: Option<u32>,
    /// Iterations between checkpoints (0: none).
    pub checkpoint_every: usize,
    /// Continue from the checkpoint in the output folder when there is one.
    pub resume: bool,
}

impl ReconConfig {
    /// The preset's reconstruction.
    pub fn preset(p: Preset) -> Self {
        let (train, max_side) = match p {
            Preset::Quick => (TrainConfig::quick(), 100),
            Preset::Default => (TrainConfig::default(), 200),
        };
        ReconConfig {
            train,
            max_side,
            test_side: None,
            checkpoint_every: 500,
            resume: false,
        }
    }

    /// Refuses settings no run can use, before anything is read.
    pub fn check(&self) -> Result<(), super::PipelineError> {
        let bad = |m: String| Err(super::PipelineError::Setting(m));
        if self.train.iterations == 0 {
            return bad("--iterations must be at least 1".into());
        }
        let w = self.train.arap_weight;
        if !(w.is_finite() && w >= 0.0) {
            return bad(format!("--arap {w} must be a finite weight >= 0"));
        }
        Ok(())
    }

    /// Trains for `n` iterations instead of the preset's.
    pub fn with_iterations(mut self, n: usize) -> Self {
        self.train.iterations = n;
        self
    }

    /// Carves the initial hull from the views of the first `n` times only (0: every view),
    /// without comparing it with the hull of every view.
    pub fn with_hull_times(mut self, n: usize) -> Self {
        self.train.hull_times = n;
        self.train.hull_compare = false;
        self
    }

    /// An ARAP weight on the nodes that decays over the whole run, not its first quarter.
    pub fn with_arap(mut self, weight: f32) -> Self {
        self.train.arap_weight = weight;
        self.train.arap_until = 1.0;
        self
    }
}

/// The whole run: dataset reading, reconstruction, rigging, fine-tuning and export.
#[derive(Clone, Debug)]
pub struct RunConfig {
    /// The preset the settings came from (recorded in reports).
    pub preset: Preset,
    /// Up axis of the dataset's world.
    pub up: UpChoice,
    /// Where the frames' masks come from when they have no alpha.
    pub masks: crate::io::masks::MaskOptions,
    /// Frame rate of a capture whose times are its frames' order.
    pub fps: Option<f64>,
    /// Seconds per unit of the dataset's normalised time (None: from the ground truth,
    /// else 1 s).
    pub duration: Option<f64>,
    /// Stage 1.
    pub recon: ReconConfig,
    /// The rig fitted to the reconstruction's motion.
    pub rig: RigOptions,
    /// Stage 2: the rigged Gaussians fine-tuned by rendering. Its background, mask weight
    /// and seed are the reconstruction's (one seed repeats or varies the whole run).
    pub finetune: FinetuneConfig,
    /// The textured surface (proxy mesh) of the rig.
    pub surface: super::SurfaceConfig,
    /// How the asset is written (its scale is `scale`'s).
    pub export: ExportSettings,
    /// Metres per riggs unit in the export; None: the capture's own when its file is metric
    /// (the normalisation undone), else 1.
    pub scale: Option<f32>,
    /// The proxy mesh of the Gaussian-only rig.
    pub proxy: ProxyOptions,
    /// Width in pixels of each panel of `asset.png`.
    pub preview_width: u32,
}

impl RunConfig {
    /// The preset's settings.
    pub fn preset(p: Preset) -> Self {
        RunConfig {
            preset: p,
            up: UpChoice::Auto,
            masks: crate::io::masks::MaskOptions::default(),
            fps: None,
            duration: None,
            recon: ReconConfig::preset(p),
            rig: Self::video_rig(),
            finetune: match p {
                Preset::Quick => FinetuneConfig::quick(),
                Preset::Default => FinetuneConfig::default(),
            },
            surface: super::SurfaceConfig::default(),
            export: ExportSettings::default(),
            scale: None,
            proxy: ProxyOptions::default(),
            preview_width: crate::asset::preview::DEFAULT_WIDTH,
        }
    }

    /// How the dataset is read: its up axis, masks and frame rate.
    pub fn dataset_options(&self) -> crate::io::dnerf::DatasetOptions {
        crate::io::dnerf::DatasetOptions {
            up: self.up,
            masks: self.masks.clone(),
            fps: self.fps,
        }
    }

    /// The rig settings for reconstructed motion: it is noisy, so only the rest shape and
    /// weights are polished (re-fitting the poses there fits the noise and raised the
    /// held-out error), and a 100x stronger temporal prior once the skeleton is fixed keeps
    /// thin parts from turning about their axis between frames. Leaf bones get tip joints
    /// where their Gaussians end 6 % of the diagonal or more past the pivot: the zoo's leaf
    /// recall rose from 0.18-0.61 to 0.18-0.81 and CesiumMan's farthest leaf came 2.8 points
    /// closer, at no cost in PSNR (docs/EXPERIMENTS.md, "Tip joints").
    pub fn video_rig() -> RigOptions {
        RigOptions {
            polish_rounds: 1,
            pose_smooth: Some(1e-2),
            leaf_tips: Some(0.06),
            ..RigOptions::default()
        }
    }
}

impl Default for RunConfig {
    fn default() -> Self {
        Self::preset(Preset::Default)
    }
}
