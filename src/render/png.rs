//! Saving rendered images as 8-bit PNG.

use crate::io::{write_atomic, IoError};
use std::path::Path;

/// Writes an RGB image (values clamped to [0, 1]) as PNG; with `alpha`, as RGBA.
pub fn save_png(
    path: &Path,
    width: u32,
    height: u32,
    rgb: &[[f32; 3]],
    alpha: Option<&[f32]>,
) -> Result<(), IoError> {
    let n = width as usize * height as usize;
    if rgb.len() != n || alpha.is_some_and(|a| a.len() != n) {
        return Err(IoError::format(
            path,
            "image",
            format!("{width}x{height} image given {} pixels", rgb.len()),
        ));
    }
    let q = |v: f32| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
    let (bytes, color) = match alpha {
        None => (
            rgb.iter().flat_map(|p| p.map(q)).collect::<Vec<u8>>(),
            image::ExtendedColorType::Rgb8,
        ),
        Some(a) => (
            rgb.iter()
                .zip(a)
                .flat_map(|(p, &a)| [q(p[0]), q(p[1]), q(p[2]), q(a)])
                .collect(),
            image::ExtendedColorType::Rgba8,
        ),
    };
    let mut png = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut png),
        &bytes,
        width,
        height,
        color,
    )
    .map_err(|e| IoError::format(path, "png", e.to_string()))?;
    write_atomic(path, &png)
}
