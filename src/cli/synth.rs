use super::progress::Ui;
use anyhow::Context;
use riggs::synth::{self, Background, CameraPath, DatasetOptions, ZOO};
use std::path::PathBuf;

/// Arguments of `riggs synth`.
#[derive(clap::Args)]
#[command(
    after_help = "Writes DIR/transforms_{train,val,test}.json, DIR/{train,val,test}/r_XXX.png (RGBA), \
DIR/gt/ (ground truth: ground_truth.json + raw little-endian binaries, creature.json) and DIR/preview.png.

Examples:
  riggs synth --out out/jj
  riggs synth --creature robotarm --frames 120 --size 400 --out out/arm
  riggs synth --creature snake --views-per-time 4 --background black --seed 7 --out out/snake
  riggs synth --creature walker --bvh ../shared/data/bvh/walk.bvh --out out/walker
  riggs synth --list"
)]
pub struct Args {
    /// Creature to render: snake, jumpingjack, quadruped, robotarm or walker (see --list).
    #[arg(long, value_name = "NAME", default_value = "jumpingjack")]
    pub creature: String,
    /// Train times: frames of the clip, evenly spaced from its start to its end.
    #[arg(long, value_name = "N", default_value_t = DatasetOptions::default().frames)]
    pub frames: usize,
    /// Image width and height in pixels.
    #[arg(long, value_name = "PX", default_value_t = DatasetOptions::default().size)]
    pub size: u32,
    /// Train cameras per time (1 = monocular, as in D-NeRF).
    #[arg(long, default_value_t = DatasetOptions::default().views_per_time)]
    pub views_per_time: usize,
    /// Colour where alpha is 0.
    #[arg(long, value_enum, default_value = "white")]
    pub background: Bg,
    /// Seed of the camera path jitter.
    #[arg(long, value_name = "S", default_value_t = DatasetOptions::default().seed)]
    pub seed: u64,
    /// Anti-aliasing: samples per pixel along each axis (1 = none).
    #[arg(long, default_value_t = DatasetOptions::default().samples)]
    pub samples: u32,
    /// BVH clip driving the walker.
    #[arg(long, value_name = "PATH", default_value = synth::DEFAULT_BVH)]
    pub bvh: PathBuf,
    /// Up direction of the written world: an axis (y, z, -x, ...) or three numbers "x,y,z"
    /// (a tilted capture). y is the zoo's own; z writes it as a Blender scene would.
    #[arg(long, value_name = "AXIS|X,Y,Z", default_value = "y", value_parser = parse_direction, allow_hyphen_values = true)]
    pub up: glam::DVec3,
    /// Camera path: orbit (smooth, as a person filming walks round) or teleport (a new
    /// direction every frame on the same elevation band, as D-NeRF's synthetic scenes, which
    /// RigGS' and SC-GS' figures come from).
    #[arg(long, value_enum, default_value = "orbit")]
    pub cameras: Cameras,
    /// Output dataset folder.
    #[arg(long, value_name = "DIR", required_unless_present = "list")]
    pub out: Option<PathBuf>,
    /// Print the creature zoo and exit.
    #[arg(long)]
    pub list: bool,
}

/// An axis name or three comma-separated numbers.
fn parse_direction(s: &str) -> Result<glam::DVec3, String> {
    if let Ok(a) = s.parse::<riggs::scene::up::Axis>() {
        return Ok(a.vector());
    }
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| {
            format!("{s:?} is neither an axis (x, y, z, -x, -y, -z) nor three numbers x,y,z")
        })?;
    match v[..] {
        [x, y, z]
            if (x * x + y * y + z * z).sqrt() > 1e-6 && [x, y, z].iter().all(|c| c.is_finite()) =>
        {
            Ok(glam::DVec3::new(x, y, z))
        }
        _ => Err(format!("{s:?}: want three finite numbers, not all zero")),
    }
}

/// Background colours.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Bg {
    /// RGB 1 where alpha is 0 (as in D-NeRF's white-background training).
    White,
    /// RGB 0 where alpha is 0.
    Black,
}

/// Camera paths.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Cameras {
    /// A smooth orbit.
    Orbit,
    /// A new direction every frame.
    Teleport,
}

/// Renders `creature` with `opt` into `out` (the BVH drives the walker).
pub fn write(
    creature: &str,
    opt: &DatasetOptions,
    bvh: &std::path::Path,
    out: &std::path::Path,
    progress: riggs::progress::Progress,
) -> anyhow::Result<riggs::synth::dataset::Summary> {
    let c = synth::build(creature, bvh)?;
    synth::write(out, &c, opt, progress)
        .with_context(|| format!("cannot write the {creature} dataset to {}", out.display()))
}

/// Runs `riggs synth`.
pub fn run(a: Args, ui: &Ui) -> anyhow::Result<()> {
    if a.list {
        for (name, what) in ZOO {
            println!("{name:<12} {what}");
        }
        return Ok(());
    }
    let out = a.out.context("--out DIR is required")?;
    let start = std::time::Instant::now();
    let opt = DatasetOptions {
        frames: a.frames,
        size: a.size,
        views_per_time: a.views_per_time,
        background: match a.background {
            Bg::White => Background::White,
            Bg::Black => Background::Black,
        },
        seed: a.seed,
        samples: a.samples,
        world_up: a.up,
        cameras: match a.cameras {
            Cameras::Orbit => CameraPath::Orbit,
            Cameras::Teleport => CameraPath::Teleport,
        },
    };
    let s = write(&a.creature, &opt, &a.bvh, &out, &ui.sink())?;
    println!(
        "{}: {} vertices, {} triangles, {} joints ({} moving), {:.2} s clip; {} train / {} val / {} test images of {}x{} in {} ({:.1} s)",
        a.creature,
        s.vertices,
        s.faces,
        s.joints,
        s.moving_joints,
        s.duration,
        s.images[0],
        s.images[1],
        s.images[2],
        a.size,
        a.size,
        out.display(),
        start.elapsed().as_secs_f32()
    );
    Ok(())
}
