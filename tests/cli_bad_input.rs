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

fn succeeds(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_riggs"))
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{args:?}: {err}");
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
    // A valid two-frame folder with bad rigging settings.
    std::fs::write(d.join("f2.obj"), "v 0 0 0\nv 1 0 0\nv 0 1.5 0\nf 1 2 3\n").unwrap();
    let (dir, out) = (
        d.to_string_lossy(),
        d.join("rig").to_string_lossy().into_owned(),
    );
    fails_with(
        &["rig", &dir, "--out", &out, "--fps", "0"],
        &["frame rate", "not a positive number"],
    );
    fails_with(
        &["rig", &dir, "--out", &out, "--pose-smooth=-1"],
        &["--pose-smooth -1"],
    );
    fails_with(
        &["rig", &dir, "--out", &out, "--pose-smooth=nan"],
        &["--pose-smooth NaN"],
    );
    succeeds(&["rig", &dir, "--out", &out, "--pose-smooth", "1e-2", "-q"]);
    assert!(d.join("rig/rig.json").is_file());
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

/// A quarter turn's quaternion component rounded to four digits, as files store it.
#[allow(clippy::approx_constant)]
const QUARTER_TURN: f32 = 0.7071;

/// A skinned, animated triangle as .gltf JSON with an embedded buffer; `edit` breaks it.
/// Accessors: 0 POSITION, 1 JOINTS_0, 2 WEIGHTS_0, 3 inverse binds, 4 key times, 5 rotations.
fn triangle_gltf(
    inverse_binds: [[f32; 16]; 2],
    last_key: f32,
    edit: impl FnOnce(&mut serde_json::Value),
) -> String {
    use base64::Engine;
    let f = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let blobs: Vec<Vec<u8>> = vec![
        f(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]),
        [0u16, 1, 0, 0, 0, 1, 0, 0, 1, 0, 0, 0]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect(),
        f(&[0.5, 0.5, 0.0, 0.0, 0.5, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
        f(&inverse_binds.concat()),
        f(&[0.0, last_key]),
        f(&[0.0, 0.0, 0.0, 1.0, 0.0, QUARTER_TURN, 0.0, QUARTER_TURN]),
    ];
    let mut views = Vec::new();
    let mut off = 0;
    for b in &blobs {
        views.push(serde_json::json!({"buffer": 0, "byteOffset": off, "byteLength": b.len()}));
        off += b.len();
    }
    let data = blobs.concat();
    let mut g = serde_json::json!({
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": data.len(), "uri": format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&data))}],
        "bufferViews": views,
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5123, "count": 3, "type": "VEC4"},
            {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC4"},
            {"bufferView": 3, "componentType": 5126, "count": 2, "type": "MAT4"},
            {"bufferView": 4, "componentType": 5126, "count": 2, "type": "SCALAR", "min": [0], "max": [last_key]},
            {"bufferView": 5, "componentType": 5126, "count": 2, "type": "VEC4"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2}}]}],
        "nodes": [{"mesh": 0, "skin": 0}, {"name": "root", "children": [2]}, {"name": "tip", "translation": [1, 0, 0]}],
        "skins": [{"joints": [1, 2], "inverseBindMatrices": 3}],
        "animations": [{"channels": [{"sampler": 0, "target": {"node": 2, "path": "rotation"}}], "samplers": [{"input": 4, "output": 5}]}],
        "scenes": [{"nodes": [0, 1]}]
    });
    edit(&mut g);
    g.to_string()
}

const IDENTITY: [f32; 16] = [
    1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
];
const TIP_BIND: [f32; 16] = [
    1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., -1., 0., 0., 1.,
];

#[test]
fn broken_gltf_structure_and_animation() {
    let d = scratch("gltf");
    let ok = triangle_gltf([IDENTITY, TIP_BIND], 1.0, |_| {});
    std::fs::write(d.join("ok.gltf"), &ok).unwrap();
    succeeds(&["info", &d.join("ok.gltf").to_string_lossy()]);
    type Edit = fn(&mut serde_json::Value);
    let cases: [(&str, Edit, &str); 5] = [
        // A cycle above the joints made the reader walk up forever.
        (
            "cycle.gltf",
            |g| {
                g["nodes"][2]["children"] = serde_json::json!([1]);
            },
            "cycle",
        ),
        (
            "twoparents.gltf",
            |g| {
                g["nodes"]
                    .as_array_mut()
                    .unwrap()
                    .push(serde_json::json!({"children": [2]}));
            },
            "already a child",
        ),
        (
            "dupjoint.gltf",
            |g| g["skins"][0]["joints"] = serde_json::json!([1, 1]),
            "listed twice",
        ),
        // CUBICSPLINE needs three outputs per key; two panicked on indexing.
        (
            "cubic.gltf",
            |g| {
                g["animations"][0]["samplers"][0]["interpolation"] = "CUBICSPLINE".into();
            },
            "needs 3 per key",
        ),
        // One output for two keys was padded with identity rotations.
        (
            "short.gltf",
            |g| g["accessors"][5]["count"] = 1.into(),
            "1 values for 2 key times",
        ),
    ];
    for (name, edit, needle) in cases {
        let p = d.join(name);
        std::fs::write(&p, triangle_gltf([IDENTITY, TIP_BIND], 1.0, edit)).unwrap();
        info_fails(&p, &[name, needle]);
    }
    // A zero inverse bind has no rest pose: refused at read, naming the input.
    let p = d.join("singular.gltf");
    std::fs::write(&p, triangle_gltf([[0.0; 16], TIP_BIND], 1.0, |_| {})).unwrap();
    info_fails(&p, &["singular.gltf", "inverseBindMatrices[0]", "singular"]);
    // A clip of 1e9 seconds aborted on allocation when sampled.
    let p = d.join("long.gltf");
    std::fs::write(&p, triangle_gltf([IDENTITY, TIP_BIND], 1e9, |_| {})).unwrap();
    let gt = d.join("gt").to_string_lossy().into_owned();
    fails_with(
        &["sample", &p.to_string_lossy(), "--out", &gt],
        &["long.gltf", "frames", "accepted"],
    );
    assert!(!d.join("gt").exists());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn ply_faces_with_nan_or_fractional_indices() {
    let d = scratch("plyidx");
    for (i, idx) in ["nan 1 2", "0 1.5 2"].iter().enumerate() {
        let dir = d.join(format!("seq{i}"));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("f1.ply"),
            format!("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 {idx}\n"),
        )
        .unwrap();
        info_fails(&dir, &["f1.ply", "face 0", "not a whole number"]);
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn ground_truth_times_and_unreadable_split_files() {
    let d = scratch("gt");
    let data = d.join("ds");
    let ds = data.to_string_lossy().into_owned();
    succeeds(&[
        "-q",
        "synth",
        "--creature",
        "snake",
        "--frames",
        "3",
        "--size",
        "16",
        "--samples",
        "1",
        "--out",
        &ds,
    ]);
    let gt = data.join("gt");
    let jp = gt.join("ground_truth.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&jp).unwrap()).unwrap();
    v["times"][1] = v["times"][0].clone();
    std::fs::write(&jp, v.to_string()).unwrap();
    info_fails(
        &gt,
        &["ground_truth.json", "times[1]", "strictly increasing"],
    );
    // A split file that is a folder is reported, not skipped for a mesh-frame search.
    std::fs::remove_file(data.join("transforms_train.json")).unwrap();
    std::fs::create_dir(data.join("transforms_train.json")).unwrap();
    info_fails(&data, &["transforms_train.json"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn walker_bvh_without_motion_names_the_file() {
    let d = scratch("walker");
    let bvh = d.join("still.bvh");
    std::fs::write(&bvh, "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 1 Zrotation\n}\nMOTION\nFrames: 0\nFrame Time: 0.5\n").unwrap();
    let out = d.join("out").to_string_lossy().into_owned();
    fails_with(
        &[
            "synth",
            "--creature",
            "walker",
            "--bvh",
            &bvh.to_string_lossy(),
            "--out",
            &out,
        ],
        &["still.bvh", "moving frame"],
    );
    std::fs::remove_dir_all(&d).unwrap();
}
