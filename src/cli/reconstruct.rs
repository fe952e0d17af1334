use super::progress::Ui;
use riggs::pipeline::{self, Preset, ReconConfig, RunConfig};
use riggs::scene::up::UpChoice;
use std::path::PathBuf;

/// Arguments of `riggs reconstruct`.
#[derive(clap::Args, Clone)]
#[command(
    after_help = "Trains dynamic Gaussians driven by control nodes (RigGS stage 1) on a D-NeRF dataset.\nWrites DIR/checkpoint.bin (every --checkpoint-every iterations; --resume continues from it),\nDIR/recon.json (test PSNR/SSIM, training curve, the initial hull chosen, the up axis),\nDIR/gaussians.ply (canonical), DIR/test_*.png (renders of test views beside the truth) and\nDIR/training.png (loss and PSNR against iterations and seconds).\n\nExamples:\n  riggs reconstruct out/snake --out out/snake-recon --quick\n  riggs reconstruct ../shared/data/video/cesiumman --out out/cesium-recon --resume"
)]
pub struct Args {
    /// What to reconstruct and how (shared with `riggs run`).
    #[command(flatten)]
    pub common: Common,
    /// Iterations between checkpoints (0: none).
    #[arg(long, default_value_t = ReconConfig::preset(Preset::Default).checkpoint_every)]
    pub checkpoint_every: usize,
    /// Print the metrics as one JSON object (and nothing else on stdout).
    #[arg(long)]
    pub json: bool,
}

/// The reconstruction options `riggs reconstruct` and `riggs run` share.
#[derive(clap::Args, Clone)]
pub struct Common {
    /// Dataset folder: D-NeRF (transforms_train.json, ...) or nerfstudio (transforms.json),
    /// frames with the object's mask (see --masks); a `gt/` folder beside the frames (as
    /// `riggs synth` writes) adds metrics against ground truth.
    pub dataset: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// The short preset (100 px, 3000 iterations: demos, quick looks) instead of the
    /// default (200 px, 9000 iterations).
    #[arg(long)]
    pub quick: bool,
    /// Override the preset's iteration count.
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Downscale frames so their longer side is at most this (0: full size). Default: the
    /// preset's (100 quick, 200 default).
    #[arg(long)]
    pub max_side: Option<u32>,
    /// Continue an interrupted reconstruction from its checkpoint when it exists.
    #[arg(long)]
    pub resume: bool,
    /// Seconds per unit of the dataset's normalised time (the clip length). Default: from the
    /// ground truth (gt/ground_truth.json times, gt/joints.json duration_s), else 1 s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Random seed (initial Gaussians, view order, densification, fine-tuning). The same seed
    /// and settings repeat a run exactly; other seeds show how much a result owes to chance.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Up axis of the dataset's world: auto reads it off the cameras (the plane of their
    /// image-right vectors, else their mean image-up, snapped to an axis within 25
    /// degrees); x, y, z, -x, -y or -z force one. Everything riggs writes is +Y up (glTF's).
    #[arg(long, default_value = "auto", allow_hyphen_values = true)]
    pub up: UpChoice,
    /// Folder of object masks with the frames' file names (PNG; white or any non-zero value is
    /// the object), for frames without alpha. Default: DATASET/masks when it exists; a
    /// nerfstudio frame's own mask_path comes first.
    #[arg(long)]
    pub masks: Option<PathBuf>,
    /// The masks mark what to ignore, black on the object (nerfstudio's meaning of
    /// mask_path), not riggs' white object on black.
    #[arg(long)]
    pub invert_masks: bool,
    /// A studio backdrop colour, for frames with neither alpha nor a mask: green, blue or
    /// R,G,B (0..1 or 0..255); pixels within --key-tolerance of it are background.
    #[arg(long, value_parser = riggs::io::masks::ChromaKey::parse, allow_hyphen_values = true)]
    pub key: Option<riggs::io::masks::ChromaKey>,
    /// How far from the --key colour (RGB distance, channels in 0..1) a pixel is still
    /// background; the mask then ramps to the object over the same distance.
    #[arg(long, value_name = "D", default_value_t = riggs::io::masks::ChromaKey::TOLERANCE)]
    pub key_tolerance: f32,
    /// Frame rate of a capture whose frames carry no time (the clip length is their count
    /// over it). Default: the transforms.json's own `fps`, else --duration's rule.
    #[arg(long)]
    pub fps: Option<f64>,
    /// ARAP weight on the nodes, decaying over the whole run instead of the first quarter.
    #[arg(long, help_heading = "Advanced")]
    pub arap: Option<f32>,
    /// Train on a random background colour each iteration (less overfitting of the
    /// background; evaluation stays on the preset's colour).
    #[arg(long, help_heading = "Advanced")]
    pub random_background: bool,
    /// Carve the initial hull from the views of the clip's first N times (0: every view).
    /// Default: the first 13 times, or every view when that hull covers its silhouettes
    /// better (recon.json's "hull" says which).
    #[arg(long, help_heading = "Advanced")]
    pub hull_times: Option<usize>,
}

impl Common {
    /// The run's settings: the preset's, with these overrides.
    pub fn config(&self) -> anyhow::Result<RunConfig> {
        let mut c = RunConfig::preset(if self.quick {
            Preset::Quick
        } else {
            Preset::Default
        });
        c.up = self.up;
        c.duration = self.duration;
        c.masks = riggs::io::masks::MaskOptions {
            dir: self.masks.clone(),
            key: self
                .key
                .map(|k| k.with_tolerance(self.key_tolerance))
                .transpose()
                .map_err(anyhow::Error::msg)?,
            invert: self.invert_masks,
        };
        c.fps = self.fps;
        let r = &mut c.recon;
        if let Some(n) = self.iterations {
            r.train.iterations = n;
        }
        if let Some(s) = self.max_side {
            r.max_side = s;
        }
        r.resume = self.resume;
        r.train.random_background |= self.random_background;
        if let Some(s) = self.seed {
            r.train.seed = s;
        }
        if let Some(n) = self.hull_times {
            *r = r.clone().with_hull_times(n);
        }
        if let Some(w) = self.arap {
            *r = r.clone().with_arap(w);
        }
        Ok(c)
    }
}

/// Runs `riggs reconstruct`.
pub fn run(a: Args, ui: &Ui) -> anyhow::Result<()> {
    let mut cfg = a.common.config()?;
    cfg.recon.checkpoint_every = a.checkpoint_every;
    let progress = ui.sink();
    let data = pipeline::load(
        &a.common.dataset,
        &cfg.recon,
        &cfg.dataset_options(),
        cfg.duration,
    )?;
    progress(riggs::progress::Event::Note(format!(
        "up axis: {}",
        data.world.describe()
    )));
    let rec = pipeline::reconstruct(&data, &cfg.recon, Some(&a.common.out), &progress)?;
    let report = rec.write(&a.common.out, &data)?;
    let tr = &rec.trainer;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "psnr_nodes": report.psnr_nodes,
                "ssim_nodes": report.ssim_nodes,
                "seconds": report.seconds,
                "iterations": report.iterations,
                "gaussians": report.gaussians,
                "hull": report.hull,
                "up": report.up,
            })
        );
    } else {
        let cam = &data.train[0].camera;
        eprintln!(
            "{} iterations, {} Gaussians, {} nodes, {:.1} s ({:.0} ms/iteration at {}x{}); test PSNR {:.2} dB, SSIM {:.4}",
            tr.iteration,
            tr.model.gaussians.len(),
            tr.model.nodes.len(),
            tr.seconds,
            1e3 * tr.seconds / tr.iteration.max(1) as f64,
            cam.width,
            cam.height,
            rec.psnr,
            rec.ssim,
        );
    }
    Ok(())
}
