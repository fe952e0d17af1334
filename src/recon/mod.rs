//! Stage 1 of RigGS: dynamic 3D Gaussians driven by sparse control nodes whose motion comes
//! from a small MLP, initialised from a visual hull and pulled onto the curve skeleton by
//! a 2D projection loss against thinned silhouettes.

pub(crate) mod adam;
pub mod checkpoint;
pub mod curve;
pub mod data;
pub mod driver;
pub mod finetune;
pub mod hull;
pub mod joints_gt;
pub mod mlp;
pub mod model;
pub mod nodes;
pub mod photo;
pub mod project;
pub(crate) mod rng;
pub mod silhouette;
pub mod train;
