//! The standard skinned asset (skeleton, inverse binds, weights, proxy mesh, splats,
//! clips) and the writers that turn it into glTF 2.0 (GLB) and USD.
//!
//! Every writer runs [`check::check`] first and returns bytes only for a valid asset, so
//! a caller that writes those bytes atomically never leaves a broken file behind.

pub mod asset;
pub mod check;
pub mod glb;
pub mod reduce;
pub mod usd;
pub mod weights;

#[cfg(test)]
mod testutil;

pub use asset::{
    Channel, ChannelValues, Clip, Influences, Joint, Material, MorphWeights, ProxyMesh,
    SkinnedAsset, Splats, Trs,
};
pub use check::{check, CheckError};
pub use glb::write_glb;
pub use usd::write_usda;
pub use weights::WeightFormat;

/// How splats are laid out in the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SplatLayout {
    /// Grouped by dominant joint, each group parented under its joint's node (plays in
    /// every viewer that animates nodes).
    #[default]
    Rigid,
    /// One splat primitive with JOINTS_0/WEIGHTS_0 on the skinned node.
    Skinned,
    /// Splats are not written.
    None,
}

/// The up axis of the asset's data. glTF is always Y-up, so Z-up data gets a root
/// rotation there; USD records the axis in `upAxis` instead.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum UpAxis {
    /// +Y up (glTF's own convention).
    #[default]
    Y,
    /// +Z up.
    Z,
}

/// Options shared by the writers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExportOptions {
    /// Splat layout.
    pub splats: SplatLayout,
    /// Up axis of the data.
    pub up: UpAxis,
    /// Metres per scene unit (glTF: a root scale; USD: `metersPerUnit`).
    pub scale: f32,
    /// Influences kept per element (sets of 4 in glTF).
    pub max_influences: usize,
    /// Storage of glTF weights.
    pub weight_format: WeightFormat,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            splats: SplatLayout::Rigid,
            up: UpAxis::Y,
            scale: 1.0,
            max_influences: 4,
            weight_format: WeightFormat::Float,
        }
    }
}

/// The asset exactly as a reader of the written file sees it: top-k, renormalised,
/// quantised weights; rigid splats bound to their dominant joint only; consecutive
/// quaternions in one hemisphere; splats dropped for `SplatLayout::None`.
pub fn as_written(asset: &SkinnedAsset, opts: &ExportOptions) -> SkinnedAsset {
    let mut a = asset.clone();
    if let Some(m) = &mut a.mesh {
        m.influences = weights::prepare(&m.influences, opts.max_influences, opts.weight_format);
    }
    match opts.splats {
        SplatLayout::None => a.splats = None,
        SplatLayout::Skinned => {
            if let Some(s) = &mut a.splats {
                s.influences =
                    weights::prepare(&s.influences, opts.max_influences, opts.weight_format);
            }
        }
        SplatLayout::Rigid => {
            if let Some(s) = &mut a.splats {
                let dom = glb::dominant_joints(&s.influences);
                s.influences = Influences {
                    k: 1,
                    joints: dom,
                    weights: vec![1.0; s.positions.len()],
                };
            }
        }
    }
    for clip in &mut a.clips {
        for c in &mut clip.channels {
            if let ChannelValues::Rotation(v) = &mut c.values {
                glb::hemisphere(v);
            }
        }
    }
    a
}
