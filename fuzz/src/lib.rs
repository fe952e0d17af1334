//! The bodies of riggs' fuzz targets, one per reader. Each writes the fuzzer's bytes where the
//! CLI would find a user's file (a temporary file or folder) and calls the same public entry
//! point the CLI calls. A body returns the reader's error message, so the regression tests in
//! `tests/fuzz_regressions.rs` (which include this file) can assert a clear error; under
//! libFuzzer only panics, hangs and allocations past the limits count.
//!
//! Folder formats (D-NeRF datasets, ground-truth and rig folders) take a small archive: repeated
//! `name NUL length(u32 LE) bytes` records; [`pack`] writes one, as tools/fuzz_pack.py does for
//! the seed folders.

use std::path::PathBuf;

use riggs::io::{load_motion, LoadOptions};

/// A scratch folder of this process and thread, emptied before each input.
fn scratch() -> PathBuf {
    let id = format!("{:?}", std::thread::current().id());
    let id: String = id.chars().filter(char::is_ascii_digit).collect();
    let d = std::env::temp_dir().join(format!("riggs-fuzz-{}-{id}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("the temporary folder is writable");
    d
}

/// Writes `data` to `name` in a fresh scratch folder; returns the file's path.
fn file(name: &str, data: &[u8]) -> PathBuf {
    let p = scratch().join(name);
    std::fs::write(&p, data).expect("the temporary folder is writable");
    p
}

/// Packs `(name, bytes)` files into one fuzz input for a folder target.
pub fn pack(files: &[(String, Vec<u8>)]) -> Vec<u8> {
    let mut out = Vec::new();
    for (name, bytes) in files {
        out.extend_from_slice(name.as_bytes());
        out.push(0);
        out.extend_from_slice(&(bytes.len() as u32).to_le_bytes());
        out.extend_from_slice(bytes);
    }
    out
}

/// A file name the archive may create: relative, at most two levels, plain characters.
fn safe_name(name: &str) -> bool {
    let parts: Vec<&str> = name.split('/').collect();
    !name.is_empty()
        && parts.len() <= 2
        && parts.iter().all(|p| {
            !p.is_empty()
                && *p != "."
                && *p != ".."
                && p.bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b))
        })
}

/// Unpacks an archive into a fresh scratch folder (records past the end are cut short, bad
/// names skipped) and returns the folder.
fn folder(mut data: &[u8]) -> PathBuf {
    let d = scratch();
    while let Some(nul) = data.iter().position(|&b| b == 0) {
        let name = String::from_utf8_lossy(&data[..nul]).into_owned();
        data = &data[nul + 1..];
        let Some(len) = data.get(..4) else { break };
        let len = u32::from_le_bytes([len[0], len[1], len[2], len[3]]) as usize;
        data = &data[4..];
        let body = &data[..len.min(data.len())];
        data = &data[body.len()..];
        if safe_name(&name) {
            let p = d.join(&name);
            if let Some(parent) = p.parent() {
                let _ = std::fs::create_dir_all(parent);
            }
            let _ = std::fs::write(&p, body);
        }
    }
    d
}

/// The message of a reader's result, for the regression tests.
fn outcome<T, E: std::fmt::Display>(r: Result<T, E>) -> Result<(), String> {
    r.map(|_| ()).map_err(|e| e.to_string())
}

/// A skinned glTF (`riggs rig IN.gltf`) or GLB (by its magic), sampled at 24 fps.
pub fn gltf(data: &[u8]) -> Result<(), String> {
    let name = if data.starts_with(b"glTF") {
        "in.glb"
    } else {
        "in.gltf"
    };
    outcome(load_motion(&file(name, data), &LoadOptions::default()))
}

/// A single Gaussian PLY (`riggs rig IN.ply`).
pub fn gaussian_ply(data: &[u8]) -> Result<(), String> {
    outcome(load_motion(&file("in.ply", data), &LoadOptions::default()))
}

/// Writes `data` as two frames of a mesh sequence and reads the folder (`riggs rig DIR`).
fn mesh_frames(data: &[u8], ext: &str) -> Result<(), String> {
    let d = scratch();
    for k in 0..2 {
        std::fs::write(d.join(format!("frame_{k:03}.{ext}")), data)
            .expect("the temporary folder is writable");
    }
    outcome(load_motion(&d, &LoadOptions::default()))
}

/// A mesh PLY frame (two identical frames of a sequence).
pub fn mesh_ply(data: &[u8]) -> Result<(), String> {
    mesh_frames(data, "ply")
}

/// An OBJ frame (two identical frames of a sequence).
pub fn obj(data: &[u8]) -> Result<(), String> {
    mesh_frames(data, "obj")
}

/// A BVH motion capture (`riggs info IN.bvh`, the walker's source).
pub fn bvh(data: &[u8]) -> Result<(), String> {
    outcome(riggs::io::bvh::read(&file("in.bvh", data)))
}

/// A D-NeRF or nerfstudio dataset folder, loaded as `riggs run --quick` loads it (cameras,
/// the up axis, every frame decoded and scaled).
pub fn dnerf(data: &[u8]) -> Result<(), String> {
    use riggs::pipeline::{load, Preset, ReconConfig};
    let d = folder(data);
    let cfg = ReconConfig::preset(Preset::Quick);
    outcome(load(&d, &cfg, &Default::default(), None))
}

/// A nerfstudio `transforms.json` (the bytes) beside one 4x4 RGB frame `images/a.png`, its
/// mask `masks/a.png` and a second mask `masks/b.png`, loaded as `riggs run` loads a dataset.
pub fn nerfstudio(data: &[u8]) -> Result<(), String> {
    use riggs::pipeline::{load, Preset, ReconConfig};
    let d = scratch();
    for sub in ["images", "masks"] {
        std::fs::create_dir_all(d.join(sub)).expect("the temporary folder is writable");
    }
    let save = |img: image::DynamicImage, rel: &str| {
        img.save(d.join(rel))
            .expect("the temporary folder is writable")
    };
    save(
        image::RgbImage::from_pixel(4, 4, image::Rgb([200, 40, 40])).into(),
        "images/a.png",
    );
    save(
        image::GrayImage::from_fn(4, 4, |x, _| image::Luma([if x < 2 { 255 } else { 0 }])).into(),
        "masks/a.png",
    );
    save(image::GrayImage::new(3, 3).into(), "masks/b.png");
    // Sparse points for `ply_file_path` (read through `applied_transform`).
    std::fs::write(
        d.join("points.ply"),
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 2 3\n",
    )
    .expect("the temporary folder is writable");
    std::fs::write(d.join("transforms.json"), data).expect("the temporary folder is writable");
    let cfg = ReconConfig::preset(Preset::Quick);
    outcome(load(&d, &cfg, &Default::default(), None))
}

/// A ground-truth folder (`riggs rig GT`, `riggs eval --gt GT`).
pub fn ground_truth(data: &[u8]) -> Result<(), String> {
    outcome(load_motion(&folder(data), &LoadOptions::default()))
}

/// A rig folder as `riggs export RIG` reads it.
pub fn rig_folder(data: &[u8]) -> Result<(), String> {
    let proxy = riggs::asset::proxy::ProxyOptions::default();
    outcome(riggs::asset::report::load_input(&folder(data), &proxy))
}

/// A video frame (PNG, or anything the image crate guesses) as the dataset loader decodes it.
pub fn frame_image(data: &[u8]) -> Result<(), String> {
    outcome(riggs::io::dnerf::load_image(&file("r_000.png", data)))
}

/// A COLMAP model (an archive of `sparse/cameras.bin|txt`, `sparse/images.bin|txt`, ...)
/// beside two 4x4 RGB frames `images/frame_0.png`, `images/frame_1.png` and their masks.
pub fn colmap(data: &[u8]) -> Result<(), String> {
    use riggs::pipeline::{load, Preset, ReconConfig};
    let d = folder(data);
    for sub in ["images", "masks"] {
        // The archive may have made a file of that name (a harness finding, not riggs').
        if d.join(sub).is_file() {
            std::fs::remove_file(d.join(sub)).expect("the temporary folder is writable");
        }
        std::fs::create_dir_all(d.join(sub)).expect("the temporary folder is writable");
    }
    for k in 0..2 {
        let rgb = image::RgbImage::from_pixel(4, 4, image::Rgb([30, 90 * k as u8, 200]));
        let mask =
            image::GrayImage::from_fn(4, 4, |x, y| image::Luma([if x + y < 5 { 255 } else { 0 }]));
        rgb.save(d.join(format!("images/frame_{k}.png")))
            .expect("the temporary folder is writable");
        mask.save(d.join(format!("masks/frame_{k}.png")))
            .expect("the temporary folder is writable");
    }
    let cfg = ReconConfig::preset(Preset::Quick);
    outcome(load(&d, &cfg, &Default::default(), None))
}

/// Every target by name, for the regression tests and tools.
pub const TARGETS: &[(&str, fn(&[u8]) -> Result<(), String>)] = &[
    ("gltf", gltf),
    ("gaussian_ply", gaussian_ply),
    ("mesh_ply", mesh_ply),
    ("obj", obj),
    ("bvh", bvh),
    ("dnerf", dnerf),
    ("nerfstudio", nerfstudio),
    ("colmap", colmap),
    ("ground_truth", ground_truth),
    ("rig_folder", rig_folder),
    ("frame_image", frame_image),
];
