//! One synthetic video in several layouts: the D-NeRF original, and nerfstudio
//! `transforms.json` copies with RGB frames whose masks sit in a masks folder, in `mask_path`,
//! or behind a chroma key, with a lens that distorts, and with splits left to the reader. The
//! readers must hand the training the same views; the bad layouts get clear errors.

use riggs::io::dnerf::{self, DatasetOptions};
use riggs::io::masks::{ChromaKey, MaskOptions};
use riggs::pipeline::{load, Loaded, Preset, ReconConfig};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("riggs-layouts-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A jumping jack as riggs synth writes it, `frames` long, `size` pixels wide.
fn video(dir: &Path, frames: usize, size: u32) {
    let c = riggs::synth::build("jumpingjack", Path::new("-")).unwrap();
    let opt = riggs::synth::DatasetOptions {
        frames,
        size,
        samples: 1,
        ..Default::default()
    };
    riggs::synth::write(dir, &c, &opt, &riggs::progress::silent).unwrap();
}

/// A JSON file the test wrote or converted.
fn json_file(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn recon() -> ReconConfig {
    let mut r = ReconConfig::preset(Preset::Quick);
    r.max_side = 0;
    r.test_side = Some(0);
    r
}

fn loaded(dir: &Path, masks: MaskOptions) -> Loaded {
    let o = DatasetOptions {
        masks,
        ..DatasetOptions::default()
    };
    load(dir, &recon(), &o, Some(1.0)).unwrap()
}

/// How the nerfstudio copy carries each frame's mask.
#[derive(Clone, Copy, PartialEq)]
enum MaskWay {
    Folder,
    MaskPath,
    Key,
}

/// The D-NeRF dataset `src` rewritten as nerfstudio's `transforms.json` in `dst`: RGB frames
/// (alpha dropped), intrinsics as fl_x/fl_y/cx/cy, explicit split lists.
fn to_nerfstudio(src: &Path, dst: &Path, way: MaskWay) {
    to_nerfstudio_as(src, dst, way, "png")
}

/// [`to_nerfstudio`] with the frames in another image format (`ext`); masks stay PNG.
fn to_nerfstudio_as(src: &Path, dst: &Path, way: MaskWay, ext: &str) {
    std::fs::create_dir_all(dst.join("images")).unwrap();
    std::fs::create_dir_all(dst.join("masks")).unwrap();
    let mut frames = Vec::new();
    let mut lists: Vec<(&str, Vec<String>)> = Vec::new();
    let mut intr = None;
    for split in ["train", "test"] {
        let t: Value = json_file(&src.join(format!("transforms_{split}.json")));
        let mut names = Vec::new();
        for (i, f) in t["frames"].as_array().unwrap().iter().enumerate() {
            let rel = f["file_path"].as_str().unwrap();
            let img = image::open(src.join(format!("{rel}.png")))
                .unwrap()
                .to_rgba8();
            let (w, h) = img.dimensions();
            let ax = t["camera_angle_x"].as_f64().unwrap();
            intr = Some((w, h, w as f64 / 2.0 / (ax / 2.0).tan()));
            let name = format!("{split}_{i:03}.{ext}");
            let mask_name = format!("{split}_{i:03}.png");
            let key = [0u8, 255, 0];
            let rgb = image::RgbImage::from_fn(w, h, |x, y| {
                let p = img.get_pixel(x, y).0;
                if way == MaskWay::Key && p[3] < 128 {
                    image::Rgb(key)
                } else {
                    image::Rgb([p[0], p[1], p[2]])
                }
            });
            rgb.save(dst.join("images").join(&name)).unwrap();
            let mask =
                image::GrayImage::from_fn(w, h, |x, y| image::Luma([img.get_pixel(x, y).0[3]]));
            let mut frame = json!({
                "file_path": format!("images/{name}"),
                "time": f["time"],
                "transform_matrix": f["transform_matrix"],
            });
            match way {
                MaskWay::Folder => mask.save(dst.join("masks").join(&mask_name)).unwrap(),
                MaskWay::MaskPath => {
                    let m = format!("masks/m_{mask_name}");
                    mask.save(dst.join(&m)).unwrap();
                    frame["mask_path"] = json!(m);
                }
                MaskWay::Key => {}
            }
            names.push(format!("images/{name}"));
            frames.push(frame);
        }
        lists.push((split, names));
    }
    if way != MaskWay::Folder {
        std::fs::remove_dir(dst.join("masks")).ok();
    }
    let (w, h, f) = intr.unwrap();
    let mut doc = json!({"fl_x": f, "fl_y": f, "cx": w as f64 / 2.0, "cy": h as f64 / 2.0, "w": w, "h": h,
        "camera_model": "PINHOLE", "frames": frames});
    for (split, names) in lists {
        doc[format!("{split}_filenames")] = json!(names);
    }
    std::fs::write(
        dst.join("transforms.json"),
        serde_json::to_string_pretty(&doc).unwrap(),
    )
    .unwrap();
}

/// Worst per-channel difference between two loads' views (colour and alpha), and the worst
/// camera difference.
fn compare(a: &[riggs::recon::data::View], b: &[riggs::recon::data::View]) -> (f32, f32) {
    assert_eq!(a.len(), b.len());
    let (mut px, mut cam) = (0.0f32, 0.0f32);
    for (u, v) in a.iter().zip(b) {
        assert_eq!(u.time, v.time);
        let (cu, cv) = (&u.camera, &v.camera);
        cam = cam
            .max((cu.fx - cv.fx).abs())
            .max((cu.cx - cv.cx).abs())
            .max((cu.cy - cv.cy).abs());
        for (p, q) in cu
            .cam_to_world
            .to_cols_array()
            .iter()
            .zip(cv.cam_to_world.to_cols_array())
        {
            cam = cam.max((p - q).abs());
        }
        for (p, q) in u.rgb.iter().zip(&v.rgb) {
            px = px.max((0..3).map(|c| (p[c] - q[c]).abs()).fold(0.0, f32::max));
        }
        for (p, q) in u.alpha.iter().zip(&v.alpha) {
            px = px.max((p - q).abs());
        }
    }
    (px, cam)
}

/// `l`'s views with their cameras moved back out of the reader's placement (object at the
/// origin, the presets' radius) into the file's world, turned upright as the cameras were.
fn unplaced(l: &Loaded) -> Vec<riggs::recon::data::View> {
    let (c, s) = (l.placement.centre, l.placement.scale);
    let c = glam::DVec3::from(l.world.point(c.as_vec3().to_array()).map(f64::from));
    l.train
        .iter()
        .map(|v| {
            let mut v = v.clone();
            let m = v.camera.cam_to_world.as_dmat4();
            let mut back = m;
            back.w_axis = (m.w_axis.truncate() / s + c).extend(1.0);
            v.camera.cam_to_world = back.as_mat4();
            v
        })
        .collect()
}

#[test]
fn nerfstudio_copies_load_the_views_of_the_d_nerf_original() {
    let root = tmp("same");
    let orig = root.join("dnerf");
    video(&orig, 8, 32);
    let base = loaded(&orig, MaskOptions::default());
    for (way, name, opts, tol) in [
        (
            MaskWay::Folder,
            "folder",
            MaskOptions::default(),
            1.5 / 255.0,
        ),
        (
            MaskWay::MaskPath,
            "mask_path",
            MaskOptions::default(),
            1.5 / 255.0,
        ),
        // The synthetic frames' edges are hard, so the key recovers their alpha exactly.
        (
            MaskWay::Key,
            "key",
            MaskOptions {
                key: Some(ChromaKey::parse("green").unwrap()),
                ..MaskOptions::default()
            },
            1.5 / 255.0,
        ),
    ] {
        let dst = root.join(name);
        to_nerfstudio(&orig, &dst, way);
        let got = loaded(&dst, opts);
        // The reader moves the object to the origin at the presets' radius; a capture app's file is
        // in metres, so the asset is exported at the file's size.
        let s = got.placement.scale;
        assert!(s > 0.1 && s < 10.0, "{name}: placement scale {s}");
        assert_eq!(got.metres_per_unit, Some(1.0 / s), "{name}");
        assert_eq!(base.metres_per_unit, Some(1.0), "{name}");
        let (_, cam) = compare(&base.train, &unplaced(&got));
        assert!(cam < 1e-4, "{name}: cameras differ by {cam}");
        let (px, _) = compare(&base.train, &got.train);
        assert!(px <= tol, "{name}: train views differ by {px}");
        let (px, _) = compare(&base.test, &got.test);
        assert!(px <= tol, "{name}: test views differ by {px}");
        if way == MaskWay::Key {
            // Every pixel the original calls solid object is object here too.
            for (u, v) in base.train.iter().zip(&got.train) {
                for (a, b) in u.alpha.iter().zip(&v.alpha) {
                    if *a > 0.99 {
                        assert!(*b > 0.99, "{name}: an object pixel was keyed out");
                    }
                }
            }
        }
    }
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn jpeg_frames_load_with_their_masks() {
    let root = tmp("jpeg");
    let orig = root.join("dnerf");
    video(&orig, 4, 32);
    let dst = root.join("ns");
    to_nerfstudio_as(&orig, &dst, MaskWay::Folder, "jpg");
    let base = loaded(&orig, MaskOptions::default());
    let got = loaded(&dst, MaskOptions::default());
    for (u, v) in base.train.iter().zip(&got.train) {
        assert_eq!(u.alpha, v.alpha, "the PNG masks give the alpha exactly");
        // JPEG is lossy (quality 75, chroma halved, 32 px frames): close, not equal.
        let (mut err, mut n) = (0.0f32, 0);
        for ((p, q), a) in u.rgb.iter().zip(&v.rgb).zip(&u.alpha) {
            if *a > 0.99 {
                err += (0..3).map(|c| (p[c] - q[c]).abs()).sum::<f32>() / 3.0;
                n += 1;
            }
        }
        assert!(
            n > 0 && err / (n as f32) < 0.08,
            "mean colour error {}",
            err / n as f32
        );
    }
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn frame_order_times_the_frame_rate_and_the_held_out_split() {
    let root = tmp("order");
    let orig = root.join("dnerf");
    video(&orig, 16, 16);
    let dst = root.join("ns");
    to_nerfstudio(&orig, &dst, MaskWay::Folder);
    // No times, no split lists, frames listed out of order with unpadded numbers.
    let mut doc: Value = json_file(&dst.join("transforms.json"));
    let mut frames: Vec<Value> = doc["frames"].as_array().unwrap().clone();
    for (k, f) in frames.iter_mut().enumerate() {
        f.as_object_mut().unwrap().remove("time");
        let from = dst.join(f["file_path"].as_str().unwrap());
        let name = format!("images/f{}.png", k + 1);
        std::fs::rename(&from, dst.join(&name)).unwrap();
        let mask_from = dst.join("masks").join(from.file_name().unwrap());
        std::fs::rename(mask_from, dst.join(format!("masks/f{}.png", k + 1))).unwrap();
        f["file_path"] = json!(name);
    }
    frames.reverse();
    let n = frames.len();
    for k in ["train_filenames", "test_filenames"] {
        doc.as_object_mut().unwrap().remove(k);
    }
    doc["frames"] = json!(frames);
    doc["fps"] = json!(12.0);
    std::fs::write(dst.join("transforms.json"), doc.to_string()).unwrap();
    let ds = dnerf::read_with(&dst, &DatasetOptions::default()).unwrap();
    let train = ds.split("train");
    let test = ds.split("test");
    assert_eq!(train.len() + test.len(), n);
    assert!(
        !test.is_empty() && test.len() * 8 <= n + 7,
        "{} test of {n}",
        test.len()
    );
    // f1, f2, ..., f10 in natural order, evenly spaced in [0, 1].
    let mut all: Vec<(f32, String)> = train
        .iter()
        .chain(test)
        .map(|f| {
            (
                f.time,
                f.image.file_name().unwrap().to_string_lossy().into_owned(),
            )
        })
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (i, (t, name)) in all.iter().enumerate() {
        assert_eq!(name, &format!("f{}.png", i + 1));
        assert!((t - i as f32 / (n - 1) as f32).abs() < 1e-6);
    }
    assert_eq!(ds.seconds_per_unit, Some((n - 1) as f64 / 12.0));
    let o = DatasetOptions {
        fps: Some(24.0),
        ..DatasetOptions::default()
    };
    assert_eq!(
        dnerf::read_with(&dst, &o).unwrap().seconds_per_unit,
        Some((n - 1) as f64 / 24.0)
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_distorted_lens_is_undone_on_load() {
    // The frames are drawn through an OPENCV lens; undistorted on load they match the
    // pinhole original except where the lens pulled pixels in from outside the frame.
    let root = tmp("lens");
    let orig = root.join("dnerf");
    video(&orig, 4, 96);
    let dst = root.join("ns");
    to_nerfstudio(&orig, &dst, MaskWay::Folder);
    let mut doc: Value = json_file(&dst.join("transforms.json"));
    let (f, cx, cy) = (
        doc["fl_x"].as_f64().unwrap(),
        doc["cx"].as_f64().unwrap(),
        doc["cy"].as_f64().unwrap(),
    );
    let lens = riggs::io::lens::Distortion::Brown {
        k: [0.5, 0.0, 0.0],
        p: [0.0, 0.0],
    };
    // Distort by sampling the pinhole image at each distorted pixel's undistorted ray
    // (inverted numerically, 20 fixed-point steps).
    for entry in std::fs::read_dir(dst.join("images")).unwrap() {
        let p = entry.unwrap().path();
        for file in [p.clone(), dst.join("masks").join(p.file_name().unwrap())] {
            let img = image::open(&file).unwrap().to_rgba32f();
            let out = image::Rgba32FImage::from_fn(img.width(), img.height(), |u, v| {
                let (xd, yd) = ((u as f64 + 0.5 - cx) / f, (v as f64 + 0.5 - cy) / f);
                let (mut x, mut y) = (xd, yd);
                for _ in 0..20 {
                    let (dx, dy) = lens.distort(x, y);
                    x += xd - dx;
                    y += yd - dy;
                }
                let (su, sv) = ((f * x + cx - 0.5).round(), (f * y + cy - 0.5).round());
                if su < 0.0 || sv < 0.0 || su >= img.width() as f64 || sv >= img.height() as f64 {
                    image::Rgba([0.0, 0.0, 0.0, 1.0])
                } else {
                    *img.get_pixel(su as u32, sv as u32)
                }
            });
            let out = image::DynamicImage::ImageRgba32F(out);
            if file.starts_with(dst.join("masks")) {
                out.to_luma8().save(&file).unwrap();
            } else {
                out.to_rgb8().save(&file).unwrap();
            }
        }
    }
    doc["camera_model"] = json!("OPENCV");
    doc["k1"] = json!(0.5);
    std::fs::write(dst.join("transforms.json"), doc.to_string()).unwrap();
    let base = loaded(&orig, MaskOptions::default());
    let got = loaded(&dst, MaskOptions::default());
    // Silhouette agreement (IoU) with and without the undistortion.
    let iou = |a: &[riggs::recon::data::View], b: &[riggs::recon::data::View]| {
        let (mut i, mut u) = (0usize, 0usize);
        for (x, y) in a.iter().zip(b) {
            for (p, q) in x.alpha.iter().zip(&y.alpha) {
                let (p, q) = (*p > 0.5, *q > 0.5);
                i += usize::from(p && q);
                u += usize::from(p || q);
            }
        }
        i as f64 / u.max(1) as f64
    };
    let undone = iou(&base.train, &got.train);
    doc["camera_model"] = json!("PINHOLE");
    std::fs::write(dst.join("transforms.json"), doc.to_string()).unwrap();
    let kept = iou(&base.train, &loaded(&dst, MaskOptions::default()).train);
    assert!(
        undone > 0.9 && undone > kept + 0.02,
        "IoU undistorted {undone:.3}, as distorted {kept:.3}"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn applied_transform_brings_the_sparse_points_into_the_frames_world() {
    let root = tmp("applied");
    let orig = root.join("dnerf");
    video(&orig, 4, 32);
    let dst = root.join("ns");
    to_nerfstudio(&orig, &dst, MaskWay::Folder);
    let plain = dnerf::read_with(&dst, &DatasetOptions::default()).unwrap();
    assert!(plain.points.is_empty() && plain.metres_per_unit.is_some());
    assert!(plain.units().contains("metres"), "{}", plain.units());
    // Points in COLMAP's world, and the axis swap ns-process-data records as applied_transform:
    // (x, y, z) -> (y, x, -z).
    let colmap_pts = [[0.5f64, -0.25, 1.0], [-1.0, 0.0, 0.125]];
    let mut ply = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z\nend_header\n",
        colmap_pts.len()
    );
    for p in colmap_pts {
        ply += &format!("{} {} {}\n", p[0], p[1], p[2]);
    }
    std::fs::write(dst.join("sparse_pc.ply"), ply).unwrap();
    let path = dst.join("transforms.json");
    let mut doc = json_file(&path);
    doc["applied_transform"] = json!([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, -1, 0]]);
    doc["ply_file_path"] = json!("sparse_pc.ply");
    std::fs::write(&path, doc.to_string()).unwrap();
    let ds = dnerf::read_with(&dst, &DatasetOptions::default()).unwrap();
    // A file that came through COLMAP is in arbitrary units.
    assert_eq!(ds.metres_per_unit, None);
    assert!(ds.units().contains("arbitrary"), "{}", ds.units());
    assert_eq!(ds.points.len(), 2);
    for (got, p) in ds.points.iter().zip(colmap_pts) {
        let frames_world = glam::DVec3::new(p[1], p[0], -p[2]);
        let want = ds
            .world
            .point(ds.placement.point(frames_world).as_vec3().to_array());
        let d = glam::Vec3::from(*got).distance(glam::Vec3::from(want));
        assert!(d < 1e-5, "{got:?} vs {want:?}");
    }
    // A malformed transform is named.
    doc["applied_transform"] = json!([[0, 1, 0], [1, 0, 0]]);
    std::fs::write(&path, doc.to_string()).unwrap();
    let e = error_of(&dst, &DatasetOptions::default());
    assert!(e.contains("applied_transform") && e.contains("3x4"), "{e}");
    std::fs::remove_dir_all(&root).unwrap();
}

fn error_of(dir: &Path, o: &DatasetOptions) -> String {
    dnerf::read_with(dir, o).unwrap_err().to_string()
}

#[test]
fn bad_layouts_are_clear_errors() {
    let root = tmp("bad");
    let orig = root.join("dnerf");
    video(&orig, 4, 32);
    let dst = root.join("ns");
    to_nerfstudio(&orig, &dst, MaskWay::Folder);
    let json_path = dst.join("transforms.json");
    let good = std::fs::read_to_string(&json_path).unwrap();
    let edit = |f: &dyn Fn(&mut Value)| {
        let mut v: Value = serde_json::from_str(&good).unwrap();
        f(&mut v);
        std::fs::write(&json_path, v.to_string()).unwrap();
    };
    let d = DatasetOptions::default();
    edit(&|v| v["camera_model"] = json!("EQUIRECTANGULAR"));
    assert!(error_of(&dst, &d).contains("EQUIRECTANGULAR"));
    edit(&|v| v["w"] = json!(64));
    assert!(error_of(&dst, &d).contains("w = 64"));
    edit(&|v| v["camera_model"] = json!(3));
    assert!(error_of(&dst, &d).contains("camera_model"));
    edit(&|v| {
        v["frames"][0].as_object_mut().unwrap().remove("time");
    });
    assert!(error_of(&dst, &d).contains("have a time"));
    edit(&|v| v["test_filenames"] = json!(["images/nope.png"]));
    assert!(error_of(&dst, &d).contains("nope.png"));
    edit(&|v| v["frames"][1]["mask_path"] = json!("masks/absent.png"));
    assert!(error_of(&dst, &d).contains("absent.png"));
    std::fs::write(&json_path, &good).unwrap();
    // A masks folder given but missing a frame's mask names the frame.
    let first = dst.join("masks/train_000.png");
    let saved = std::fs::read(&first).unwrap();
    std::fs::remove_file(&first).unwrap();
    let with_dir = DatasetOptions {
        masks: MaskOptions {
            dir: Some(dst.join("masks")),
            ..MaskOptions::default()
        },
        ..DatasetOptions::default()
    };
    assert!(error_of(&dst, &with_dir).contains("train_000"));
    // No masks at all: the error lists the three ways to give them.
    let masks = dst.join("masks");
    std::fs::rename(&masks, dst.join("elsewhere")).unwrap();
    let e = error_of(&dst, &d);
    assert!(
        e.contains("no alpha channel and no mask") && e.contains("--key") && e.contains("masks/"),
        "{e}"
    );
    std::fs::rename(dst.join("elsewhere"), &masks).unwrap();
    std::fs::write(&first, saved).unwrap();
    // A mask of another size fails when the frames load, naming both files.
    image::GrayImage::new(5, 5).save(&first).unwrap();
    let e = match load(&dst, &recon(), &d, Some(1.0)) {
        Err(e) => {
            let mut text = e.to_string();
            let mut src = std::error::Error::source(&e);
            while let Some(s) = src {
                text += &format!(": {s}");
                src = s.source();
            }
            text
        }
        Ok(_) => panic!("a 5x5 mask for a 32x32 frame loaded"),
    };
    assert!(e.contains("train_000.png") && e.contains("5x5"), "{e}");
    std::fs::remove_dir_all(&root).unwrap();
}

/// The D-NeRF training frames of `src` as a COLMAP model in `dst` (RGB frames in images/,
/// masks in masks/, one PINHOLE camera, text or binary files), its world moved by a rotation,
/// a scale of 3.7 and a shift, as COLMAP's arbitrary world would be.
fn to_colmap(src: &Path, dst: &Path, binary: bool) {
    use glam::{DMat3, DQuat, DVec3};
    std::fs::create_dir_all(dst.join("images")).unwrap();
    std::fs::create_dir_all(dst.join("masks")).unwrap();
    std::fs::create_dir_all(dst.join("sparse/0")).unwrap();
    let t: Value = json_file(&src.join("transforms_train.json"));
    let (turn, scale, shift) = (
        DQuat::from_euler(glam::EulerRot::XYZ, 0.4, -1.1, 0.7),
        3.7,
        DVec3::new(5.0, -2.0, 9.0),
    );
    let mut cams = Vec::new();
    let mut size = (0, 0, 0.0);
    for (i, f) in t["frames"].as_array().unwrap().iter().enumerate() {
        let rel = f["file_path"].as_str().unwrap();
        let img = image::open(src.join(format!("{rel}.png")))
            .unwrap()
            .to_rgba8();
        let (w, h) = img.dimensions();
        let ax = t["camera_angle_x"].as_f64().unwrap();
        size = (w, h, w as f64 / 2.0 / (ax / 2.0).tan());
        let name = format!("frame_{i}.png");
        image::RgbImage::from_fn(w, h, |x, y| {
            let p = img.get_pixel(x, y).0;
            image::Rgb([p[0], p[1], p[2]])
        })
        .save(dst.join("images").join(&name))
        .unwrap();
        image::GrayImage::from_fn(w, h, |x, y| image::Luma([img.get_pixel(x, y).0[3]]))
            .save(dst.join("masks").join(&name))
            .unwrap();
        let rows: Vec<Vec<f64>> = f["transform_matrix"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            })
            .collect();
        let r_gl = DMat3::from_cols_array_2d(&[
            [rows[0][0], rows[1][0], rows[2][0]],
            [rows[0][1], rows[1][1], rows[2][1]],
            [rows[0][2], rows[1][2], rows[2][2]],
        ]);
        let c = DVec3::new(rows[0][3], rows[1][3], rows[2][3]);
        let r_cv =
            DMat3::from_quat(turn) * r_gl * DMat3::from_diagonal(DVec3::new(1.0, -1.0, -1.0));
        let c2 = turn * c * scale + shift;
        let w2c = r_cv.transpose();
        let q = DQuat::from_mat3(&w2c);
        cams.push((name, q, -(w2c * c2)));
    }
    let (w, h, f) = size;
    let model = dst.join("sparse/0");
    if binary {
        let mut b = Vec::new();
        b.extend(1u64.to_le_bytes());
        b.extend(1u32.to_le_bytes());
        b.extend(1i32.to_le_bytes()); // PINHOLE
        b.extend((w as u64).to_le_bytes());
        b.extend((h as u64).to_le_bytes());
        for p in [f, f, w as f64 / 2.0, h as f64 / 2.0] {
            b.extend(p.to_le_bytes());
        }
        std::fs::write(model.join("cameras.bin"), b).unwrap();
        let mut b = Vec::new();
        b.extend((cams.len() as u64).to_le_bytes());
        for (i, (name, q, t)) in cams.iter().enumerate() {
            b.extend((i as u32 + 1).to_le_bytes());
            for v in [q.w, q.x, q.y, q.z, t.x, t.y, t.z] {
                b.extend(v.to_le_bytes());
            }
            b.extend(1u32.to_le_bytes());
            b.extend(name.as_bytes());
            b.push(0);
            b.extend(0u64.to_le_bytes());
        }
        std::fs::write(model.join("images.bin"), b).unwrap();
    } else {
        std::fs::write(
            model.join("cameras.txt"),
            format!(
                "# Camera list\n1 PINHOLE {w} {h} {f} {f} {} {}\n",
                w as f64 / 2.0,
                h as f64 / 2.0
            ),
        )
        .unwrap();
        let mut s = String::from("# Image list\n");
        for (i, (name, q, t)) in cams.iter().enumerate() {
            s += &format!(
                "{} {} {} {} {} {} {} {} 1 {name}\n\n",
                i + 1,
                q.w,
                q.x,
                q.y,
                q.z,
                t.x,
                t.y,
                t.z
            );
        }
        std::fs::write(model.join("images.txt"), s).unwrap();
    }
}

#[test]
fn a_colmap_model_in_an_arbitrary_world_loads_the_same_views_up_to_a_similarity() {
    let root = tmp("colmap");
    let orig = root.join("dnerf");
    video(&orig, 8, 32);
    let base = loaded(&orig, MaskOptions::default());
    for binary in [false, true] {
        let dst = root.join(if binary { "bin" } else { "txt" });
        to_colmap(&orig, &dst, binary);
        let got = loaded(&dst, MaskOptions::default());
        assert_eq!(got.train.len(), base.train.len());
        assert_eq!(got.metres_per_unit, None, "COLMAP's scale is arbitrary");
        let (px, _) = compare(&base.train, &got.train);
        assert!(px <= 1.5 / 255.0, "binary {binary}: views differ by {px}");
        // Intrinsics are the same; poses differ by one similarity: the relative rotations
        // between cameras agree and the centres' distances keep one ratio.
        let r =
            |v: &riggs::recon::data::View| glam::DMat3::from_mat4(v.camera.cam_to_world.as_dmat4());
        let c = |v: &riggs::recon::data::View| v.camera.cam_to_world.w_axis.truncate().as_dvec3();
        let ratio = c(&got.train[0]).distance(c(&got.train[1]))
            / c(&base.train[0]).distance(c(&base.train[1]));
        for i in 0..base.train.len() {
            let (a, b) = (&base.train[i], &got.train[i]);
            assert_eq!((a.camera.fx, a.camera.cx), (b.camera.fx, b.camera.cx));
            for j in 0..base.train.len() {
                let (ra, rb) = (
                    r(a).transpose() * r(&base.train[j]),
                    r(b).transpose() * r(&got.train[j]),
                );
                assert!(
                    (ra - rb).abs().to_cols_array().iter().all(|d| *d < 1e-4),
                    "relative rotation {i}-{j}"
                );
                let (da, db) = (
                    c(a).distance(c(&base.train[j])),
                    c(b).distance(c(&got.train[j])),
                );
                assert!(
                    (db - ratio * da).abs() < 1e-3 * da.max(1e-3),
                    "distance {i}-{j}"
                );
            }
        }
        // The object sits at the origin: the cameras keep their distance to it, scaled.
        let centre = got.train.iter().map(|v| c(v).length()).sum::<f64>() / got.train.len() as f64;
        let orig_centre =
            base.train.iter().map(|v| c(v).length()).sum::<f64>() / base.train.len() as f64;
        assert!(
            (centre / orig_centre - ratio).abs() < 0.1 * ratio,
            "cameras at {centre} vs {orig_centre} x {ratio}"
        );
    }
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn bad_colmap_models_are_clear_errors() {
    let root = tmp("colmap-bad");
    let orig = root.join("dnerf");
    video(&orig, 4, 16);
    let dst = root.join("bin");
    to_colmap(&orig, &dst, true);
    let model = dst.join("sparse/0");
    let cams = std::fs::read(model.join("cameras.bin")).unwrap();
    let imgs = std::fs::read(model.join("images.bin")).unwrap();
    let d = DatasetOptions::default();
    let with = |file: &str, bytes: &[u8]| {
        std::fs::write(model.join(file), bytes).unwrap();
        let e = error_of(&dst, &d);
        std::fs::write(model.join("cameras.bin"), &cams).unwrap();
        std::fs::write(model.join("images.bin"), &imgs).unwrap();
        e
    };
    let mut lying = cams.clone();
    lying[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    assert!(with("cameras.bin", &lying).contains("does not fit"));
    let mut model_id = cams.clone();
    model_id[12..16].copy_from_slice(&99i32.to_le_bytes());
    assert!(with("cameras.bin", &model_id).contains("unknown camera model id 99"));
    let mut fov = cams.clone();
    fov[12..16].copy_from_slice(&7i32.to_le_bytes());
    assert!(with("cameras.bin", &fov).contains("FOV"));
    let mut nan = cams.clone();
    let at = nan.len() - 8;
    nan[at..].copy_from_slice(&f64::NAN.to_le_bytes());
    assert!(with("cameras.bin", &nan).contains("not finite"));
    assert!(with("images.bin", &imgs[..imgs.len() - 5]).contains("ends inside"));
    let mut one = imgs.clone();
    one[..8].copy_from_slice(&1u64.to_le_bytes());
    // Only the first image is registered: the rest of images/ is named.
    let e = with("images.bin", &one[..]);
    assert!(
        e.contains("registered 1 of the 4") && e.contains("frame_1.png"),
        "{e}"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

/// `riggs run` on `data` with `extra` arguments: it must fail, name every needle, and write
/// nothing at `out`.
fn run_fails_cleanly(data: &Path, out: &Path, extra: &[&str], needles: &[&str]) {
    let p = std::process::Command::new(env!("CARGO_BIN_EXE_riggs"))
        .args(["-q", "run"])
        .arg(data)
        .arg("--out")
        .arg(out)
        .args(["--quick", "--iterations", "5", "--finetune", "1"])
        .args(extra)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&p.stderr);
    assert!(!p.status.success(), "{} ran", data.display());
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "{n:?} not in {err}");
    }
    assert!(!out.exists(), "{} was written", out.display());
}

#[test]
fn bad_captures_through_the_cli_exit_non_zero_and_write_nothing() {
    let root = tmp("cli-bad");
    let orig = root.join("dnerf");
    video(&orig, 4, 16);
    let out = root.join("out");
    // nerfstudio: a truncated file, a mask of another size, a mask missing for one frame.
    let ns = root.join("ns");
    to_nerfstudio(&orig, &ns, MaskWay::Folder);
    let json_path = ns.join("transforms.json");
    let good = std::fs::read(&json_path).unwrap();
    std::fs::write(&json_path, &good[..good.len() / 2]).unwrap();
    run_fails_cleanly(&ns, &out, &[], &["transforms.json", "line"]);
    std::fs::write(&json_path, &good).unwrap();
    let mask = ns.join("masks/train_001.png");
    let saved = std::fs::read(&mask).unwrap();
    image::GrayImage::new(7, 3).save(&mask).unwrap();
    run_fails_cleanly(&ns, &out, &[], &["train_001.png", "7x3"]);
    std::fs::remove_file(&mask).unwrap();
    run_fails_cleanly(&ns, &out, &[], &["train_001"]);
    std::fs::write(&mask, saved).unwrap();
    // A key tolerance that keys out nothing, or everything, is refused.
    for t in ["0", "1.5"] {
        run_fails_cleanly(
            &ns,
            &out,
            &["--key", "green", "--key-tolerance", t],
            &["--key-tolerance"],
        );
    }
    // COLMAP: a truncated cameras.bin, and images.bin declaring more images than it holds.
    let cm = root.join("colmap");
    to_colmap(&orig, &cm, true);
    let model = cm.join("sparse/0");
    let cams = std::fs::read(model.join("cameras.bin")).unwrap();
    std::fs::write(model.join("cameras.bin"), &cams[..cams.len() - 3]).unwrap();
    run_fails_cleanly(&cm, &out, &[], &["cameras.bin"]);
    std::fs::write(model.join("cameras.bin"), &cams).unwrap();
    let mut imgs = std::fs::read(model.join("images.bin")).unwrap();
    imgs[..8].copy_from_slice(&1000u64.to_le_bytes());
    std::fs::write(model.join("images.bin"), &imgs).unwrap();
    run_fails_cleanly(&cm, &out, &[], &["images.bin"]);
    std::fs::remove_dir_all(&root).unwrap();
}
