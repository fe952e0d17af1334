//! The computation behind `riggs export`: load a rig folder or a skinned glTF as an asset,
//! reduce its keys, take the asset as a reader of the file will see it, and measure the
//! error that costs against the input's own motion (and, with morph detail, against the
//! captured motion the rig was fitted to).

use super::detail::{self, DetailError, DetailReport};
use super::{AssetError, ProxyOptions};
use crate::io::{gltf, IoError};
use riggs_exporters::reduce::{reduce, ReduceOptions, ReduceReport};
use riggs_exporters::{as_written, ExportOptions, SkinnedAsset};
use std::path::{Path, PathBuf};

/// Why an export could not be prepared.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Reading the input failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The rig could not become an asset.
    #[error("{path}: cannot build the asset: {source}")]
    Asset {
        /// The rig folder.
        path: PathBuf,
        /// Why.
        source: AssetError,
    },
    /// The asset breaks the exporters' rules.
    #[error("{path}: refusing to export: {source}")]
    Check {
        /// The input.
        path: PathBuf,
        /// Why.
        source: riggs_exporters::CheckError,
    },
    /// A setting is out of range.
    #[error("{0}")]
    Setting(String),
    /// Morph detail could not be computed.
    #[error(transparent)]
    Detail(#[from] DetailError),
}

/// An export input: the asset, the times at which each clip is compared, reader notes,
/// and the rig when the input was a rig folder.
#[derive(Clone, Debug)]
pub struct Input {
    /// The input as a skinned asset.
    pub asset: SkinnedAsset,
    /// Frame times per clip at which the as-written asset is compared with the input.
    pub times: Vec<Vec<f32>>,
    /// What the reader had to repair.
    pub notes: Vec<String>,
    /// The rig, for rig folders.
    pub rig: Option<crate::rig::Rig>,
}

/// A rig in memory as an export input named `name`; a Gaussian-only rig gets a proxy mesh
/// built with `proxy`. `path` names the rig in errors. The asset is checked.
pub fn input_from_rig(
    rig: crate::rig::Rig,
    name: &str,
    path: &Path,
    proxy: &ProxyOptions,
) -> Result<Input, ReportError> {
    let asset = super::from_rig_with(&rig, name, proxy).map_err(|source| ReportError::Asset {
        path: path.to_path_buf(),
        source,
    })?;
    let input = Input {
        asset,
        times: vec![rig.animation.times.clone()],
        notes: Vec::new(),
        rig: Some(rig),
    };
    riggs_exporters::check(&input.asset).map_err(|source| ReportError::Check {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(input)
}

/// Reads a rig folder (rig.json) or a skinned .glb/.gltf; Gaussian-only rigs get a proxy
/// mesh built with `proxy`. The asset is checked before it is returned.
pub fn load_input(path: &Path, proxy: &ProxyOptions) -> Result<Input, ReportError> {
    let input = if path.is_dir() {
        let rig = crate::rig::Rig::load(path)?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "rig".into());
        return input_from_rig(rig, &name, path, proxy);
    } else {
        let g = gltf::read(path)?;
        let times = g
            .asset
            .clips
            .iter()
            .map(riggs_exporters::usd::sample_times)
            .collect();
        Input {
            asset: g.asset,
            times,
            notes: g.notes,
            rig: None,
        }
    };
    riggs_exporters::check(&input.asset).map_err(|source| ReportError::Check {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(input)
}

/// How to prepare the asset for writing.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Writer options (layout, influences, weight storage, axes, scale).
    pub export: ExportOptions,
    /// Largest position error a removed key may cost; None = 1e-4 of the diagonal.
    pub key_tolerance: Option<f64>,
    /// Largest rotation between neighbouring rotation keys, radians.
    pub max_key_angle: f64,
    /// Morph detail: the captured motion the rig was fitted to and the number of targets.
    pub detail: Option<(crate::io::Motion, usize)>,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            export: ExportOptions::default(),
            key_tolerance: None,
            max_key_angle: 0.5,
            detail: None,
        }
    }
}

/// RMSE and largest distance between matching points.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Errors {
    /// Root-mean-square distance.
    pub rmse: f64,
    /// Largest distance.
    pub max: f64,
}

/// What `prepare` made and measured.
#[derive(Clone, Debug)]
pub struct Prepared {
    /// The asset to hand to the writers (keys reduced, morphs added).
    pub asset: SkinnedAsset,
    /// The asset as a reader of the written file sees it.
    pub written: SkinnedAsset,
    /// Key reduction figures.
    pub reduce: ReduceReport,
    /// Key tolerance used.
    pub tolerance: f64,
    /// Bounding-box diagonal of the input's motion.
    pub diagonal: f64,
    /// As written against the input's own motion.
    pub error: Errors,
    /// Elements compared over all frames.
    pub frames_compared: usize,
    /// Morph detail figures, when asked for.
    pub detail: Option<DetailReport>,
}

impl Prepared {
    /// `e` as a percentage of the diagonal (0 for a zero diagonal).
    pub fn percent(&self, e: f64) -> f64 {
        if self.diagonal > 0.0 {
            100.0 * e / self.diagonal
        } else {
            0.0
        }
    }
}

/// Adds morph detail, reduces keys, and measures the asset as written against the asset
/// before writing (and, with detail, against the capture).
pub fn prepare(input: &Input, s: &Settings) -> Result<Prepared, ReportError> {
    if !(s.max_key_angle > 0.0) {
        return Err(ReportError::Setting(
            "the largest key angle must be positive".into(),
        ));
    }
    let mut asset = input.asset.clone();
    let mut basis = None;
    if let Some((motion, targets)) = &s.detail {
        let rig = input.rig.as_ref().ok_or(DetailError::NotARig)?;
        let b = detail::fit(rig, &asset, motion, *targets)?;
        detail::attach(&mut asset, &b);
        basis = Some(b);
    }
    // The reference is the asset before writing (morphs included): the error measures
    // what writing costs; the detail report measures the capture.
    let reference = sample(&input.asset, &asset, &input.times);
    let diagonal = diagonal(&reference);
    if !diagonal.is_finite() {
        return Err(ReportError::Setting(
            "the skinned positions span an infinite box (rest points or poses overflow f32)".into(),
        ));
    }
    let tolerance = s.key_tolerance.unwrap_or(1e-4 * diagonal);
    if !(tolerance.is_finite() && tolerance >= 0.0) {
        return Err(ReportError::Setting(format!(
            "key tolerance {tolerance} must be >= 0"
        )));
    }
    let rep = reduce(
        &mut asset,
        &ReduceOptions {
            tolerance,
            max_key_angle: s.max_key_angle,
        },
    );
    let written = as_written(&asset, &s.export);
    let got = sample(&input.asset, &written, &input.times);
    let error = errors(&reference, &got);
    let detail = match (&s.detail, basis) {
        (Some((motion, _)), Some(b)) => Some(detail::measure(&written, motion, b)),
        _ => None,
    };
    Ok(Prepared {
        asset,
        written,
        reduce: rep,
        tolerance,
        diagonal,
        error,
        frames_compared: input.times.iter().map(Vec::len).sum(),
        detail,
    })
}

/// Skinned mesh vertices then splat centres of `a`, per clip per time. Elements of
/// `shape` decide which sets are compared, so a dropped splat layout still lines up.
pub fn sample(shape: &SkinnedAsset, a: &SkinnedAsset, times: &[Vec<f32>]) -> Vec<Vec<[f32; 3]>> {
    let mut out = Vec::new();
    for (clip, ts) in a.clips.iter().zip(times) {
        for &t in ts {
            let mut p = a.skinned_mesh(clip, t);
            if let (Some(s), Some(_)) = (&a.splats, &shape.splats) {
                p.extend(riggs_exporters::asset::skin_points(
                    &a.skin_matrices(clip, t),
                    &s.positions,
                    &s.influences,
                ));
            }
            out.push(p);
        }
    }
    out
}

/// Bounding-box diagonal over every frame.
pub fn diagonal(frames: &[Vec<[f32; 3]>]) -> f64 {
    let all: Vec<[f32; 3]> = frames.iter().flatten().copied().collect();
    crate::scene::bbox_diagonal(&all) as f64
}

/// RMSE and largest distance between matching points; frames of different sizes (splats
/// not written) compare only their common prefix, the mesh.
pub fn errors(a: &[Vec<[f32; 3]>], b: &[Vec<[f32; 3]>]) -> Errors {
    let (mut sum, mut n, mut worst) = (0.0f64, 0usize, 0.0f64);
    for (fa, fb) in a.iter().zip(b) {
        for (p, q) in fa.iter().zip(fb) {
            let d2: f64 = (0..3).map(|i| (p[i] as f64 - q[i] as f64).powi(2)).sum();
            sum += d2;
            n += 1;
            worst = worst.max(d2.sqrt());
        }
    }
    Errors {
        rmse: (sum / n.max(1) as f64).sqrt(),
        max: worst,
    }
}

/// riggs' own skinning of an asset's first clip at given times: mesh vertices in file
/// order and splat centres, flattened per time.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SkinnedDump {
    /// The times.
    pub times: Vec<f32>,
    /// Scale for relative tolerances.
    pub diagonal: f64,
    /// `mesh[t]` = x, y, z of every vertex.
    pub mesh: Vec<Vec<f32>>,
    /// `splats[t]` = x, y, z of every splat centre.
    pub splats: Vec<Vec<f32>>,
    /// Skin joint names, in skin order.
    pub joint_names: Vec<String>,
    /// `joints[t]` = x, y, z of every skin joint's world origin.
    pub joints: Vec<Vec<f32>>,
}

/// Skins `a`'s mesh and splats at `times` on its first clip (rest pose without clips).
pub fn dump_skinned(a: &SkinnedAsset, times: &[f32], diagonal: f64) -> SkinnedDump {
    let clip = a.clips.first().cloned().unwrap_or_default();
    let flat = |v: Vec<[f32; 3]>| v.into_iter().flatten().collect::<Vec<f32>>();
    SkinnedDump {
        times: times.to_vec(),
        diagonal,
        mesh: times
            .iter()
            .map(|&t| flat(a.skinned_mesh(&clip, t)))
            .collect(),
        splats: times
            .iter()
            .map(|&t| {
                a.splats.as_ref().map_or(Vec::new(), |s| {
                    flat(riggs_exporters::asset::skin_points(
                        &a.skin_matrices(&clip, t),
                        &s.positions,
                        &s.influences,
                    ))
                })
            })
            .collect(),
        joint_names: a.joints.iter().map(|j| j.name.clone()).collect(),
        joints: times
            .iter()
            .map(|&t| {
                a.world_at(&clip, t)
                    .iter()
                    .flat_map(|m| m.w_axis.truncate().as_vec3().to_array())
                    .collect()
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_compare_the_common_prefix() {
        let a = vec![vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]];
        let b = vec![vec![[0.0, 3.0, 4.0]]];
        let e = errors(&a, &b);
        assert_eq!(
            e,
            Errors {
                rmse: 5.0,
                max: 5.0
            }
        );
        assert_eq!(errors(&[], &[]), Errors::default());
    }
}
