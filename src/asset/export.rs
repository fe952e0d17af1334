//! Writing an asset to files: prepare it (keys reduced, the error of the asset as written
//! measured), encode GLB and USD in memory, then write each atomically and draw the
//! preview from the written GLB. Nothing is written when encoding fails.

use super::preview::{check_size, panel_height, preview_file, PreviewError};
use super::report::{prepare, Input, Prepared, ReportError, Settings};
use crate::io::{write_atomic, IoError};
use riggs_exporters::SplatLayout;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The asset could not be prepared (bad settings, broken rig).
    #[error(transparent)]
    Prepare(#[from] ReportError),
    /// The writers refused the asset.
    #[error("refusing to export: {0}")]
    Check(#[from] riggs_exporters::CheckError),
    /// A file could not be written.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The preview could not be drawn.
    #[error("preview {path}: {source}")]
    Preview {
        /// The picture.
        path: PathBuf,
        /// Why.
        source: PreviewError,
    },
}

/// Which files to write.
#[derive(Clone, Debug, Default)]
pub struct Targets {
    /// The GLB.
    pub glb: Option<PathBuf>,
    /// The USD text file.
    pub usd: Option<PathBuf>,
    /// A PNG of the written GLB at two times (needs `glb`).
    pub preview: Option<PathBuf>,
    /// Width of each preview panel in pixels.
    pub preview_width: u32,
}

/// One written file.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Written {
    /// Where.
    pub path: String,
    /// Its size.
    pub bytes: usize,
}

/// Morph detail figures, as percentages of the diagonal.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DetailSummary {
    /// Morph targets baked.
    pub targets: usize,
    /// Share of the residual energy they keep.
    pub energy_kept: f64,
    /// Singular values of the residuals.
    pub singular_values: Vec<f64>,
    /// RMSE against the capture without morphs.
    pub rmse_percent_diagonal_without: f64,
    /// RMSE with morphs.
    pub rmse_percent_diagonal_with: f64,
    /// Largest error without morphs.
    pub max_error_percent_diagonal_without: f64,
    /// Largest error with morphs.
    pub max_error_percent_diagonal_with: f64,
}

/// What an export wrote and what the asset as written costs (`riggs export --json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// The input, as given.
    pub input: String,
    /// The GLB written.
    pub glb: Option<Written>,
    /// The USD written.
    pub usd: Option<Written>,
    /// The base-colour texture written beside the USD (the GLB embeds its own copy).
    pub texture: Option<Written>,
    /// Skin joints.
    pub joints: usize,
    /// Mesh vertices.
    pub vertices: usize,
    /// Mesh triangles.
    pub triangles: usize,
    /// Splats written.
    pub splats: usize,
    /// Animation clips.
    pub clips: usize,
    /// Frames compared with the input.
    pub frames_compared: usize,
    /// Key reduction tolerance in scene units.
    pub key_tolerance: f64,
    /// Keys before reduction.
    pub keys_before: usize,
    /// Keys after.
    pub keys_after: usize,
    /// Keys removed.
    pub keys_removed: usize,
    /// Channels dropped because they never move.
    pub channels_dropped: usize,
    /// Largest error a removed key costs.
    pub key_error_max: f64,
    /// Bounding-box diagonal of the input's motion.
    pub diagonal: f64,
    /// RMSE of the asset as written against the input, % of the diagonal.
    pub rmse_percent_diagonal: f64,
    /// Largest error, % of the diagonal.
    pub max_error_percent_diagonal: f64,
    /// Morph detail figures.
    pub detail: Option<DetailSummary>,
    /// What the reader had to repair.
    pub notes: Vec<String>,
    /// The preview written.
    pub preview: Option<String>,
}

/// Prepares `input` with `settings` and writes `targets`; `name` is the input as the user
/// gave it, for the summary.
pub fn export(
    input: &Input,
    name: &Path,
    settings: &Settings,
    targets: &Targets,
) -> Result<(Prepared, Summary), ExportError> {
    if let Some(png) = &targets.preview {
        check_size(targets.preview_width, panel_height(targets.preview_width)).map_err(
            |source| ExportError::Preview {
                path: png.clone(),
                source,
            },
        )?;
    }
    let p = prepare(input, settings)?;
    let opts = &settings.export;
    let glb = match &targets.glb {
        Some(_) => Some(riggs_exporters::write_glb(&p.asset, opts)?),
        None => None,
    };
    let texture = p
        .asset
        .mesh
        .as_ref()
        .and_then(|m| m.material.as_ref())
        .filter(|m| !m.base_color_png.is_empty());
    // The USD refers to its texture by a name beside it: asset.usda -> asset_texture.png.
    let texture_path = match (&targets.usd, texture) {
        (Some(u), Some(_)) => {
            let mut name = u.file_stem().unwrap_or_default().to_os_string();
            name.push("_texture.png");
            Some(u.with_file_name(name))
        }
        _ => None,
    };
    let texture_ref = texture_path
        .as_ref()
        .and_then(|t| t.file_name())
        .map(|n| format!("./{}", n.to_string_lossy()));
    let usd = match &targets.usd {
        Some(_) => Some(riggs_exporters::write_usda(
            &p.asset,
            opts,
            texture_ref.as_deref(),
        )?),
        None => None,
    };
    let written = |path: &Option<PathBuf>, bytes: Option<&[u8]>| -> Result<_, IoError> {
        match (path, bytes) {
            (Some(path), Some(b)) => {
                write_atomic(path, b)?;
                Ok(Some(Written {
                    path: path.display().to_string(),
                    bytes: b.len(),
                }))
            }
            _ => Ok(None),
        }
    };
    let glb_written = written(&targets.glb, glb.as_deref())?;
    let texture_written = written(&texture_path, texture.map(|m| m.base_color_png.as_slice()))?;
    let usd_written = written(&targets.usd, usd.as_ref().map(|u| u.as_bytes()))?;
    if let (Some(png), Some(path)) = (&targets.preview, &targets.glb) {
        preview_file(path, png, targets.preview_width).map_err(|source| ExportError::Preview {
            path: png.clone(),
            source,
        })?;
    }
    let mut summary = summarise(input, name, &p, settings, glb_written, usd_written, targets);
    summary.texture = texture_written;
    Ok((p, summary))
}

fn summarise(
    input: &Input,
    name: &Path,
    p: &Prepared,
    settings: &Settings,
    glb: Option<Written>,
    usd: Option<Written>,
    targets: &Targets,
) -> Summary {
    let rep = &p.reduce;
    let splats = if settings.export.splats == SplatLayout::None {
        0
    } else {
        p.asset.splats.as_ref().map_or(0, |s| s.positions.len())
    };
    let pct = |e: f64, d: f64| 100.0 * e / d.max(1e-30);
    Summary {
        input: name.display().to_string(),
        glb,
        usd,
        texture: None,
        joints: p.asset.joints.len(),
        vertices: p.asset.mesh.as_ref().map_or(0, |m| m.positions.len()),
        triangles: p.asset.mesh.as_ref().map_or(0, |m| m.indices.len() / 3),
        splats,
        clips: p.asset.clips.len(),
        frames_compared: p.frames_compared,
        key_tolerance: p.tolerance,
        keys_before: rep.keys_before,
        keys_after: rep.keys_after,
        keys_removed: rep.removed(),
        channels_dropped: rep.channels_dropped,
        key_error_max: rep.max_error,
        diagonal: p.diagonal,
        rmse_percent_diagonal: p.percent(p.error.rmse),
        max_error_percent_diagonal: p.percent(p.error.max),
        detail: p.detail.as_ref().map(|d| DetailSummary {
            targets: d.targets,
            energy_kept: d.energy_kept,
            singular_values: d.singular_values.clone(),
            rmse_percent_diagonal_without: pct(d.without.rmse, d.diagonal),
            rmse_percent_diagonal_with: pct(d.with.rmse, d.diagonal),
            max_error_percent_diagonal_without: pct(d.without.max, d.diagonal),
            max_error_percent_diagonal_with: pct(d.with.max, d.diagonal),
        }),
        notes: input.notes.clone(),
        preview: targets
            .preview
            .as_ref()
            .filter(|_| targets.glb.is_some())
            .map(|p| p.display().to_string()),
    }
}
