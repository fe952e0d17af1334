//! Every input the fuzzers found (checked in under tests/data/fuzz/TARGET/) and a few crafted
//! ones go through the fuzz targets' own bodies (fuzz/src/lib.rs, included here so the normal
//! suite needs no nightly toolchain): each must end in a clear error that names the file, not
//! a panic, a hang or a huge allocation.

#[path = "../fuzz/src/lib.rs"]
mod targets;

use std::path::Path;

/// Runs `input` through `target`; it must fail with a message that names a scratch file.
fn refused(target: &str, input: &[u8], what: &str) {
    let (_, body) = targets::TARGETS
        .iter()
        .find(|(n, _)| *n == target)
        .unwrap_or_else(|| panic!("no fuzz target {target}"));
    match body(input) {
        Ok(()) => panic!("{target}: {what} was accepted"),
        Err(msg) => assert!(
            msg.contains("riggs-fuzz-"),
            "{target}: {what}: the error does not name the file: {msg}"
        ),
    }
}

#[test]
fn found_inputs_are_clear_errors() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz");
    let mut seen = 0;
    for (name, _) in targets::TARGETS {
        let Ok(dir) = std::fs::read_dir(root.join(name)) else {
            continue;
        };
        for f in dir {
            let p = f.unwrap().path();
            refused(name, &std::fs::read(&p).unwrap(), &p.display().to_string());
            seen += 1;
        }
    }
    eprintln!("{seen} found inputs replayed");
}

#[test]
fn crafted_inputs_are_clear_errors() {
    for (target, input, what) in [
        ("gltf", &b"glTF\x02\x00\x00\x00\xff\xff\xff\xff"[..], "a GLB with a lying length"),
        ("gltf", b"{\"asset\": {\"version\": \"2.0\"}}", "a glTF without a skin"),
        ("gaussian_ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nend_header\n", "a PLY whose count lies"),
        ("mesh_ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n", "a mesh PLY without y, z or faces"),
        ("obj", b"v 0 0 0\nf 1 2 3\n", "an OBJ face past its vertices"),
        ("bvh", b"HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 9999999999 Xposition\n", "a BVH with a huge channel count"),
        ("frame_image", b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0dIHDR\x7f\xff\xff\xff\x7f\xff\xff\xff\x08\x06\x00\x00\x00", "a PNG of 2^31 x 2^31 pixels"),
    ] {
        refused(target, input, what);
    }
    let dataset = targets::pack(&[(
        "transforms_train.json".into(),
        br#"{"camera_angle_x": 0.7, "frames": [{"file_path": "./train/r_000", "time": 0.0, "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]}"#.to_vec(),
    )]);
    refused("dnerf", &dataset, "a dataset whose frame is missing");
    let rig = targets::pack(&[(
        "rig.json".into(),
        br#"{"format": "riggs-rig", "version": 1, "joints": 99999999999}"#.to_vec(),
    )]);
    refused("rig_folder", &rig, "a rig.json with an absurd joint count");
    refused(
        "ground_truth",
        &targets::pack(&[("skeleton.json".into(), b"[".to_vec())]),
        "a truncated ground-truth file",
    );
}
