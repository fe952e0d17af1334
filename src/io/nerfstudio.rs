//! nerfstudio's `transforms.json` (what `ns-process-data`, Polycam, Record3D and KIRI write,
//! and what `riggs prepare` writes): intrinsics for the file or per frame, the PINHOLE,
//! OPENCV and OPENCV_FISHEYE camera models (the distortion is removed when a frame is
//! loaded), OpenGL camera-to-world `transform_matrix` per frame, object masks from
//! `mask_path`, splits from `train_filenames` / `val_filenames` / `test_filenames` (else every
//! 8th frame is held out for testing), and time from a per-frame `time` in [0, 1] (else the
//! frames' order, their file names sorted naturally). `ply_file_path` (the scene's sparse
//! points) is read through `applied_transform`, the transform ns-process-data applied to
//! COLMAP's world to make the frames' world, so points and cameras agree. A file that came
//! from COLMAP (it has `applied_transform`, or `riggs prepare` wrote it) is in arbitrary
//! units; any other is in the capture app's own (metres for Record3D and Polycam).

use super::dnerf::{frames_of, image_size, read_json, read_matrix, resolve_image, Frame};
use super::lens::Distortion;
use super::masks::{mask_for, MaskOptions};
use super::IoError;
use crate::scene::Camera;
use serde_json::Value;
use std::cmp::Ordering;
use std::path::Path;

/// Every n-th frame is a test frame when the file lists no splits (the LLFF convention).
const HOLD_OUT_EVERY: usize = 8;

/// What the file says beyond its frames.
pub struct Listing {
    /// (split, frames with their camera-to-world in f64), train first.
    pub splits: Vec<(String, Vec<(Frame, glam::DMat4)>)>,
    /// Frames in the whole capture, when their times come from their order (None: the file
    /// gives times).
    pub ordered_frames: Option<usize>,
    /// The capture's frame rate, when the file records one (`fps`).
    pub fps: Option<f64>,
    /// Sparse points of the scene (COLMAP's), in the listing's world.
    pub points: Vec<[f64; 3]>,
    /// Whether the world's unit is arbitrary (a COLMAP reconstruction's), not the file's own.
    pub arbitrary_units: bool,
}

/// Reads `path` (a `transforms.json` in `root`).
pub fn read(root: &Path, path: &Path, masks: &MaskOptions) -> Result<Listing, IoError> {
    let json = read_json(path)?;
    let frames = frames_of(&json, path)?;
    if frames.is_empty() {
        return Err(IoError::format(path, "frames", "the file lists no frames"));
    }
    let timed = frames.iter().filter(|f| f.get("time").is_some()).count();
    if timed != 0 && timed != frames.len() {
        return Err(IoError::format(
            path,
            "frames",
            format!("{timed} of {} frames have a time: give every frame one, or none (their order is then their time)", frames.len()),
        ));
    }
    let mut read: Vec<(String, f32, Frame, glam::DMat4)> = Vec::with_capacity(frames.len());
    for (i, fr) in frames.iter().enumerate() {
        let place = |k: &str| format!("frames[{i}].{k}");
        let rel = fr
            .get("file_path")
            .and_then(Value::as_str)
            .ok_or_else(|| IoError::format(path, place("file_path"), "missing or not a string"))?;
        let image =
            resolve_image(root, rel).map_err(|p| IoError::format(path, place("file_path"), p))?;
        let (w, h) = image_size(&image)?;
        let camera = intrinsics(&json, fr, path, i, (w, h))?;
        let lens = distortion(&json, fr, path, i)?;
        let m64 = read_matrix(fr.get("transform_matrix"))
            .map_err(|p| IoError::format(path, place("transform_matrix"), p))?;
        let own_mask = match fr.get("mask_path") {
            None => None,
            Some(v) => {
                let rel = v
                    .as_str()
                    .ok_or_else(|| IoError::format(path, place("mask_path"), "not a string"))?;
                Some(
                    resolve_image(root, rel)
                        .map_err(|p| IoError::format(path, place("mask_path"), p))?,
                )
            }
        };
        let mask = mask_for(&image, own_mask, root, masks, path, &place("file_path"))?;
        let time = match fr.get("time") {
            None => 0.0,
            Some(t) => {
                let t = t
                    .as_f64()
                    .ok_or_else(|| IoError::format(path, place("time"), "not a number"))?;
                if !(0.0..=1.0).contains(&t) {
                    return Err(IoError::format(
                        path,
                        place("time"),
                        format!("{t} is outside [0, 1]"),
                    ));
                }
                t as f32
            }
        };
        let camera = Camera {
            cam_to_world: m64.as_mat4(),
            ..camera
        };
        read.push((
            normalise(rel),
            time,
            Frame {
                image,
                time,
                camera,
                mask,
                lens,
            },
            m64,
        ));
    }
    let ordered_frames = (timed == 0).then_some(read.len());
    if timed == 0 {
        read.sort_by(|a, b| natural(&a.0, &b.0));
        let n = read.len();
        for (i, r) in read.iter_mut().enumerate() {
            r.1 = if n > 1 {
                i as f32 / (n - 1) as f32
            } else {
                0.0
            };
            r.2.time = r.1;
        }
    } else {
        read.sort_by(|a, b| a.1.total_cmp(&b.1));
    }
    let listed = |key: &str| -> Result<Option<Vec<String>>, IoError> {
        match json.get(key) {
            None => Ok(None),
            Some(v) => v
                .as_array()
                .and_then(|a| a.iter().map(|s| s.as_str().map(normalise)).collect())
                .map(Some)
                .ok_or_else(|| IoError::format(path, key, "not a list of file names")),
        }
    };
    let lists = [
        ("train", listed("train_filenames")?),
        ("val", listed("val_filenames")?),
        ("test", listed("test_filenames")?),
    ];
    let mut splits: Vec<(String, Vec<(Frame, glam::DMat4)>)> = Vec::new();
    if lists.iter().all(|(_, l)| l.is_none()) {
        let (mut train, mut test) = (Vec::new(), Vec::new());
        for (i, (_, _, f, m)) in read.into_iter().enumerate() {
            if holds_out(frames.len()) && i % HOLD_OUT_EVERY == HOLD_OUT_EVERY / 2 {
                test.push((f, m));
            } else {
                train.push((f, m));
            }
        }
        splits.push(("train".into(), train));
        if !test.is_empty() {
            splits.push(("test".into(), test));
        }
    } else {
        let mut taken = vec![false; read.len()];
        for (name, list) in &lists {
            let Some(list) = list else { continue };
            let mut split = Vec::new();
            for want in list {
                let k = read.iter().position(|r| &r.0 == want).ok_or_else(|| {
                    IoError::format(
                        path,
                        format!("{name}_filenames"),
                        format!("{want:?} is not a frame's file_path"),
                    )
                })?;
                taken[k] = true;
                split.push(k);
            }
            split.sort_unstable();
            split.dedup();
            splits.push((
                name.to_string(),
                split
                    .into_iter()
                    .map(|k| (read[k].2.clone(), read[k].3))
                    .collect(),
            ));
        }
        if splits.iter().all(|(n, _)| n != "train") {
            // Only held-out lists: the rest trains.
            let rest = (0..read.len())
                .filter(|&k| !taken[k])
                .map(|k| (read[k].2.clone(), read[k].3))
                .collect();
            splits.insert(0, ("train".into(), rest));
        }
    }
    let fps = match json.get("fps") {
        None => None,
        Some(v) => Some(
            v.as_f64()
                .filter(|f| f.is_finite() && *f > 0.0)
                .ok_or_else(|| IoError::format(path, "fps", "not a positive number"))?,
        ),
    };
    let applied = applied_transform(&json, path)?;
    let points = match json.get("ply_file_path") {
        None => Vec::new(),
        Some(v) => {
            let rel = v
                .as_str()
                .ok_or_else(|| IoError::format(path, "ply_file_path", "not a string"))?;
            let ply =
                resolve_image(root, rel).map_err(|p| IoError::format(path, "ply_file_path", p))?;
            let (verts, _) = super::mesh_seq::read_ply_mesh(&ply)?;
            verts
                .into_iter()
                .map(|p| {
                    applied
                        .transform_point3(glam::DVec3::from(p.map(f64::from)))
                        .to_array()
                })
                .collect()
        }
    };
    Ok(Listing {
        splits,
        ordered_frames,
        fps,
        points,
        arbitrary_units: json.get("applied_transform").is_some()
            || json.get("riggs_prepare").is_some(),
    })
}

/// `applied_transform` (3x4 or 4x4 rows: COLMAP's world to the frames' world), else identity.
fn applied_transform(json: &Value, path: &Path) -> Result<glam::DMat4, IoError> {
    let Some(v) = json.get("applied_transform") else {
        return Ok(glam::DMat4::IDENTITY);
    };
    let mut rows = v.as_array().cloned().unwrap_or_default();
    if rows.len() == 3 {
        rows.push(serde_json::json!([0.0, 0.0, 0.0, 1.0]));
    }
    read_matrix(Some(&Value::Array(rows))).map_err(|p| {
        IoError::format(
            path,
            "applied_transform",
            format!("{p} (want 3x4 or 4x4 rows)"),
        )
    })
}

/// A capture this short keeps every frame for training.
fn holds_out(n: usize) -> bool {
    n >= 2 * HOLD_OUT_EVERY
}

/// `./images/a.png` and `images/a.png` name the same frame.
fn normalise(p: &str) -> String {
    p.trim_start_matches("./").to_string()
}

/// A number in the file, per frame first.
fn get(json: &Value, fr: &Value, key: &str) -> Option<f64> {
    fr.get(key)
        .or_else(|| json.get(key))
        .and_then(Value::as_f64)
}

/// The pinhole part of a frame's camera (its pose filled in by the caller).
fn intrinsics(
    json: &Value,
    fr: &Value,
    path: &Path,
    i: usize,
    (w, h): (u32, u32),
) -> Result<Camera, IoError> {
    let place = |k: &str| format!("frames[{i}].{k}");
    for (key, got) in [("w", w), ("h", h)] {
        if let Some(v) = get(json, fr, key) {
            if v != got as f64 {
                return Err(IoError::format(
                    path,
                    place(key),
                    format!("{key} = {v} but the image is {w}x{h}"),
                ));
            }
        }
    }
    let fx = match (
        get(json, fr, "fl_x"),
        json.get("camera_angle_x").and_then(Value::as_f64),
    ) {
        (Some(f), _) => f,
        (None, Some(ax)) if ax > 0.0 && ax < std::f64::consts::PI => {
            w as f64 / 2.0 / (ax / 2.0).tan()
        }
        _ => {
            return Err(IoError::format(
                path,
                place("fl_x"),
                "no fl_x for this frame or the file (and no camera_angle_x)",
            ))
        }
    };
    let fy = get(json, fr, "fl_y").unwrap_or(fx);
    let cx = get(json, fr, "cx").unwrap_or(w as f64 / 2.0);
    let cy = get(json, fr, "cy").unwrap_or(h as f64 / 2.0);
    if [fx, fy, cx, cy].iter().any(|v| !v.is_finite()) || fx <= 0.0 || fy <= 0.0 {
        return Err(IoError::format(
            path,
            place("fl_x"),
            "intrinsics must be finite with positive focal lengths",
        ));
    }
    Ok(Camera {
        width: w,
        height: h,
        fx: fx as f32,
        fy: fy as f32,
        cx: cx as f32,
        cy: cy as f32,
        cam_to_world: glam::Mat4::IDENTITY,
    })
}

/// A frame's lens: `camera_model` and its coefficients, None for a pinhole.
fn distortion(
    json: &Value,
    fr: &Value,
    path: &Path,
    i: usize,
) -> Result<Option<Distortion>, IoError> {
    let model = fr
        .get("camera_model")
        .or_else(|| json.get("camera_model"))
        .map(|v| v.as_str().map(str::to_ascii_uppercase))
        .map(|m| m.ok_or_else(|| IoError::format(path, "camera_model", "not a string")))
        .transpose()?;
    let c = |k: &str| get(json, fr, k).unwrap_or(0.0);
    let lens = match model.as_deref() {
        None | Some("OPENCV") => Distortion::Brown {
            k: [c("k1"), c("k2"), c("k3")],
            p: [c("p1"), c("p2")],
        },
        Some("PINHOLE") | Some("SIMPLE_PINHOLE") => return Ok(None),
        Some("OPENCV_FISHEYE") => Distortion::Fisheye {
            k: [c("k1"), c("k2"), c("k3"), c("k4")],
        },
        Some(other) => {
            return Err(IoError::format(
                path,
                format!("frames[{i}].camera_model"),
                format!("{other:?} is not a model riggs reads (PINHOLE, OPENCV, OPENCV_FISHEYE)"),
            ))
        }
    };
    if !lens.is_finite() {
        return Err(IoError::format(
            path,
            format!("frames[{i}]"),
            "distortion coefficients must be finite",
        ));
    }
    Ok(lens.nonzero())
}

/// Compares names with their digit runs as numbers: `f2` before `f10`.
pub fn natural(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a.chars().peekable(), b.chars().peekable());
    loop {
        match (x.peek().copied(), y.peek().copied()) {
            (None, None) => return a.cmp(b),
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(p), Some(q)) if p.is_ascii_digit() && q.is_ascii_digit() => {
                let run = |it: &mut std::iter::Peekable<std::str::Chars>| {
                    let mut s = String::new();
                    while let Some(c) = it.peek().copied().filter(char::is_ascii_digit) {
                        s.push(c);
                        it.next();
                    }
                    s
                };
                let (m, n) = (run(&mut x), run(&mut y));
                let (m, n) = (m.trim_start_matches('0'), n.trim_start_matches('0'));
                match m.len().cmp(&n.len()).then_with(|| m.cmp(n)) {
                    Ordering::Equal => {}
                    o => return o,
                }
            }
            (Some(p), Some(q)) => {
                if p != q {
                    return p.cmp(&q);
                }
                x.next();
                y.next();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order_reads_digit_runs_as_numbers() {
        let mut v = vec!["f10.png", "f2.png", "f1.png", "g0.png", "f02.png"];
        v.sort_by(|a, b| natural(a, b));
        assert_eq!(v, ["f1.png", "f02.png", "f2.png", "f10.png", "g0.png"]);
    }
}
