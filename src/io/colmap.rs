//! COLMAP sparse models (`sparse/0/{cameras,images,points3D}.{bin,txt}`) beside an `images/`
//! folder, as COLMAP's mapper and `riggs prepare` leave them. Cameras with a closed-form
//! undistortion are read (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV and
//! OPENCV_FISHEYE); poses are world-to-camera in OpenCV axes and become OpenGL
//! camera-to-world, in the model's own world (arbitrary scale and origin; the dataset reader
//! normalises it, `placement`). Times come from the frames' order (names sorted naturally);
//! every 8th frame is held out for testing.

use super::dnerf::{image_size, Frame};
use super::lens::Distortion;
use super::masks::{mask_for, MaskOptions};
use super::nerfstudio::{natural, Listing};
use super::IoError;
use crate::scene::Camera;
use glam::{DMat3, DMat4, DQuat, DVec3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Most cameras, images or points a model may declare (a lying count must not allocate).
const MAX_COUNT: u64 = 10_000_000;

/// One camera of `cameras.*`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Intrinsics {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    lens: Option<Distortion>,
}

/// One registered image of `images.*`.
#[derive(Clone, Debug, PartialEq)]
struct Registered {
    name: String,
    camera: u32,
    /// World-to-camera rotation (w, x, y, z as COLMAP writes it) and translation.
    q: [f64; 4],
    t: [f64; 3],
}

/// Where a dataset keeps its model, when it has one: `sparse/0`, else `sparse`.
pub fn model_dir(root: &Path) -> Option<PathBuf> {
    [root.join("sparse/0"), root.join("sparse")]
        .into_iter()
        .find(|d| d.join("cameras.bin").is_file() || d.join("cameras.txt").is_file())
}

/// The intrinsics of COLMAP model `id` (or `name`) from its parameters.
fn camera_model(
    file: &Path,
    place: &str,
    model: &str,
    (width, height): (u64, u64),
    p: &[f64],
) -> Result<Intrinsics, IoError> {
    let err = |m: String| IoError::format(file, place, m);
    let need = supported(file, place, model)?;
    if p.len() != need {
        return Err(err(format!(
            "{model} has {need} parameters, not {}",
            p.len()
        )));
    }
    if p.iter().any(|v| !v.is_finite()) {
        return Err(err("parameters are not finite".into()));
    }
    if width == 0 || height == 0 || width > 16384 || height > 16384 {
        return Err(err(format!(
            "image size {width}x{height} is outside 1..16384"
        )));
    }
    let (fx, fy, cx, cy, lens) = match model {
        "SIMPLE_PINHOLE" => (p[0], p[0], p[1], p[2], None),
        "PINHOLE" => (p[0], p[1], p[2], p[3], None),
        "SIMPLE_RADIAL" => (
            p[0],
            p[0],
            p[1],
            p[2],
            Some(Distortion::Brown {
                k: [p[3], 0.0, 0.0],
                p: [0.0; 2],
            }),
        ),
        "RADIAL" => (
            p[0],
            p[0],
            p[1],
            p[2],
            Some(Distortion::Brown {
                k: [p[3], p[4], 0.0],
                p: [0.0; 2],
            }),
        ),
        "OPENCV" => (
            p[0],
            p[1],
            p[2],
            p[3],
            Some(Distortion::Brown {
                k: [p[4], p[5], 0.0],
                p: [p[6], p[7]],
            }),
        ),
        _ => (
            p[0],
            p[1],
            p[2],
            p[3],
            Some(Distortion::Fisheye {
                k: [p[4], p[5], p[6], p[7]],
            }),
        ),
    };
    if fx <= 0.0 || fy <= 0.0 {
        return Err(err(format!("focal lengths {fx}, {fy} must be positive")));
    }
    Ok(Intrinsics {
        width: width as u32,
        height: height as u32,
        fx,
        fy,
        cx,
        cy,
        lens: lens.and_then(Distortion::nonzero),
    })
}

/// The parameter count of a model riggs reads; others are an error naming them.
fn supported(file: &Path, place: &str, model: &str) -> Result<usize, IoError> {
    let read = &MODELS[..READ_MODELS];
    read.iter()
        .position(|m| *m == model)
        .map(|i| MODEL_PARAMS[i])
        .ok_or_else(|| {
            IoError::format(
                file,
                place,
                format!(
                    "camera model {model} has no closed-form undistortion riggs reads ({})",
                    read.join(", ")
                ),
            )
        })
}

/// The models riggs reads: the first of [`MODELS`].
const READ_MODELS: usize = 6;

/// COLMAP's model ids, in its own order.
const MODELS: [&str; 11] = [
    "SIMPLE_PINHOLE",
    "PINHOLE",
    "SIMPLE_RADIAL",
    "RADIAL",
    "OPENCV",
    "OPENCV_FISHEYE",
    "FULL_OPENCV",
    "FOV",
    "SIMPLE_RADIAL_FISHEYE",
    "RADIAL_FISHEYE",
    "THIN_PRISM_FISHEYE",
];

/// Parameters per model id.
const MODEL_PARAMS: [usize; 11] = [3, 4, 4, 5, 8, 8, 12, 5, 4, 5, 12];

/// A little-endian reader over a file's bytes that names the file and offset on a short read.
struct Bytes<'a> {
    file: &'a Path,
    data: &'a [u8],
    at: usize,
}

impl Bytes<'_> {
    fn take(&mut self, n: usize, what: &str) -> Result<&[u8], IoError> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.data.len())
            .ok_or_else(|| {
                IoError::format(
                    self.file,
                    format!("byte {}", self.at),
                    format!("the file ends inside {what}"),
                )
            })?;
        let s = &self.data[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u64(&mut self, what: &str) -> Result<u64, IoError> {
        let b = self.take(8, what)?;
        Ok(u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
    }
    fn u32(&mut self, what: &str) -> Result<u32, IoError> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes(b.try_into().unwrap_or([0; 4])))
    }
    fn f64(&mut self, what: &str) -> Result<f64, IoError> {
        Ok(f64::from_bits(self.u64(what)?))
    }
    fn count(&mut self, what: &str, each: usize) -> Result<usize, IoError> {
        let at = self.at;
        let n = self.u64(what)?;
        let left = (self.data.len() - self.at) as u64;
        if n > MAX_COUNT || n.saturating_mul(each as u64) > left {
            return Err(IoError::format(
                self.file,
                format!("byte {at}"),
                format!("{what} count {n} does not fit the {left} bytes left"),
            ));
        }
        Ok(n as usize)
    }
}

fn read_file(p: &Path) -> Result<Vec<u8>, IoError> {
    let len = std::fs::metadata(p).map_err(|e| IoError::os(p, e))?.len();
    if len > 1 << 31 {
        return Err(IoError::format(
            p,
            "file",
            format!("{len} bytes is more than the 2 GiB accepted"),
        ));
    }
    std::fs::read(p).map_err(|e| IoError::os(p, e))
}

fn cameras_bin(p: &Path) -> Result<HashMap<u32, Intrinsics>, IoError> {
    let data = read_file(p)?;
    let mut b = Bytes {
        file: p,
        data: &data,
        at: 0,
    };
    let n = b.count("cameras", 24)?;
    let mut out = HashMap::new();
    for i in 0..n {
        let place = format!("cameras[{i}]");
        let id = b.u32("a camera id")?;
        let model = b.u32("a camera model")? as usize;
        let name = MODELS.get(model).ok_or_else(|| {
            IoError::format(p, &place, format!("unknown camera model id {model}"))
        })?;
        supported(p, &place, name)?;
        let (w, h) = (b.u64("a width")?, b.u64("a height")?);
        let params = (0..MODEL_PARAMS[model])
            .map(|_| b.f64("camera parameters"))
            .collect::<Result<Vec<_>, _>>()?;
        out.insert(id, camera_model(p, &place, name, (w, h), &params)?);
    }
    Ok(out)
}

fn cameras_txt(p: &Path) -> Result<HashMap<u32, Intrinsics>, IoError> {
    let text = std::fs::read_to_string(p).map_err(|e| IoError::os(p, e))?;
    let mut out = HashMap::new();
    for (l, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let place = format!("line {}", l + 1);
        let f: Vec<&str> = line.split_whitespace().collect();
        let num = |s: &str| {
            s.parse::<f64>()
                .map_err(|_| IoError::format(p, &place, format!("{s:?} is not a number")))
        };
        let int = |s: &str| {
            s.parse::<u64>()
                .map_err(|_| IoError::format(p, &place, format!("{s:?} is not a whole number")))
        };
        if f.len() < 4 {
            return Err(IoError::format(
                p,
                &place,
                "want CAMERA_ID MODEL WIDTH HEIGHT PARAMS...",
            ));
        }
        let params = f[4..]
            .iter()
            .map(|s| num(s))
            .collect::<Result<Vec<_>, _>>()?;
        let id = u32::try_from(int(f[0])?)
            .map_err(|_| IoError::format(p, &place, "camera id too large"))?;
        out.insert(
            id,
            camera_model(p, &place, f[1], (int(f[2])?, int(f[3])?), &params)?,
        );
    }
    Ok(out)
}

fn images_bin(p: &Path) -> Result<Vec<Registered>, IoError> {
    let data = read_file(p)?;
    let mut b = Bytes {
        file: p,
        data: &data,
        at: 0,
    };
    let n = b.count("images", 64)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let _id = b.u32("an image id")?;
        let q = [
            b.f64("a rotation")?,
            b.f64("a rotation")?,
            b.f64("a rotation")?,
            b.f64("a rotation")?,
        ];
        let t = [
            b.f64("a translation")?,
            b.f64("a translation")?,
            b.f64("a translation")?,
        ];
        let camera = b.u32("a camera id")?;
        let start = b.at;
        let len = b.data[start..]
            .iter()
            .position(|&c| c == 0)
            .ok_or_else(|| {
                IoError::format(
                    p,
                    format!("byte {start}"),
                    "an image name runs to the end of the file",
                )
            })?;
        let name =
            String::from_utf8_lossy(b.take(len + 1, "an image name")?[..len].as_ref()).into_owned();
        let points = b.count("2D points", 24)?;
        b.take(points * 24, "2D points")?;
        out.push(Registered { name, camera, q, t });
    }
    Ok(out)
}

fn images_txt(p: &Path) -> Result<Vec<Registered>, IoError> {
    let text = std::fs::read_to_string(p).map_err(|e| IoError::os(p, e))?;
    let mut out = Vec::new();
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim_start().starts_with('#'));
    while let Some((l, line)) = lines.next() {
        if line.trim().is_empty() {
            continue;
        }
        let place = format!("line {}", l + 1);
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() < 10 {
            return Err(IoError::format(
                p,
                &place,
                "want IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME",
            ));
        }
        let num = |s: &str| {
            s.parse::<f64>()
                .map_err(|_| IoError::format(p, &place, format!("{s:?} is not a number")))
        };
        let q = [num(f[1])?, num(f[2])?, num(f[3])?, num(f[4])?];
        let t = [num(f[5])?, num(f[6])?, num(f[7])?];
        let camera = f[8]
            .parse::<u32>()
            .map_err(|_| IoError::format(p, &place, format!("{:?} is not a camera id", f[8])))?;
        out.push(Registered {
            name: f[9..].join(" "),
            camera,
            q,
            t,
        });
        // Every image line is followed by its 2D points' line (possibly empty).
        lines.next();
    }
    Ok(out)
}

/// Reads the model in `dir` (binary files first) into intrinsics and registered images.
fn read_model(dir: &Path) -> Result<(HashMap<u32, Intrinsics>, Vec<Registered>), IoError> {
    let pick = |stem: &str| {
        let bin = dir.join(format!("{stem}.bin"));
        if bin.is_file() {
            Ok((bin, true))
        } else {
            let txt = dir.join(format!("{stem}.txt"));
            if txt.is_file() {
                Ok((txt, false))
            } else {
                Err(IoError::format(
                    dir,
                    stem,
                    format!("no {stem}.bin or {stem}.txt"),
                ))
            }
        }
    };
    let (cp, cb) = pick("cameras")?;
    let (ip, ib) = pick("images")?;
    let cams = if cb {
        cameras_bin(&cp)?
    } else {
        cameras_txt(&cp)?
    };
    let imgs = if ib {
        images_bin(&ip)?
    } else {
        images_txt(&ip)?
    };
    if imgs.is_empty() {
        return Err(IoError::format(
            &ip,
            "images",
            "the model registered no images",
        ));
    }
    Ok((cams, imgs))
}

/// The sparse points of the model in `dir` (`points3D.bin` or `.txt`; none when absent).
fn points(dir: &Path) -> Result<Vec<DVec3>, IoError> {
    let (bin, txt) = (dir.join("points3D.bin"), dir.join("points3D.txt"));
    if bin.is_file() {
        let data = read_file(&bin)?;
        let mut b = Bytes {
            file: &bin,
            data: &data,
            at: 0,
        };
        let n = b.count("points", 51)?;
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            b.take(8, "a point id")?;
            let p = DVec3::new(b.f64("a point")?, b.f64("a point")?, b.f64("a point")?);
            b.take(11, "a point's colour and error")?;
            let track = b.count("a track", 8)?;
            b.take(track * 8, "a track")?;
            out.push(p);
        }
        Ok(out)
    } else if txt.is_file() {
        let text = std::fs::read_to_string(&txt).map_err(|e| IoError::os(&txt, e))?;
        text.lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
            .map(|(i, l)| {
                let f: Vec<f64> = l
                    .split_whitespace()
                    .skip(1)
                    .take(3)
                    .filter_map(|s| s.parse().ok())
                    .collect();
                (f.len() == 3)
                    .then(|| DVec3::new(f[0], f[1], f[2]))
                    .ok_or_else(|| {
                        IoError::format(
                            &txt,
                            format!("line {}", i + 1),
                            "want POINT3D_ID X Y Z ...",
                        )
                    })
            })
            .collect()
    } else {
        Ok(Vec::new())
    }
}

/// How many images the model in `dir` registered.
pub fn registered(dir: &Path) -> Result<usize, IoError> {
    Ok(read_model(dir)?.1.len())
}

/// OpenGL camera-to-world of a COLMAP world-to-camera pose.
fn cam_to_world(file: &Path, r: &Registered) -> Result<DMat4, IoError> {
    let q = DQuat::from_xyzw(r.q[1], r.q[2], r.q[3], r.q[0]);
    let t = DVec3::from(r.t);
    if !(q.is_finite() && t.is_finite() && q.length() > 1e-9) {
        return Err(IoError::format(file, &r.name, "its pose is not finite"));
    }
    let rot = DMat3::from_quat(q.normalize()).transpose();
    let centre = -(rot * t);
    // OpenCV's camera looks down +Z with +Y down; OpenGL's down -Z with +Y up.
    let flip = DMat3::from_diagonal(DVec3::new(1.0, -1.0, -1.0));
    Ok(DMat4::from_mat3_translation(rot * flip, centre))
}

/// Reads a COLMAP dataset in `root` (model in `model`, frames in `root/images`).
pub fn read(root: &Path, model: &Path, masks: &MaskOptions) -> Result<Listing, IoError> {
    let (cams, imgs) = read_model(model)?;
    let images = root.join("images");
    let images_file = model.join("images");
    // Every frame in images/ must be registered: a gap would be a jump in time.
    if let Ok(dir) = std::fs::read_dir(&images) {
        let registered: std::collections::HashSet<&str> =
            imgs.iter().map(|r| r.name.as_str()).collect();
        let mut missing: Vec<String> = dir
            .filter_map(|e| e.ok())
            .filter(|e| e.path().is_file())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| !registered.contains(n.as_str()))
            .collect();
        if !missing.is_empty() {
            missing.sort_by(|a, b| natural(a, b));
            let shown: Vec<&str> = missing.iter().take(5).map(String::as_str).collect();
            return Err(IoError::format(
                &images_file,
                "images",
                format!(
                    "the model registered {} of the {} frames in {}: {}{} missing; re-run the mapper with more overlap, or remove them from images/",
                    imgs.len(),
                    imgs.len() + missing.len(),
                    images.display(),
                    shown.join(", "),
                    if missing.len() > 5 { ", ..." } else { "" }
                ),
            ));
        }
    }
    let mut order: Vec<&Registered> = imgs.iter().collect();
    order.sort_by(|a, b| natural(&a.name, &b.name));
    let n = order.len();
    let mut frames = Vec::with_capacity(n);
    for (i, r) in order.iter().enumerate() {
        let intr = cams.get(&r.camera).ok_or_else(|| {
            IoError::format(
                &images_file,
                &r.name,
                format!("uses camera {} that cameras.* does not list", r.camera),
            )
        })?;
        let image = images.join(&r.name);
        if r.name.contains("..") || Path::new(&r.name).is_absolute() || !image.is_file() {
            return Err(IoError::format(
                &images_file,
                &r.name,
                format!("frame {} does not exist", image.display()),
            ));
        }
        let (w, h) = image_size(&image)?;
        if (w, h) != (intr.width, intr.height) {
            return Err(IoError::format(
                &image,
                "size",
                format!(
                    "{w}x{h}, but its camera {} is {}x{}",
                    r.camera, intr.width, intr.height
                ),
            ));
        }
        let m = cam_to_world(&images_file, r)?;
        let time = if n > 1 {
            i as f32 / (n - 1) as f32
        } else {
            0.0
        };
        let mask = mask_for(&image, None, root, masks, &images_file, &r.name)?;
        let camera = Camera {
            width: w,
            height: h,
            fx: intr.fx as f32,
            fy: intr.fy as f32,
            cx: intr.cx as f32,
            cy: intr.cy as f32,
            cam_to_world: m.as_mat4(),
        };
        frames.push((
            Frame {
                image,
                time,
                camera,
                mask,
                lens: intr.lens,
            },
            m,
        ));
    }
    let (mut train, mut test) = (Vec::new(), Vec::new());
    for (i, (f, m)) in frames.into_iter().enumerate() {
        if n >= 16 && i % 8 == 4 {
            test.push((f, m));
        } else {
            train.push((f, m));
        }
    }
    let mut splits = vec![("train".to_string(), train)];
    if !test.is_empty() {
        splits.push(("test".to_string(), test));
    }
    let points = points(model)?
        .into_iter()
        .filter(|p| p.is_finite())
        .map(|p| p.to_array())
        .collect();
    Ok(Listing {
        splits,
        ordered_frames: Some(n),
        fps: None,
        points,
        arbitrary_units: true,
    })
}
