//! Bad input through the real binary: each case must exit non-zero with an error that
//! names the file and the problem, and must never panic.

use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("riggs-cli-bad-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn fails_with(args: &[&str], needles: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_riggs"))
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} succeeded");
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: {n:?} not in {err}");
    }
}

fn info_fails(path: &Path, needles: &[&str]) {
    let p = path.to_string_lossy().into_owned();
    fails_with(&["info", &p], needles);
}

#[test]
fn malformed_and_truncated_files() {
    let d = scratch("files");
    let cases: [(&str, &[u8], &str); 8] = [
        ("broken.gltf", b"{\"asset\": ", "broken.gltf"),
        ("trunc.glb", b"glTF\x02\x00\x00\x00\x40\x00\x00\x00", "trunc.glb"),
        ("walk.bvh", b"HIERARCHY\nROOT Hips\n{\n OFFSET 0 0\n", "walk.bvh"),
        ("bad.bvh", b"HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n1 2 x\n", "line"),
        ("huge.bvh", b"HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 1 Xposition\n}\nMOTION\nFrames: 999999999999\nFrame Time: 0.1\n", "huge.bvh"),
        ("g.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty float x\nend_header\n", "ends early"),
        ("huge.ply", b"ply\nformat ascii 1.0\nelement vertex 4000000000000\nproperty float x\nend_header\n", "accepted"),
        ("notply.ply", b"hello", "end_header"),
    ];
    for (name, bytes, needle) in cases {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        info_fails(&p, &[name, needle]);
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn missing_paths_and_unknown_types() {
    info_fails(Path::new("/nonexistent/riggs/x.glb"), &["x.glb"]);
    let d = scratch("types");
    let p = d.join("notes.txt");
    std::fs::write(&p, "x").unwrap();
    info_fails(&p, &["notes.txt", "unknown file type"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn mesh_sequence_topology_and_nan() {
    let d = scratch("meshseq");
    std::fs::write(d.join("f1.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    std::fs::write(
        d.join("f2.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\n",
    )
    .unwrap();
    info_fails(&d, &["f2.obj", "differ"]);
    std::fs::write(d.join("f2.obj"), "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    info_fails(&d, &["f2.obj", "NaN"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn dataset_problems() {
    let d = scratch("dnerf");
    std::fs::create_dir_all(d.join("train")).unwrap();
    let m = "[[1,0,0,0],[0,1,0,0],[0,0,1,3],[0,0,0,1]]";
    std::fs::write(d.join("transforms_train.json"), format!(r#"{{"camera_angle_x": 0.7, "frames": [{{"file_path": "../../../etc/hosts", "time": 0, "transform_matrix": {m}}}]}}"#)).unwrap();
    info_fails(&d, &["transforms_train.json", "leaves the dataset"]);
    std::fs::write(
        d.join("transforms_train.json"),
        "{\"camera_angle_x\": 0.7, \"frames\": [",
    )
    .unwrap();
    info_fails(&d, &["transforms_train.json", "line 1"]);
    std::fs::write(d.join("train/r_000.png"), b"\x89PNG\r\n\x1a\n\0\0").unwrap();
    std::fs::write(d.join("transforms_train.json"), format!(r#"{{"camera_angle_x": 0.7, "frames": [{{"file_path": "./train/r_000", "time": 0, "transform_matrix": {m}}}]}}"#)).unwrap();
    info_fails(&d, &["r_000.png"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn sample_refuses_bad_arguments_and_writes_nothing() {
    let d = scratch("sample");
    let out = d.join("gt");
    let o = out.to_string_lossy().into_owned();
    fails_with(&["sample", "/nonexistent/a.glb", "--out", &o], &["a.glb"]);
    fails_with(
        &["sample", "/nonexistent/a.glb", "--fps", "0", "--out", &o],
        &["--fps"],
    );
    assert!(!out.exists());
    std::fs::remove_dir_all(&d).unwrap();
}
