//! Training views: a D-NeRF split loaded, checked, optionally downscaled, composited on the
//! background, with its silhouette and 2D skeleton.

use super::silhouette::{Mask, Skeleton2d};
use crate::io::dnerf::{self, Dataset, Frame, RgbaImage};
use crate::io::IoError;
use crate::scene::Camera;
use rayon::prelude::*;
use std::path::PathBuf;

/// Why a dataset cannot be trained on; each names the file or frame.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// Reading a file failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// A frame breaks a rule that training needs.
    #[error("{path}: {problem}")]
    Frame {
        /// The frame's image file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A split is missing or empty.
    #[error("dataset {root}: {problem}")]
    Split {
        /// The dataset folder.
        root: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

/// One prepared view.
#[derive(Clone, Debug)]
pub struct View {
    /// Normalised time.
    pub time: f32,
    /// The camera (intrinsics scaled with the image).
    pub camera: Camera,
    /// Colour composited on the background.
    pub rgb: Vec<[f32; 3]>,
    /// Coverage.
    pub alpha: Vec<f32>,
    /// The 2D skeleton of the silhouette (alpha > 0.5); None for an empty silhouette.
    pub skeleton: Option<Skeleton2d>,
}

impl View {
    /// The silhouette (alpha > 0.5).
    pub fn mask(&self) -> Mask {
        Mask {
            width: self.camera.width as usize,
            height: self.camera.height as usize,
            data: self.alpha.iter().map(|a| *a > 0.5).collect(),
        }
    }
}

/// Checks what the reader cannot: times in [0, 1] and non-decreasing, finite invertible
/// cameras, images that match their camera.
fn check_frames(frames: &[Frame]) -> Result<(), DataError> {
    let bad = |f: &Frame, problem: String| DataError::Frame {
        path: f.image.clone(),
        problem,
    };
    for (i, f) in frames.iter().enumerate() {
        if !(0.0..=1.0).contains(&f.time) {
            return Err(bad(f, format!("time {} is outside [0, 1]", f.time)));
        }
        if i > 0 && f.time < frames[i - 1].time {
            return Err(bad(
                f,
                format!(
                    "time {} comes after time {}: frames must be sorted by time",
                    f.time,
                    frames[i - 1].time
                ),
            ));
        }
        let m = f.camera.cam_to_world.as_dmat4();
        let det = m.determinant();
        if !m.is_finite() || !det.is_finite() || det.abs() < 1e-12 {
            return Err(bad(
                f,
                "camera matrix has NaN/infinite values or is singular".into(),
            ));
        }
        let c = &f.camera;
        let usable =
            [c.fx, c.fy, c.cx, c.cy].iter().all(|v| v.is_finite()) && c.fx > 0.0 && c.fy > 0.0;
        if !usable {
            return Err(bad(
                f,
                format!("camera intrinsics are not usable: fx {} fy {}", c.fx, c.fy),
            ));
        }
    }
    Ok(())
}

/// Box-filters an image by an integer factor (alpha-weighted colour).
fn downscale(img: &RgbaImage, f: u32) -> RgbaImage {
    if f <= 1 {
        return img.clone();
    }
    let (w, h) = (img.width / f, img.height / f);
    let mut pixels = vec![[0.0f32; 4]; (w * h) as usize];
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 4];
            for dy in 0..f {
                for dx in 0..f {
                    let p = img.pixels[((y * f + dy) * img.width + x * f + dx) as usize];
                    for c in 0..3 {
                        acc[c] += p[c] * p[3];
                    }
                    acc[3] += p[3];
                }
            }
            let n = (f * f) as f32;
            let a = acc[3] / n;
            let rgb = if acc[3] > 0.0 {
                [acc[0] / acc[3], acc[1] / acc[3], acc[2] / acc[3]]
            } else {
                [0.0; 3]
            };
            pixels[(y * w + x) as usize] = [rgb[0], rgb[1], rgb[2], a];
        }
    }
    RgbaImage {
        width: w,
        height: h,
        pixels,
    }
}

/// The camera of an image downscaled by `f`.
pub fn scale_camera(c: &Camera, f: u32) -> Camera {
    let s = 1.0 / f as f32;
    Camera {
        width: c.width / f,
        height: c.height / f,
        fx: c.fx * s,
        fy: c.fy * s,
        cx: c.cx * s,
        cy: c.cy * s,
        cam_to_world: c.cam_to_world,
    }
}

/// The downscale factor that brings `side` to at most `max_side` (1 when it already fits).
pub fn factor_for(side: u32, max_side: u32) -> u32 {
    if max_side == 0 {
        1
    } else {
        side.div_ceil(max_side).max(1)
    }
}

/// Loads and prepares the frames of one split; `thin` also computes the 2D skeletons.
pub fn load_views(
    ds: &Dataset,
    split: &str,
    factor: u32,
    background: [f32; 3],
    thin: bool,
) -> Result<Vec<View>, DataError> {
    let frames = ds.split(split);
    if frames.is_empty() {
        return Err(DataError::Split {
            root: ds.root.clone(),
            problem: format!("split \"{split}\" has no frames"),
        });
    }
    check_frames(frames)?;
    frames
        .par_iter()
        .map(|f| {
            let img = dnerf::load_frame(f)?;
            if img.width != f.camera.width || img.height != f.camera.height {
                return Err(DataError::Frame {
                    path: f.image.clone(),
                    problem: format!(
                        "image is {}x{} but the dataset's frames are {}x{}",
                        img.width, img.height, f.camera.width, f.camera.height
                    ),
                });
            }
            let img = downscale(&img, factor);
            Ok(view_from_image(
                &img,
                f.time,
                scale_camera(&f.camera, factor),
                background,
                thin,
            ))
        })
        .collect()
}

/// A view from an RGBA image already at the camera's size.
pub fn view_from_image(
    img: &RgbaImage,
    time: f32,
    camera: Camera,
    background: [f32; 3],
    thin: bool,
) -> View {
    let rgb = img
        .pixels
        .iter()
        .map(|p| std::array::from_fn(|c| p[c] * p[3] + background[c] * (1.0 - p[3])))
        .collect();
    let alpha: Vec<f32> = img.pixels.iter().map(|p| p[3]).collect();
    let mut v = View {
        time,
        camera,
        rgb,
        alpha,
        skeleton: None,
    };
    if thin {
        v.skeleton = Skeleton2d::from_silhouette(&v.mask());
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(time: f32, m: glam::Mat4) -> Frame {
        Frame {
            image: PathBuf::from(format!("r_{time}.png")),
            time,
            camera: Camera::from_fov_x(8, 8, 0.7, m),
            mask: crate::io::masks::Mask::Alpha,
            lens: None,
        }
    }

    #[test]
    fn bad_frames_are_named_errors() {
        let ok = glam::Mat4::from_translation(glam::Vec3::Z * 3.0);
        assert!(check_frames(&[frame(0.0, ok), frame(0.5, ok)]).is_ok());
        let e = check_frames(&[frame(0.0, ok), frame(1.5, ok)]).unwrap_err();
        assert!(
            e.to_string().contains("outside [0, 1]") && e.to_string().contains("r_1.5"),
            "{e}"
        );
        let e = check_frames(&[frame(0.6, ok), frame(0.2, ok)]).unwrap_err();
        assert!(e.to_string().contains("sorted"), "{e}");
        let mut nan = ok;
        nan.x_axis.x = f32::NAN;
        let e = check_frames(&[frame(0.0, nan)]).unwrap_err();
        assert!(e.to_string().contains("NaN"), "{e}");
        let e = check_frames(&[frame(0.0, glam::Mat4::ZERO)]).unwrap_err();
        assert!(e.to_string().contains("singular"), "{e}");
    }

    #[test]
    fn downscale_averages_and_scales_the_camera() {
        let img = RgbaImage {
            width: 4,
            height: 2,
            pixels: vec![
                [1.0, 0.0, 0.0, 1.0],
                [0.0, 0.0, 1.0, 1.0],
                [0.0, 0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0, 1.0],
                [0.0, 0.0, 1.0, 1.0],
                [0.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 1.0],
            ],
        };
        let d = downscale(&img, 2);
        assert_eq!((d.width, d.height), (2, 1));
        assert_eq!(d.pixels[0], [0.5, 0.0, 0.5, 1.0]);
        assert_eq!(d.pixels[1], [0.0, 1.0, 0.0, 0.25]);
        let c = scale_camera(&Camera::from_fov_x(400, 400, 0.7, glam::Mat4::IDENTITY), 2);
        assert_eq!((c.width, c.cx), (200, 100.0));
        assert_eq!(factor_for(400, 200), 2);
        assert_eq!(factor_for(400, 0), 1);
        assert_eq!(factor_for(100, 200), 1);
    }

    #[test]
    fn view_composites_on_the_background() {
        let img = RgbaImage {
            width: 1,
            height: 1,
            pixels: vec![[0.2, 0.4, 0.6, 0.5]],
        };
        let v = view_from_image(
            &img,
            0.0,
            Camera::from_fov_x(1, 1, 0.7, glam::Mat4::IDENTITY),
            [1.0; 3],
            true,
        );
        assert!((v.rgb[0][0] - 0.6).abs() < 1e-6);
        assert!(
            v.skeleton.is_none(),
            "alpha 0.5 is not inside the silhouette"
        );
    }
}
