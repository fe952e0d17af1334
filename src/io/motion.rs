//! One entry point for every deforming input: detects the format of a path and returns
//! the motion it holds (elements over time), with ground truth when the input has a rig.

use super::{dnerf, gaussian_ply, gltf, ground_truth, mesh_seq, IoError};
use crate::scene::up::{UpChoice, WorldUp};
use crate::scene::{Gaussians, GroundTruth, Sequence};
use std::path::Path;

/// Elements moving over time, as any reader provides them.
#[derive(Clone, Debug)]
pub struct Motion {
    /// The tracked elements.
    pub sequence: Sequence,
    /// The rest-frame Gaussians when the elements are Gaussians.
    pub gaussians: Option<Gaussians>,
    /// The known rig, for inputs that have one (sampled glTF, synthetic creatures).
    pub ground_truth: Option<GroundTruth>,
    /// What the input was, for reports ("gltf", "ground_truth", "mesh_sequence", "gaussians").
    pub source: String,
    /// How the input's world was turned upright (inputs with cameras; the others keep their
    /// own axes).
    pub world: WorldUp,
}

/// Options for inputs that need a sampling rate or a clip.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Frames per second for glTF clips and frame folders.
    pub fps: f32,
    /// glTF clip by name or index; the first when None.
    pub clip: Option<String>,
    /// Up axis of inputs with cameras (a dataset with ground truth); an axis given for an
    /// input without cameras is refused.
    pub up: UpChoice,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            fps: 24.0,
            clip: None,
            up: UpChoice::Auto,
        }
    }
}

/// The cameras' up axis of the dataset holding ground-truth folder `gt_dir` (the folder
/// itself, or the one above it, with transforms files); None when neither has cameras.
fn dataset_up(gt_dir: &Path, up: UpChoice) -> Result<Option<WorldUp>, IoError> {
    let has_cameras =
        |d: &Path| d.join("transforms_train.json").exists() || d.join("transforms.json").exists();
    let dir = [Some(gt_dir), gt_dir.parent()]
        .into_iter()
        .flatten()
        .find(|d| has_cameras(d));
    dir.map(|d| dnerf::read(d, up).map(|ds| ds.world))
        .transpose()
}

/// Refuses `--up` for an input without cameras, whose axes riggs keeps.
fn no_cameras(path: &Path, up: UpChoice) -> Result<WorldUp, IoError> {
    match up {
        UpChoice::Auto => Ok(WorldUp::unchanged()),
        UpChoice::Axis(a) => Err(IoError::format(
            path,
            "up axis",
            format!("--up {a} applies to inputs with cameras; this input keeps its own axes (turn the asset on export with `riggs export --up {a}`)"),
        )),
    }
}

/// Reads a glTF/GLB, a ground-truth folder (or a synth dataset with `gt/`), a folder of
/// mesh frames, a folder of Gaussian PLY frames or a single Gaussian PLY.
pub fn load_motion(path: &Path, opt: &LoadOptions) -> Result<Motion, IoError> {
    let ext = super::extension(path);
    if path.is_file() {
        return match ext.as_deref() {
            Some("glb" | "gltf") => {
                let a = gltf::read(path)?;
                let clip = gltf::pick_clip(&a.asset, opt.clip.as_deref())
                    .map_err(|p| IoError::format(path, "animations", p))?;
                let times = gltf::sample_times(clip, opt.fps)
                    .map_err(|p| IoError::format(path, "animations", p))?;
                let gt = gltf::to_ground_truth(&a.asset, clip, &times)
                    .map_err(|e| IoError::format(path, "skin", e.to_string()))?;
                Ok(Motion {
                    sequence: gt.sequence.clone(),
                    gaussians: None,
                    ground_truth: Some(gt),
                    source: "gltf".into(),
                    world: no_cameras(path, opt.up)?,
                })
            }
            Some("ply") => {
                let g = gaussian_ply::read(path)?;
                let sequence =
                    Sequence::from_frames(vec![0.0], vec![g.positions.clone()], Vec::new())
                        .map_err(|e| IoError::format(path, "values", e.to_string()))?;
                Ok(Motion {
                    sequence,
                    gaussians: Some(g),
                    ground_truth: None,
                    source: "gaussians".into(),
                    world: no_cameras(path, opt.up)?,
                })
            }
            _ => Err(IoError::format(
                path,
                "file",
                "not a motion input: expected .glb, .gltf, .ply or a folder",
            )),
        };
    }
    if !path.is_dir() {
        return Err(IoError::format(path, "path", "does not exist"));
    }
    for gt_dir in [path.to_path_buf(), path.join("gt")] {
        if gt_dir.join(ground_truth::JSON_NAME).is_file() {
            let mut gt = ground_truth::read(&gt_dir)?;
            let world = match dataset_up(&gt_dir, opt.up)? {
                Some(w) => w,
                None => no_cameras(path, opt.up)?,
            };
            gt.turn(&world);
            return Ok(Motion {
                sequence: gt.sequence.clone(),
                gaussians: None,
                ground_truth: Some(gt),
                source: "ground_truth".into(),
                world,
            });
        }
    }
    // Frame folders are timed by the rate alone.
    if !(opt.fps.is_finite() && opt.fps > 0.0) {
        return Err(IoError::format(
            path,
            "frame rate",
            format!("{} frames per second is not a positive number", opt.fps),
        ));
    }
    let plys = mesh_seq::natural_files(path, &["ply"])?;
    if let Some(first) = plys.first() {
        if gaussian_ply::is_gaussian(first)? {
            let (g, sequence) = gaussian_ply::read_sequence(path, opt.fps)?;
            return Ok(Motion {
                sequence,
                gaussians: Some(g),
                ground_truth: None,
                source: "gaussians".into(),
                world: no_cameras(path, opt.up)?,
            });
        }
    }
    let sequence = mesh_seq::read(path, opt.fps)?;
    Ok(Motion {
        sequence,
        gaussians: None,
        ground_truth: None,
        source: "mesh_sequence".into(),
        world: no_cameras(path, opt.up)?,
    })
}
