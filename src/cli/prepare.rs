use super::progress::Ui;
use riggs::io::masks::ChromaKey;
use riggs::pipeline::prepare::{prepare, PrepareOptions};
use std::path::PathBuf;

/// Arguments of `riggs prepare`.
#[derive(clap::Args)]
#[command(
    after_help = "Frames come out of the video with ffmpeg, the cameras from COLMAP (CPU SIFT, sequential matching,\nthe incremental mapper; the masks keep features off the moving object), and everything is written\nas OUT/transforms.json (nerfstudio layout) with OUT/images/, OUT/masks/, the COLMAP model in\nOUT/sparse/0 and OUT/cameras.png (the camera path seen from above, the object at the centre).\nNothing is written unless every step works. Needs the Debian packages ffmpeg and colmap.\n\nExamples:\n  riggs prepare dog.mp4 --masks dog_masks/ --out dog\n  riggs prepare studio.mp4 --key green --max-frames 120 --out studio && riggs run studio --out studio-run"
)]
pub struct Args {
    /// The video (anything ffmpeg decodes).
    pub video: PathBuf,
    /// The dataset folder to write (must not exist).
    #[arg(long)]
    pub out: PathBuf,
    /// Object masks, one per video frame in the frames' order (PNG; white or any non-zero
    /// value is the object).
    #[arg(long)]
    pub masks: Option<PathBuf>,
    /// The masks are black on the object (nerfstudio's "pixels to ignore" meaning).
    #[arg(long)]
    pub invert_masks: bool,
    /// A studio backdrop colour instead of masks: green, blue or R,G,B.
    #[arg(long, value_parser = ChromaKey::parse, allow_hyphen_values = true)]
    pub key: Option<ChromaKey>,
    /// How far from the --key colour (RGB distance, channels in 0..1) a pixel is still
    /// background.
    #[arg(long, value_name = "D", default_value_t = ChromaKey::TOLERANCE)]
    pub key_tolerance: f32,
    /// Frames per second to take (default: every frame, up to --max-frames).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Most frames to take, evenly spaced over the video.
    #[arg(long, default_value_t = PrepareOptions::default().max_frames)]
    pub max_frames: usize,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `riggs prepare`.
pub fn run(a: Args, ui: &Ui) -> anyhow::Result<()> {
    let o = PrepareOptions {
        fps: a.fps,
        max_frames: a.max_frames,
        masks: a.masks.clone(),
        invert_masks: a.invert_masks,
        key: a
            .key
            .map(|k| k.with_tolerance(a.key_tolerance))
            .transpose()
            .map_err(anyhow::Error::msg)?,
    };
    let r = prepare(&a.video, &a.out, &o, &ui.sink())?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        eprintln!(
            "{} frames at {:.2} fps (video {:.2} fps), all registered by COLMAP: riggs run {} --out RUN",
            r.frames,
            r.fps,
            r.video_fps,
            a.out.display()
        );
    }
    Ok(())
}
