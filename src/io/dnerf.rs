//! Datasets of posed frames: D-NeRF / NeRF-synthetic `transforms_{train,val,test}.json` with
//! `camera_angle_x` and frames of `file_path` (no extension), `time` in [0, 1] and a
//! camera-to-world `transform_matrix`, nerfstudio's single `transforms.json`
//! ([`super::nerfstudio`]) or a COLMAP sparse model beside `images/` ([`super::colmap`]). Every frame gets an object mask ([`super::masks`]) and, for real
//! lenses, the distortion [`load_frame`] removes.

use super::lens::Distortion;
use super::masks::{mask_for, Mask, MaskOptions};
use super::placement::{normalisation, Similarity};
use super::IoError;
use crate::scene::up::{UpChoice, WorldUp};
use crate::scene::Camera;
use serde_json::Value;
use std::path::{Component, Path, PathBuf};

/// The largest image side accepted, so a corrupt header cannot ask for gigabytes.
const MAX_SIDE: u32 = 16384;

/// One view: an image file, its normalised time and its camera.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The image file (resolved, inside the dataset folder).
    pub image: PathBuf,
    /// Normalised time in [0, 1].
    pub time: f32,
    /// The camera that saw it (a pinhole: `lens` is removed on load).
    pub camera: Camera,
    /// Where the object's mask comes from.
    pub mask: Mask,
    /// The lens distortion of the image file (None: a pinhole image).
    pub lens: Option<Distortion>,
}

/// A dataset: frames per split ("train", "val", "test"; nerfstudio data has "train" only).
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// The dataset folder.
    pub root: PathBuf,
    /// (split name, frames) in the order train, val, test, as present.
    pub splits: Vec<(String, Vec<Frame>)>,
    /// Image width shared by every frame.
    pub width: u32,
    /// Image height shared by every frame.
    pub height: u32,
    /// The file's world up and the rotation already applied to every camera: the cameras
    /// above are in riggs' world (+Y up).
    pub world: WorldUp,
    /// Seconds per unit of normalised time, when the files say (frames in order at a known
    /// frame rate).
    pub seconds_per_unit: Option<f64>,
    /// Which files it was read from.
    pub layout: Layout,
    /// Sparse points of the static scene, in riggs' world (a COLMAP model's; else none).
    pub points: Vec<[f32; 3]>,
    /// The similarity that moved the file's world to the object's (before the up turn):
    /// identity for D-NeRF, whose scenes already fit the presets.
    pub placement: Similarity,
    /// Metres per riggs unit when the file's unit is a metre (D-NeRF and capture apps' files:
    /// taken as metres); None when it is arbitrary (a COLMAP reconstruction).
    pub metres_per_unit: Option<f64>,
}

/// The files a dataset was read from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// `transforms_{train,val,test}.json`.
    DNerf,
    /// nerfstudio's `transforms.json`.
    Nerfstudio,
    /// A COLMAP sparse model beside `images/`.
    Colmap,
}

impl Layout {
    /// The name `riggs info` prints.
    pub fn name(self) -> &'static str {
        match self {
            Layout::DNerf => "dnerf",
            Layout::Nerfstudio => "nerfstudio",
            Layout::Colmap => "colmap",
        }
    }
}

impl Dataset {
    /// What one unit of the file's world is, as `riggs info` says it.
    pub fn units(&self) -> String {
        match self.metres_per_unit {
            None => "arbitrary units (a COLMAP reconstruction's scale): give `--scale` the metres per riggs unit to export at real size".into(),
            Some(_) if self.placement.is_identity() => "the file's own, exported as metres".into(),
            Some(m) => format!("metres (the capture's; the asset is exported at that size, {m:.4} m per riggs unit)"),
        }
    }
}

/// How a dataset is read beyond what its files say.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DatasetOptions {
    /// The world's up axis.
    pub up: UpChoice,
    /// Where masks come from when the frames have no alpha.
    pub masks: MaskOptions,
    /// Frame rate of a capture whose times are its frames' order (overrides the file's).
    pub fps: Option<f64>,
}

impl Dataset {
    /// The frames of one split (empty when absent).
    pub fn split(&self, name: &str) -> &[Frame] {
        self.splits
            .iter()
            .find(|(n, _)| n == name)
            .map_or(&[], |(_, f)| f.as_slice())
    }
}

/// An RGBA image with channels in [0, 1], row-major from the top-left.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbaImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// pixels[y * width + x] = (r, g, b, a), straight (not premultiplied) alpha.
    pub pixels: Vec<[f32; 4]>,
}

/// [`read_with`] with masks found as the dataset's files say and no frame rate given.
pub fn read(root: &Path, up: UpChoice) -> Result<Dataset, IoError> {
    read_with(
        root,
        &DatasetOptions {
            up,
            ..DatasetOptions::default()
        },
    )
}

/// Reads a dataset folder: D-NeRF split files when present, else nerfstudio `transforms.json`,
/// and turns its world upright: the up axis is `o.up`, or read off the cameras of every split
/// ([`WorldUp::from_cameras`]).
pub fn read_with(root: &Path, o: &DatasetOptions) -> Result<Dataset, IoError> {
    if let Some(f) = o.fps {
        if !(f.is_finite() && f > 0.0) {
            return Err(IoError::format(
                root,
                "--fps",
                format!("{f} is not a positive frame rate"),
            ));
        }
    }
    let up = o.up;
    if !root.is_dir() {
        return Err(IoError::format(
            root,
            "folder",
            "not a dataset folder (expected transforms_train.json, transforms.json or sparse/0/ inside)",
        ));
    }
    let mut raw = Vec::new();
    for name in ["train", "val", "test"] {
        let p = root.join(format!("transforms_{name}.json"));
        if p.exists() {
            raw.push((name.to_string(), read_split(root, &p, &o.masks)?));
        }
    }
    let mut seconds_per_unit = None;
    let mut layout = Layout::DNerf;
    let mut points = Vec::new();
    let (mut placement, mut metres_per_unit) = (Similarity::IDENTITY, Some(1.0));
    if raw.is_empty() {
        let p = root.join("transforms.json");
        let listing = if p.exists() {
            layout = Layout::Nerfstudio;
            super::nerfstudio::read(root, &p, &o.masks)?
        } else if let Some(model) = super::colmap::model_dir(root) {
            layout = Layout::Colmap;
            super::colmap::read(root, &model, &o.masks)?
        } else {
            return Err(IoError::format(
                root,
                "folder",
                "no transforms_train.json, transforms.json or COLMAP model (sparse/0/cameras.bin or .txt)",
            ));
        };
        if let (Some(n), Some(fps)) = (listing.ordered_frames, o.fps.or(listing.fps)) {
            seconds_per_unit = Some(n.saturating_sub(1).max(1) as f64 / fps);
        }
        // Reconstructed and app worlds have their own origin and scale: the object is moved
        // to the origin at the radius the presets were tuned on.
        let all: Vec<&(Frame, glam::DMat4)> =
            listing.splits.iter().flat_map(|(_, f)| f.iter()).collect();
        placement = normalisation(&all)?;
        metres_per_unit = (!listing.arbitrary_units).then_some(1.0 / placement.scale);
        raw = listing
            .splits
            .into_iter()
            .map(|(name, frames)| {
                let frames = frames
                    .into_iter()
                    .map(|(f, m)| (f, placement.camera(m)))
                    .collect();
                (name, frames)
            })
            .collect();
        points = listing
            .points
            .into_iter()
            .map(|p| placement.point(glam::DVec3::from(p)).to_array())
            .collect();
    }
    // Turned upright in f64 from the files' own digits, then rounded once: a world written
    // tilted reads back as the same cameras as the world written upright.
    let cams: Vec<glam::DMat4> = raw
        .iter()
        .flat_map(|(_, f)| f.iter().map(|(_, m)| *m))
        .collect();
    // A reconstruction's axes are arbitrary: its up is the cameras' own, never snapped.
    let world = WorldUp::choose(up, &cams, metres_per_unit.is_some());
    let splits: Vec<(String, Vec<Frame>)> = raw
        .into_iter()
        .map(|(name, frames)| {
            let frames = frames
                .into_iter()
                .map(|(mut f, m)| {
                    f.camera.cam_to_world = world.camera(m).as_mat4();
                    f
                })
                .collect();
            (name, frames)
        })
        .collect();
    let (mut width, mut height) = (0, 0);
    for (_, frames) in &splits {
        for f in frames {
            if width == 0 {
                (width, height) = (f.camera.width, f.camera.height);
            } else if (f.camera.width, f.camera.height) != (width, height) {
                return Err(IoError::format(
                    &f.image,
                    "image size",
                    format!(
                        "{}x{} differs from the dataset's {width}x{height}",
                        f.camera.width, f.camera.height
                    ),
                ));
            }
        }
    }
    if splits.iter().all(|(_, f)| f.is_empty()) {
        return Err(IoError::format(root, "frames", "the dataset has no frames"));
    }
    Ok(Dataset {
        root: root.to_path_buf(),
        splits,
        width,
        height,
        world,
        seconds_per_unit,
        layout,
        points: points
            .into_iter()
            .map(|p| world.point(p.map(|v| v as f32)))
            .collect(),
        placement,
        metres_per_unit,
    })
}

/// The frames of one D-NeRF split file, each with its camera-to-world transform in f64 as
/// written (the frame's own camera holds it rounded, not yet turned upright).
fn read_split(
    root: &Path,
    path: &Path,
    masks: &MaskOptions,
) -> Result<Vec<(Frame, glam::DMat4)>, IoError> {
    let json = read_json(path)?;
    let frames = frames_of(&json, path)?;
    let ax = json
        .get("camera_angle_x")
        .and_then(Value::as_f64)
        .ok_or_else(|| IoError::format(path, "camera_angle_x", "missing or not a number"))?;
    if !(ax > 0.0 && ax < std::f64::consts::PI) {
        return Err(IoError::format(
            path,
            "camera_angle_x",
            format!("{ax} is not a field of view in (0, pi)"),
        ));
    }
    let mut out = Vec::with_capacity(frames.len());
    let mut prev_time = f32::NEG_INFINITY;
    for (i, fr) in frames.iter().enumerate() {
        let place = |k: &str| format!("frames[{i}].{k}");
        let rel = fr
            .get("file_path")
            .and_then(Value::as_str)
            .ok_or_else(|| IoError::format(path, place("file_path"), "missing or not a string"))?;
        let image =
            resolve_image(root, rel).map_err(|p| IoError::format(path, place("file_path"), p))?;
        let (w, h) = image_size(&image)?;
        let time = match fr.get("time") {
            None if frames.len() == 1 => 0.0,
            None => i as f64 / (frames.len() - 1) as f64,
            Some(t) => t
                .as_f64()
                .ok_or_else(|| IoError::format(path, place("time"), "not a number"))?,
        } as f32;
        if !(0.0..=1.0).contains(&time) {
            return Err(IoError::format(
                path,
                place("time"),
                format!("{time} is outside [0, 1]"),
            ));
        }
        if time < prev_time {
            return Err(IoError::format(
                path,
                place("time"),
                format!("{time} comes after {prev_time}: frames must be sorted by time"),
            ));
        }
        prev_time = time;
        let m64 = read_matrix(fr.get("transform_matrix"))
            .map_err(|p| IoError::format(path, place("transform_matrix"), p))?;
        let mask = mask_for(&image, None, root, masks, path, &place("file_path"))?;
        out.push((
            Frame {
                image,
                time,
                camera: Camera::from_fov_x(w, h, ax as f32, m64.as_mat4()),
                mask,
                lens: None,
            },
            m64,
        ));
    }
    Ok(out)
}

/// A transforms file's JSON; a syntax error names its line and column.
pub(super) fn read_json(path: &Path) -> Result<Value, IoError> {
    let text = std::fs::read_to_string(path).map_err(|e| IoError::os(path, e))?;
    serde_json::from_str(&text).map_err(|e| {
        IoError::format(
            path,
            format!("line {} column {}", e.line(), e.column()),
            e.to_string(),
        )
    })
}

/// The `frames` array of a transforms file.
pub(super) fn frames_of<'j>(json: &'j Value, path: &Path) -> Result<&'j Vec<Value>, IoError> {
    json.get("frames")
        .and_then(Value::as_array)
        .ok_or_else(|| IoError::format(path, "frames", "missing or not an array"))
}

/// Resolves a frame's `file_path` inside `root`, refusing paths that leave it.
pub(super) fn resolve_image(root: &Path, rel: &str) -> Result<PathBuf, String> {
    let rel_path = Path::new(rel);
    if rel_path.components().any(|c| {
        matches!(
            c,
            Component::ParentDir | Component::RootDir | Component::Prefix(_)
        )
    }) {
        return Err(format!("{rel:?} leaves the dataset folder"));
    }
    let base = root.join(rel_path);
    if base.extension().is_some() && base.is_file() {
        return Ok(base);
    }
    let mut png = base.clone().into_os_string();
    png.push(".png");
    let png = PathBuf::from(png);
    if png.is_file() {
        return Ok(png);
    }
    Err(format!(
        "image {} (or {}) does not exist",
        png.display(),
        base.display()
    ))
}

pub(super) fn read_matrix(v: Option<&Value>) -> Result<glam::DMat4, String> {
    let rows = v
        .and_then(Value::as_array)
        .ok_or("missing or not a 4x4 array")?;
    if rows.len() != 4 {
        return Err(format!("{} rows, want 4", rows.len()));
    }
    let mut m = [[0f64; 4]; 4];
    for (r, row) in rows.iter().enumerate() {
        let row = row
            .as_array()
            .filter(|a| a.len() == 4)
            .ok_or(format!("row {r} is not 4 numbers"))?;
        for (c, x) in row.iter().enumerate() {
            let x = x
                .as_f64()
                .ok_or(format!("row {r} column {c} is not a number"))?;
            if !x.is_finite() {
                return Err(format!("row {r} column {c} is not finite"));
            }
            m[r][c] = x;
        }
    }
    // JSON rows -> glam columns.
    let mat = glam::DMat4::from_cols_array_2d(&m).transpose();
    let rot = glam::DMat3::from_mat4(mat);
    let det = rot.determinant();
    if !(det.abs() > 1e-6) {
        return Err(format!("the rotation part is singular (determinant {det})"));
    }
    // Tools that write these files leave rounding noise in the last row; accept it, keep it exact.
    if m[3]
        .iter()
        .zip([0.0, 0.0, 0.0, 1.0])
        .any(|(a, b)| (a - b).abs() > 1e-5)
    {
        return Err("the last row is not (0, 0, 0, 1)".into());
    }
    let mut mat = mat;
    mat.x_axis.w = 0.0;
    mat.y_axis.w = 0.0;
    mat.z_axis.w = 0.0;
    mat.w_axis.w = 1.0;
    Ok(mat)
}

/// Width and height from the PNG header, refusing absurd sizes before anything is decoded.
pub(super) fn image_size(path: &Path) -> Result<(u32, u32), IoError> {
    let (w, h) = image::image_dimensions(path)
        .map_err(|e| IoError::format(path, "header", e.to_string()))?;
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
        return Err(IoError::format(
            path,
            "header",
            format!("image size {w}x{h} is outside 1..{MAX_SIDE}"),
        ));
    }
    Ok((w, h))
}

/// Decodes an RGBA image; an image without an alpha channel is an error (riggs needs the
/// silhouette).
pub fn load_image(path: &Path) -> Result<RgbaImage, IoError> {
    Ok(to_rgba(decode_masked(path, &Mask::Alpha)?))
}

/// Decodes a frame with its mask as alpha and its lens distortion removed.
pub fn load_frame(f: &Frame) -> Result<RgbaImage, IoError> {
    let img = decode_masked(&f.image, &f.mask)?;
    Ok(to_rgba(match f.lens {
        None => img,
        Some(lens) => undistorted(&img, f, lens),
    }))
}

/// Decodes `path` with `mask` written into its alpha; `Mask::Alpha` needs a file with alpha.
fn decode_masked(path: &Path, mask: &Mask) -> Result<image::Rgba32FImage, IoError> {
    image_size(path)?;
    let (mut img, has_alpha) = super::masks::decode_checked(path)?;
    if *mask == Mask::Alpha && !has_alpha {
        return Err(IoError::format(path, "pixels", "the image has no alpha channel; riggs needs RGBA frames with the object's mask in alpha"));
    }
    super::masks::apply(&mut img, path, mask)?;
    Ok(img)
}

fn undistorted(img: &image::Rgba32FImage, f: &Frame, lens: Distortion) -> image::Rgba32FImage {
    let c = &f.camera;
    super::lens::undistort(
        img,
        (c.fx as f64, c.fy as f64, c.cx as f64, c.cy as f64),
        lens,
    )
}

fn to_rgba(img: image::Rgba32FImage) -> RgbaImage {
    RgbaImage {
        width: img.width(),
        height: img.height(),
        pixels: img.pixels().map(|p| p.0).collect(),
    }
}

/// Writes an RGBA image with channels in [0, 1] as an 8-bit PNG, atomically.
pub fn save_image(path: &Path, img: &RgbaImage) -> Result<(), IoError> {
    let bytes: Vec<u8> = img
        .pixels
        .iter()
        .flat_map(|p| p.map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8))
        .collect();
    let buf = image::RgbaImage::from_raw(img.width, img.height, bytes)
        .ok_or_else(|| IoError::format(path, "pixels", "pixel count does not match the size"))?;
    let mut png = Vec::new();
    buf.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| IoError::format(path, "encode", e.to_string()))?;
    super::write_atomic(path, &png)
}

/// One frame to write: path relative to the dataset folder without extension, time, camera-to-world.
pub struct FrameOut<'a> {
    /// e.g. "./train/r_000".
    pub file_path: &'a str,
    /// Normalised time in [0, 1].
    pub time: f32,
    /// Camera-to-world transform (f64: a world turned on writing keeps its digits).
    pub cam_to_world: glam::DMat4,
}

/// Writes `transforms_{split}.json` in the D-NeRF layout (matrices as JSON rows).
pub fn write_split(
    root: &Path,
    split: &str,
    camera_angle_x: f32,
    frames: &[FrameOut],
) -> Result<(), IoError> {
    let frames: Vec<Value> = frames
        .iter()
        .map(|f| {
            // Values that are f32 print as such ("0.3", not "0.30000001192092896").
            let num = |x: f64| {
                if (x as f32) as f64 == x {
                    serde_json::json!(x as f32)
                } else {
                    serde_json::json!(x)
                }
            };
            let rows: Vec<Vec<Value>> = f
                .cam_to_world
                .transpose()
                .to_cols_array_2d()
                .iter()
                .map(|r| r.iter().map(|&x| num(x)).collect())
                .collect();
            serde_json::json!({"file_path": f.file_path, "time": f.time, "transform_matrix": rows})
        })
        .collect();
    let json = serde_json::json!({"camera_angle_x": camera_angle_x, "frames": frames});
    let path = root.join(format!("transforms_{split}.json"));
    let text = serde_json::to_string_pretty(&json)
        .map_err(|e| IoError::format(&path, "encode", e.to_string()))?;
    super::write_atomic(&path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("riggs-dnerf-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("train")).unwrap();
        d
    }

    fn dot(w: u32, h: u32) -> RgbaImage {
        let mut pixels = vec![[1.0, 1.0, 1.0, 0.0]; (w * h) as usize];
        pixels[0] = [1.0, 0.0, 0.0, 1.0];
        RgbaImage {
            width: w,
            height: h,
            pixels,
        }
    }

    fn cam(z: f32) -> glam::Mat4 {
        glam::Mat4::from_translation(glam::Vec3::new(0.0, 0.0, z))
    }

    #[test]
    fn round_trip_split_and_image() {
        let d = tmp("rt");
        save_image(&d.join("train/r_000.png"), &dot(8, 6)).unwrap();
        save_image(&d.join("train/r_001.png"), &dot(8, 6)).unwrap();
        let frames = [
            FrameOut {
                file_path: "./train/r_000",
                time: 0.0,
                cam_to_world: cam(3.0).as_dmat4(),
            },
            FrameOut {
                file_path: "./train/r_001",
                time: 1.0,
                cam_to_world: cam(4.0).as_dmat4(),
            },
        ];
        write_split(&d, "train", 0.69, &frames).unwrap();
        let ds = read(&d, UpChoice::Auto).unwrap();
        assert_eq!((ds.width, ds.height), (8, 6));
        let f = ds.split("train");
        assert_eq!(f.len(), 2);
        assert_eq!(f[1].camera.cam_to_world, cam(4.0));
        assert!((f[0].camera.fx - 4.0 / (0.345f32).tan()).abs() < 1e-3);
        let img = load_image(&f[0].image).unwrap();
        assert_eq!(img.pixels[0], [1.0, 0.0, 0.0, 1.0]);
        assert_eq!(img.pixels[1][3], 0.0);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn nerfstudio_intrinsics() {
        let d = tmp("ns");
        save_image(&d.join("train/a.png"), &dot(4, 4)).unwrap();
        // Two cameras looking at the origin, so that the reader can place the object.
        let json = r#"{"fl_x": 100, "fl_y": 90, "cx": 2.5, "cy": 1.5,
            "frames": [{"file_path": "train/a.png", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,2],[0,0,0,1]]},
                       {"file_path": "train/a.png", "transform_matrix": [[0,0,1,2],[0,1,0,0],[-1,0,0,0],[0,0,0,1]]}]}"#;
        std::fs::write(d.join("transforms.json"), json).unwrap();
        let ds = read(&d, UpChoice::Auto).unwrap();
        let c = &ds.split("train")[0].camera;
        assert_eq!((c.fx, c.fy, c.cx, c.cy), (100.0, 90.0, 2.5, 1.5));
        // The camera as the file placed it, moved by the reader's placement and up turn.
        let want = ds.world.point(
            ds.placement
                .point(glam::DVec3::new(0.0, 0.0, 2.0))
                .as_vec3()
                .to_array(),
        );
        assert!(c.position().distance(glam::Vec3::from(want)) < 1e-5);
        assert!(!ds.placement.is_identity());
        // One frame cannot place the object: a clear error, not a guess.
        let one = r#"{"fl_x": 100, "frames": [{"file_path": "train/a.png", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,2],[0,0,0,1]]}]}"#;
        std::fs::write(d.join("transforms.json"), one).unwrap();
        let e = read(&d, UpChoice::Auto).unwrap_err().to_string();
        assert!(e.contains("fewer than two frames"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    fn bad(name: &str, frames_json: &str, needle: &str) {
        let d = tmp(name);
        save_image(&d.join("train/r_000.png"), &dot(4, 4)).unwrap();
        save_image(&d.join("train/r_001.png"), &dot(5, 4)).unwrap();
        std::fs::write(
            d.join("transforms_train.json"),
            format!(r#"{{"camera_angle_x": 0.7, "frames": {frames_json}}}"#),
        )
        .unwrap();
        let e = read(&d, UpChoice::Auto).unwrap_err().to_string();
        assert!(e.contains(needle), "{name}: {e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    const M: &str = "[[1,0,0,0],[0,1,0,0],[0,0,1,3],[0,0,0,1]]";

    #[test]
    fn bad_inputs_name_the_problem() {
        bad(
            "escape",
            &format!(
                r#"[{{"file_path": "../../etc/passwd", "time": 0, "transform_matrix": {M}}}]"#
            ),
            "leaves the dataset",
        );
        bad(
            "missing",
            &format!(r#"[{{"file_path": "./train/nope", "time": 0, "transform_matrix": {M}}}]"#),
            "does not exist",
        );
        bad(
            "time",
            &format!(r#"[{{"file_path": "./train/r_000", "time": 1.5, "transform_matrix": {M}}}]"#),
            "outside [0, 1]",
        );
        bad(
            "unsorted",
            &format!(
                r#"[{{"file_path": "./train/r_000", "time": 0.5, "transform_matrix": {M}}}, {{"file_path": "./train/r_000", "time": 0.2, "transform_matrix": {M}}}]"#
            ),
            "sorted",
        );
        bad(
            "singular",
            r#"[{"file_path": "./train/r_000", "time": 0, "transform_matrix": [[0,0,0,0],[0,0,0,0],[0,0,0,0],[0,0,0,1]]}]"#,
            "singular",
        );
        bad(
            "mixed",
            &format!(
                r#"[{{"file_path": "./train/r_000", "time": 0, "transform_matrix": {M}}}, {{"file_path": "./train/r_001", "time": 1, "transform_matrix": {M}}}]"#
            ),
            "differs",
        );
        bad(
            "nonnum",
            r#"[{"file_path": "./train/r_000", "time": 0, "transform_matrix": [[1,0,0,"x"],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]"#,
            "not a number",
        );
    }

    #[test]
    fn malformed_json_names_line() {
        let d = tmp("json");
        std::fs::write(d.join("transforms_train.json"), "{\n \"frames\": [").unwrap();
        let e = read(&d, UpChoice::Auto).unwrap_err().to_string();
        assert!(
            e.contains("transforms_train.json") && e.contains("line 2"),
            "{e}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn truncated_png_and_missing_alpha_are_errors() {
        let d = tmp("png");
        let p = d.join("train/r_000.png");
        save_image(&p, &dot(4, 4)).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        assert!(load_image(&p).is_err());
        let rgb = image::RgbImage::new(3, 3);
        let q = d.join("train/rgb.png");
        rgb.save(&q).unwrap();
        assert!(load_image(&q).unwrap_err().to_string().contains("alpha"));
        std::fs::remove_dir_all(&d).unwrap();
    }
}
