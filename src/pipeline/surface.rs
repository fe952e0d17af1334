//! Stage 5: the textured surface of a Gaussian rig, carved from the training silhouettes
//! through the rig and coloured from its Gaussians, sized to the object on screen.

use super::dataset::Loaded;
use super::PipelineError;
use crate::asset::atlas;
use crate::asset::carve::{carve, part_count, CarveOptions, Silhouette};
use crate::asset::proxy::{self, Proxy, ProxyOptions};
use crate::asset::texture::{bake, texture_size_for, triangle_budget_for};
use crate::progress::{Event, Progress};
use crate::rig::{Rig, Surface};
use crate::scene::SparseWeights;
use serde::Serialize;

/// How the surface is made (None: follow the object's size on screen).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SurfaceConfig {
    /// Texture side in texels.
    pub texture_size: Option<u32>,
    /// Most triangles.
    pub budget: Option<usize>,
    /// Use the opacity field's iso-surface instead of the silhouettes.
    pub density_only: bool,
}

/// What the surface stage made.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SurfaceReport {
    /// "silhouettes" or "density" (the iso-surface of the Gaussians' opacity).
    pub method: &'static str,
    /// Vertices after the atlas split them at chart seams.
    pub vertices: usize,
    /// Triangles.
    pub triangles: usize,
    /// Connected parts.
    pub parts: usize,
    /// Texture side in texels.
    pub texture_size: u32,
    /// UV charts.
    pub charts: usize,
    /// Share of the texture covered by charts.
    pub texture_coverage: f32,
    /// Median silhouette area of the training views, pixels (what sizes follow).
    pub silhouette_px: f64,
    /// Grid spacing the surface was extracted at.
    pub voxel: f32,
}

/// Builds the textured surface of `rig` (its Gaussians at rest) from `data`'s training views.
pub fn surface(
    rig: &Rig,
    data: &Loaded,
    cfg: &SurfaceConfig,
    progress: Progress,
) -> Result<(Surface, SurfaceReport), PipelineError> {
    const STEP: &str = "surface";
    progress(Event::Start {
        step: STEP,
        total: 0,
    });
    let g = rig.gaussians.as_ref().ok_or_else(|| {
        PipelineError::Setting("the rig has no Gaussians to build a surface from".into())
    })?;
    let mut areas: Vec<f64> = data
        .train
        .iter()
        .map(|v| v.alpha.iter().filter(|a| **a > 0.5).count() as f64)
        .collect();
    areas.sort_by(f64::total_cmp);
    let silhouette_px = areas.get(areas.len() / 2).copied().unwrap_or(0.0);
    let size = cfg.texture_size.unwrap_or(texture_size_for(silhouette_px));
    let budget = cfg.budget.unwrap_or(triangle_budget_for(silhouette_px));
    let times = &rig.animation.times;
    let frame_of = |t: f32| -> usize {
        let s = (t as f64 * data.duration.seconds) as f32;
        (0..times.len())
            .min_by(|&a, &b| (times[a] - s).abs().total_cmp(&(times[b] - s).abs()))
            .unwrap_or(0)
    };
    let views: Vec<Silhouette> = data
        .train
        .iter()
        .map(|v| Silhouette {
            camera: &v.camera,
            alpha: &v.alpha,
            frame: frame_of(v.time),
        })
        .collect();
    let carved = if cfg.density_only {
        None
    } else {
        let opt = CarveOptions {
            budget,
            ..CarveOptions::default()
        };
        match carve(rig, &views, &opt) {
            Ok(p) => Some(p),
            Err(e) => {
                progress(Event::Note(format!(
                    "the silhouettes gave no surface ({e}): using the Gaussians' density"
                )));
                None
            }
        }
    };
    let (method, p): (&'static str, Proxy) = match carved {
        Some(p) => ("silhouettes", p),
        None => (
            "density",
            proxy::build(
                g,
                &rig.weights,
                &ProxyOptions {
                    budget,
                    ..ProxyOptions::default()
                },
            )?,
        ),
    };
    let parts = part_count(p.positions.len(), &p.faces);
    let a = atlas::build(&p.positions, &p.faces, size);
    let baked = bake(g, &p.positions, &p.faces, &a, 0.5 * p.voxel);
    let encode = |rgba: Vec<u8>| -> Result<Vec<u8>, PipelineError> {
        let mut png = Vec::new();
        image::RgbaImage::from_raw(size, size, rgba)
            .ok_or_else(|| PipelineError::Setting("texture buffer size mismatch".into()))?
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| PipelineError::Setting(format!("cannot encode the texture: {e}")))?;
        Ok(png)
    };
    let coverage = baked.coverage;
    let k = p.weights.k;
    let mut weights = SparseWeights {
        k,
        joints: Vec::with_capacity(a.source.len() * k),
        weights: Vec::with_capacity(a.source.len() * k),
    };
    for &s in &a.source {
        let r = s as usize * k..(s as usize + 1) * k;
        weights
            .joints
            .extend_from_slice(&p.weights.joints[r.clone()]);
        weights.weights.extend_from_slice(&p.weights.weights[r]);
    }
    let sf = Surface {
        positions: a.source.iter().map(|&s| p.positions[s as usize]).collect(),
        faces: a.faces.clone(),
        weights,
        uvs: a.uvs.clone(),
        colors: a
            .source
            .iter()
            .map(|&s| baked.vertex_linear[s as usize])
            .collect(),
        texture_png: encode(baked.rgba)?,
        texture_over_colors_png: encode(baked.rgba_over_vertex)?,
    };
    let report = SurfaceReport {
        method,
        vertices: sf.positions.len(),
        triangles: sf.faces.len(),
        parts,
        texture_size: size,
        charts: a.charts,
        texture_coverage: coverage,
        silhouette_px,
        voxel: p.voxel,
    };
    progress(Event::Finish { step: STEP });
    Ok((sf, report))
}
