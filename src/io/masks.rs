//! Where a frame's object mask comes from, and the frame decoded with it as alpha. riggs
//! needs the object's silhouette in every frame; captures carry it as the frames' alpha
//! (D-NeRF, Blender renders), as a mask image per frame (nerfstudio's `mask_path`, a masks
//! folder beside the frames: white or any non-zero value is the object), or as a studio
//! backdrop of one colour (a chroma key).

use super::IoError;
use std::path::{Path, PathBuf};

/// A backdrop colour: pixels within `tolerance` of it (RGB distance, channels in [0, 1]) are
/// background; the mask ramps to the object over a second `tolerance`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChromaKey {
    /// The backdrop's colour.
    pub rgb: [f32; 3],
    /// Distance from `rgb` still counted as backdrop.
    pub tolerance: f32,
}

impl ChromaKey {
    /// Default tolerance of a named key.
    pub const TOLERANCE: f32 = 0.25;

    /// The same key with another tolerance (RGB distance in (0, 1]).
    pub fn with_tolerance(self, tolerance: f32) -> Result<ChromaKey, String> {
        if !(tolerance > 0.0 && tolerance <= 1.0) {
            return Err(format!(
                "--key-tolerance {tolerance} must be an RGB distance in (0, 1]"
            ));
        }
        Ok(ChromaKey { tolerance, ..self })
    }

    /// `green`, `blue` or `R,G,B` (0..1 or 0..255).
    pub fn parse(s: &str) -> Result<ChromaKey, String> {
        let rgb = match s.trim().to_ascii_lowercase().as_str() {
            "green" => [0.0, 1.0, 0.0],
            "blue" => [0.0, 0.0, 1.0],
            other => {
                let v: Vec<f32> = other
                    .split(',')
                    .map(|t| t.trim().parse::<f32>().map_err(|e| format!("{t:?}: {e}")))
                    .collect::<Result<_, _>>()?;
                let scale = if v.iter().any(|&c| c > 1.0) {
                    255.0
                } else {
                    1.0
                };
                match v[..] {
                    [r, g, b] if v.iter().all(|c| (0.0..=255.0).contains(c)) => {
                        [r / scale, g / scale, b / scale]
                    }
                    _ => return Err(format!("{s:?}: want green, blue or R,G,B")),
                }
            }
        };
        Ok(ChromaKey {
            rgb,
            tolerance: Self::TOLERANCE,
        })
    }

    /// The object's coverage of a pixel of this colour.
    fn alpha(&self, c: [f32; 3]) -> f32 {
        let d = (0..3)
            .map(|i| (c[i] - self.rgb[i]).powi(2))
            .sum::<f32>()
            .sqrt();
        ((d - self.tolerance) / self.tolerance.max(1e-6)).clamp(0.0, 1.0)
    }
}

/// How the masks of a dataset are found, beyond what its own files say.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MaskOptions {
    /// A folder of masks with the frames' file names (default: `masks/` in the dataset, when
    /// it exists).
    pub dir: Option<PathBuf>,
    /// A chroma key for frames without alpha or mask.
    pub key: Option<ChromaKey>,
    /// The masks mark what to ignore (nerfstudio's meaning: black = object), not the object.
    pub invert: bool,
}

/// One frame's mask.
#[derive(Clone, Debug, PartialEq)]
pub enum Mask {
    /// The frame's own alpha channel.
    Alpha,
    /// A mask image; `invert` when it marks what to ignore.
    File {
        /// The mask image.
        path: PathBuf,
        /// Black is the object.
        invert: bool,
    },
    /// A chroma key on the frame's colours.
    Key(ChromaKey),
}

impl Mask {
    /// A short description for `riggs info`.
    pub fn describe(&self) -> &'static str {
        match self {
            Mask::Alpha => "the frames' alpha",
            Mask::File { invert: false, .. } => "mask files (white = object)",
            Mask::File { invert: true, .. } => "mask files, inverted (black = object)",
            Mask::Key(_) => "chroma key",
        }
    }
}

/// The mask of the frame `image` (listed at `place` of `listing`): its own `mask_path` if
/// it has one, else a file of the same name in the masks folder, else its alpha, else the
/// chroma key; a frame with none of them is an error saying which to supply.
pub fn mask_for(
    image: &Path,
    own: Option<PathBuf>,
    dataset: &Path,
    o: &MaskOptions,
    listing: &Path,
    place: &str,
) -> Result<Mask, IoError> {
    let file = |path: PathBuf| Mask::File {
        path,
        invert: o.invert,
    };
    if let Some(p) = own {
        return if p.is_file() {
            Ok(file(p))
        } else {
            Err(IoError::format(
                listing,
                place,
                format!("mask {} does not exist", p.display()),
            ))
        };
    }
    let dir = o
        .dir
        .clone()
        .or_else(|| Some(dataset.join("masks")).filter(|d| d.is_dir()));
    if let Some(dir) = &dir {
        let name = image.file_name().unwrap_or_default();
        let stem = image.file_stem().unwrap_or_default();
        let mut png = stem.to_os_string();
        png.push(".png");
        for cand in [dir.join(name), dir.join(&png)] {
            if cand.is_file() {
                return Ok(file(cand));
            }
        }
        if o.dir.is_some() {
            return Err(IoError::format(
                listing,
                place,
                format!(
                    "no mask for {} in {} (looked for {} and {})",
                    image.display(),
                    dir.display(),
                    name.to_string_lossy(),
                    png.to_string_lossy()
                ),
            ));
        }
    }
    if has_alpha(image)? {
        return Ok(Mask::Alpha);
    }
    if let Some(k) = o.key {
        return Ok(Mask::Key(k));
    }
    Err(IoError::format(
        image,
        "mask",
        "the frame has no alpha channel and no mask: give RGBA frames, a masks/ folder with the frames' file names (or --masks DIR), or --key green|blue|R,G,B for a studio backdrop",
    ))
}

/// Whether an image file's colour type has alpha (read from its header only).
fn has_alpha(path: &Path) -> Result<bool, IoError> {
    let reader = image::ImageReader::open(path)
        .map_err(|e| IoError::os(path, e))?
        .with_guessed_format()
        .map_err(|e| IoError::os(path, e))?;
    let decoder = reader
        .into_decoder()
        .map_err(|e| IoError::format(path, "header", e.to_string()))?;
    Ok(image::ImageDecoder::color_type(&decoder).has_alpha())
}

/// Decodes an image to straight RGBA in [0, 1], and whether the file had alpha.
pub fn decode_checked(path: &Path) -> Result<(image::Rgba32FImage, bool), IoError> {
    let mut reader = image::ImageReader::open(path).map_err(|e| IoError::os(path, e))?;
    reader.limits(image::Limits::default());
    let img = reader
        .with_guessed_format()
        .map_err(|e| IoError::os(path, e))?
        .decode()
        .map_err(|e| IoError::format(path, "pixels", e.to_string()))?;
    let alpha = img.color().has_alpha();
    Ok((img.to_rgba32f(), alpha))
}

/// Writes the mask into the alpha of `rgba` (same size as the frame it belongs to).
pub fn apply(rgba: &mut image::Rgba32FImage, frame: &Path, mask: &Mask) -> Result<(), IoError> {
    match mask {
        Mask::Alpha => {}
        Mask::Key(k) => {
            for p in rgba.pixels_mut() {
                p.0[3] = k.alpha([p.0[0], p.0[1], p.0[2]]);
            }
        }
        Mask::File { path, invert } => {
            let (m, _) = decode_checked(path)?;
            if m.dimensions() != rgba.dimensions() {
                return Err(IoError::format(
                    path,
                    "size",
                    format!(
                        "mask is {}x{} but its frame {} is {}x{}",
                        m.width(),
                        m.height(),
                        frame.display(),
                        rgba.width(),
                        rgba.height()
                    ),
                ));
            }
            // Label masks (every value small, as 0/1 in 8 bits) count any non-zero value as
            // the object; white-on-black masks keep their soft edges.
            let luma = |p: &image::Rgba<f32>| p.0[0].max(p.0[1]).max(p.0[2]);
            let labels = m.pixels().all(|p| luma(p) < 0.5);
            for (p, q) in rgba.pixels_mut().zip(m.pixels()) {
                let v = if labels {
                    f32::from(luma(q) > 0.0)
                } else {
                    luma(q)
                };
                p.0[3] = if *invert { 1.0 - v } else { v };
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_parse_and_ramp() {
        assert_eq!(ChromaKey::parse("green").unwrap().rgb, [0.0, 1.0, 0.0]);
        assert_eq!(ChromaKey::parse("0,0,255").unwrap().rgb, [0.0, 0.0, 1.0]);
        assert_eq!(ChromaKey::parse("0.5, 0.5, 0.5").unwrap().rgb, [0.5; 3]);
        for bad in ["red", "1,2", "1,2,300", "a,b,c"] {
            assert!(ChromaKey::parse(bad).is_err(), "{bad}");
        }
        let k = ChromaKey::parse("green").unwrap();
        assert_eq!(k.alpha([0.05, 0.95, 0.05]), 0.0);
        assert_eq!(k.alpha([0.9, 0.2, 0.1]), 1.0);
        let mid = k.alpha([0.0, 1.0 - 0.375, 0.0]);
        assert!((mid - 0.5).abs() < 1e-5, "{mid}");
    }
}
