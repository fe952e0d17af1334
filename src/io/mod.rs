//! Readers: each turns one input format into scene types or a typed error that names
//! the file, the place and the problem. Writers write atomically (temp file + rename).

pub mod atomic;
pub mod bvh;
pub mod colmap;
pub mod dnerf;
pub mod gaussian_ply;
pub mod gltf;
pub mod ground_truth;
pub mod lens;
pub mod masks;
pub mod mesh_seq;
pub mod motion;
pub mod nerfstudio;
pub mod placement;
pub mod ply;

pub use atomic::write_atomic;
pub use motion::{load_motion, LoadOptions, Motion};

use std::path::{Path, PathBuf};

/// The file's extension in lower case ("glb" for `A.GLB`), which picks its reader.
pub fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
}

/// Any failure to read or write an input or output file.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// The file could not be opened, read or written.
    #[error("{path}: {error}")]
    Os {
        /// The file.
        path: PathBuf,
        /// The OS error: shown in the message, not chained as a source, so that
        /// `{:#}` does not print it twice.
        error: std::io::Error,
    },
    /// The file was read but its contents are wrong; `place` says where.
    #[error("{path}: {place}: {problem}")]
    Format {
        /// The file.
        path: PathBuf,
        /// Where in the file (a line, a key, a byte offset, a frame).
        place: String,
        /// What is wrong.
        problem: String,
    },
}

impl IoError {
    /// A format error at a place in a file.
    pub fn format(
        path: impl Into<PathBuf>,
        place: impl Into<String>,
        problem: impl Into<String>,
    ) -> Self {
        IoError::Format {
            path: path.into(),
            place: place.into(),
            problem: problem.into(),
        }
    }
    /// An OS error on a file.
    pub fn os(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        IoError::Os {
            path: path.into(),
            error: source,
        }
    }
}
