//! Synthetic articulated scenes with ground truth: a zoo of parametric creatures (capsules
//! and ellipsoids on known skeletons, known weights, known motion), a CPU triangle
//! rasterizer independent of the Gaussian renderer, and a D-NeRF-format dataset writer
//! that puts the ground truth beside the images.

pub mod creature;
pub mod dataset;
pub mod mesh;
pub mod raster;
pub mod zoo;

pub use creature::{Creature, Pose};
pub use dataset::{write, Background, CameraPath, DatasetOptions, Summary};
pub use zoo::{build, DEFAULT_BVH, ZOO};

use std::path::PathBuf;

/// Why a synthetic scene could not be made.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// The creature name is not in the zoo.
    #[error("unknown creature {0:?}; the zoo has: {1}")]
    UnknownCreature(String, String),
    /// The walker's BVH clip is missing.
    #[error(
        "the walker needs a BVH clip, and {0} does not exist (pass --bvh PATH to another BVH file)"
    )]
    MissingBvh(PathBuf),
    /// An option is out of range.
    #[error("{0}")]
    Option(String),
    /// Reading or writing a file failed.
    #[error(transparent)]
    Io(#[from] crate::io::IoError),
    /// A built value broke a scene invariant.
    #[error("{0}")]
    Scene(#[from] crate::scene::SceneError),
}
