//! Skinned, animated glTF 2.0 (.gltf with embedded or external buffers, .glb) into the
//! standard skinned asset, and sampling of one clip into a ground-truth sequence.
//!
//! Joint trees are rooted at the skin's root joint; static transforms of non-joint
//! ancestors are folded into the root joint. Vertex weights that do not sum to 1
//! (CesiumMan has 210) are renormalised, as three.js and Blender do on import.
//! STEP and CUBICSPLINE channels are resampled to LINEAR keys.
//!
//! This file reads the file and its buffers; `reader` turns the document into the asset,
//! `sample` samples a clip into frames and ground truth, `indices` checks the JSON's indices,
//! `splats` brings `KHR_gaussian_splatting` primitives into the asset's bind pose.

mod indices;
mod reader;
mod sample;
mod splats;
#[cfg(test)]
mod tests;

pub use sample::{frame_count, pick_clip, sample_times, to_ground_truth, MAX_SAMPLED_FRAMES};

use super::IoError;
use base64::Engine;
use reader::Reader;
use riggs_exporters::SkinnedAsset;
use std::path::Path;

/// Largest accepted file, so a bogus path cannot exhaust memory.
const MAX_BYTES: u64 = 2 << 30;

/// A skinned glTF asset as read, with notes on what the reader had to repair.
#[derive(Clone, Debug)]
pub struct GltfAsset {
    /// The asset in the standard form.
    pub asset: SkinnedAsset,
    /// Human-readable notes (renormalised weights, resampled channels, ignored parts).
    pub notes: Vec<String>,
}

/// Reads the first skin of a glTF/GLB file, every mesh it deforms (merged), and every clip.
pub fn read(path: &Path) -> Result<GltfAsset, IoError> {
    let meta = std::fs::metadata(path).map_err(|e| IoError::os(path, e))?;
    if meta.len() > MAX_BYTES {
        return Err(IoError::format(
            path,
            "file",
            format!(
                "{} bytes is larger than the {MAX_BYTES} accepted",
                meta.len()
            ),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| IoError::os(path, e))?;
    let gltf = parse_document(path, &bytes)?;
    let buffers = load_buffers(path, &gltf)?;
    Reader {
        path,
        doc: &gltf.document,
        buffers: &buffers,
        notes: Vec::new(),
    }
    .read()
}

/// Parses and validates the document. `KHR_gaussian_splatting:*` attributes are not
/// glTF semantics the validating parser knows, so they are renamed to the `_`-prefixed
/// custom form first (the `splats` reader looks them up by that name).
fn parse_document(path: &Path, bytes: &[u8]) -> Result<gltf::Gltf, IoError> {
    let doc_err = |e: String| IoError::format(path, "document", e);
    let (json, blob) = if bytes.starts_with(b"glTF") {
        // The gltf crate subtracts the header's size from its length field unchecked.
        let length = bytes
            .get(8..12)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        match length {
            None => {
                return Err(IoError::format(
                    path,
                    "GLB header",
                    format!("{} bytes, shorter than the 12-byte header", bytes.len()),
                ))
            }
            Some(n) if n < 12 => {
                return Err(IoError::format(
                    path,
                    "GLB header",
                    format!("total length {n} is shorter than the 12-byte header"),
                ))
            }
            _ => {}
        }
        let glb = gltf::binary::Glb::from_slice(bytes).map_err(|e| doc_err(e.to_string()))?;
        (glb.json.into_owned(), glb.bin.map(|b| b.into_owned()))
    } else {
        (bytes.to_vec(), None)
    };
    let mut value: serde_json::Value = serde_json::from_slice(&json).map_err(|e| {
        IoError::format(
            path,
            format!("document, JSON line {} column {}", e.line(), e.column()),
            e.to_string(),
        )
    })?;
    if let Some(meshes) = value.get_mut("meshes").and_then(|m| m.as_array_mut()) {
        for prim in meshes
            .iter_mut()
            .filter_map(|m| m.get_mut("primitives")?.as_array_mut())
            .flatten()
        {
            if let Some(attrs) = prim.get_mut("attributes").and_then(|a| a.as_object_mut()) {
                let splat: Vec<String> = attrs
                    .keys()
                    .filter(|k| k.starts_with("KHR_gaussian_splatting:"))
                    .cloned()
                    .collect();
                for k in splat {
                    if let Some(v) = attrs.remove(&k) {
                        attrs.insert(format!("_{k}"), v);
                    }
                }
            }
        }
    }
    indices::check(&value).map_err(|(place, problem)| IoError::format(path, place, problem))?;
    let root: gltf::json::Root =
        serde_json::from_value(value).map_err(|e| doc_err(e.to_string()))?;
    let document = gltf::Document::from_json(root).map_err(|e| doc_err(e.to_string()))?;
    Ok(gltf::Gltf { document, blob })
}

fn load_buffers(path: &Path, gltf: &gltf::Gltf) -> Result<Vec<Vec<u8>>, IoError> {
    let mut out = Vec::new();
    for b in gltf.document.buffers() {
        let place = format!("buffers[{}]", b.index());
        let data = match b.source() {
            gltf::buffer::Source::Bin => gltf.blob.clone().ok_or_else(|| {
                IoError::format(path, &place, "refers to a GLB binary chunk that is missing")
            })?,
            gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
                let (_, b64) = uri
                    .split_once(";base64,")
                    .ok_or_else(|| IoError::format(path, &place, "data URI is not base64"))?;
                base64::engine::general_purpose::STANDARD
                    .decode(b64)
                    .map_err(|e| IoError::format(path, &place, format!("bad base64: {e}")))?
            }
            gltf::buffer::Source::Uri(uri) => {
                if uri.contains("..") || uri.starts_with('/') || uri.contains(':') {
                    return Err(IoError::format(
                        path,
                        &place,
                        format!("buffer uri {uri:?} leaves the asset's folder"),
                    ));
                }
                let p = path.parent().unwrap_or(Path::new(".")).join(uri);
                std::fs::read(&p).map_err(|e| IoError::os(p, e))?
            }
        };
        if data.len() < b.length() {
            return Err(IoError::format(
                path,
                &place,
                format!("holds {} bytes but declares {}", data.len(), b.length()),
            ));
        }
        out.push(data);
    }
    Ok(out)
}
