//! riggs: a video of an articulated object in, a rigged, animated 3D asset out.
//!
//! The modules read as the pipeline: `io` (inputs) -> `recon` (reconstruction) ->
//! `rig` (skeleton, weights, poses) -> `asset` (the standard skinned asset) ->
//! the `riggs_exporters` crate (GLB, USD). `synth` makes ground truth, `render`
//! draws Gaussians, `viz` writes pictures.

pub mod asset;
pub mod io;
pub mod memory;
pub mod pipeline;
pub mod progress;
pub mod recon;
pub mod render;
pub mod rig;
pub mod scene;
pub mod synth;
