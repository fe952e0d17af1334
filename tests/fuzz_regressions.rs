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
    // A valid skinned GLB whose channel path is misspelt (same length, so the chunk sizes
    // hold): the gltf crate does not validate paths and unwrapped it (a fuzz finding).
    let glb = skinned_glb();
    let bad = respelt(&glb, b"\"path\":\"rotation\"", b"\"path\":\"rotatiox\"");
    assert_eq!(targets::gltf(&glb), Ok(()), "the unpatched file reads");
    refused("gltf", &bad, "a channel whose path is not a property");
    // An embedded texture whose image lost its mimeType (same length, so the chunk sizes
    // hold): the gltf crate's Image::source unwrapped it (a fuzz finding). The asset reads, its
    // texture skipped with a note.
    let mut png = Vec::new();
    image::RgbaImage::from_pixel(2, 2, image::Rgba([200, 40, 40, 255]))
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let textured = skinned_glb_with(Some(riggs_exporters::Material {
        name: "skin".into(),
        base_color_png: png,
        texture_size: 2,
        ..Default::default()
    }));
    let bad = respelt(&textured, b"\"mimeType\"", b"\"mimeTypx\"");
    let dir = std::env::temp_dir().join(format!("riggs-texture-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, bytes, textured) in [("good.glb", &textured, true), ("bad.glb", &bad, false)] {
        std::fs::write(dir.join(name), bytes).unwrap();
        let g = riggs::io::gltf::read(&dir.join(name)).expect("the asset reads");
        let m = g.asset.mesh.as_ref().and_then(|m| m.material.as_ref());
        assert_eq!(
            m.is_some_and(|m| !m.base_color_png.is_empty()),
            textured,
            "{name}"
        );
        assert_eq!(
            g.notes.iter().any(|n| n.contains("mimeType")),
            !textured,
            "{name}: {:?}",
            g.notes
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
    let dataset = targets::pack(&[(
        "transforms_train.json".into(),
        br#"{"camera_angle_x": 0.7, "frames": [{"file_path": "./train/r_000", "time": 0.0, "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]}"#.to_vec(),
    )]);
    refused("dnerf", &dataset, "a dataset whose frame is missing");
    // The nerfstudio target's folder: one 4x4 RGB frame, a matching mask and a 3x3 one; two
    // cameras looking at the origin, so that the reader can place the object.
    let frame = |extra: &str| {
        format!(
            r#"{{"fl_x": 4, "camera_model": "OPENCV", "k1": 0.1, "frames": [{{"file_path": "images/a.png", {extra} "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,3],[0,0,0,1]]}},
              {{"file_path": "images/a.png", "mask_path": "masks/a.png", "transform_matrix": [[0,0,1,3],[0,1,0,0],[-1,0,0,0],[0,0,0,1]]}}]}}"#
        )
    };
    assert_eq!(
        targets::nerfstudio(frame(r#""mask_path": "masks/a.png","#).as_bytes()),
        Ok(()),
        "the well-formed file loads"
    );
    refused(
        "nerfstudio",
        frame(r#""mask_path": "masks/b.png","#).as_bytes(),
        "a mask of another size",
    );
    refused(
        "nerfstudio",
        frame(r#""mask_path": "../masks/a.png","#).as_bytes(),
        "a mask outside the dataset",
    );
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

/// `bytes` with the first `from` replaced by `to`, of the same length so that a GLB's chunk
/// sizes still hold; `from` must be there.
fn respelt(bytes: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    assert_eq!(from.len(), to.len());
    let at = bytes
        .windows(from.len())
        .position(|w| w == from)
        .unwrap_or_else(|| panic!("{} is not in the file", String::from_utf8_lossy(from)));
    let mut out = bytes.to_vec();
    out[at..at + to.len()].copy_from_slice(to);
    out
}

/// A two-joint skinned triangle with a rotation clip, as riggs writes it.
fn skinned_glb() -> Vec<u8> {
    skinned_glb_with(None)
}

/// `skinned_glb` with `material` on its triangle.
fn skinned_glb_with(material: Option<riggs_exporters::Material>) -> Vec<u8> {
    use riggs_exporters::{
        write_glb, Channel, ChannelValues, Clip, Influences, Joint, ProxyMesh, SkinnedAsset, Trs,
    };
    let joint = |name: &str, parent| Joint {
        name: name.into(),
        parent,
        rest: Trs::default(),
    };
    let mut a = SkinnedAsset {
        name: "tri".into(),
        joints: vec![joint("root", None), joint("tip", Some(0))],
        mesh: Some(ProxyMesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            indices: vec![0, 1, 2],
            uvs: if material.is_some() {
                vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]
            } else {
                Vec::new()
            },
            material,
            influences: Influences {
                k: 1,
                joints: vec![0, 1, 1],
                weights: vec![1.0; 3],
            },
            ..Default::default()
        }),
        clips: vec![Clip {
            name: "turn".into(),
            channels: vec![Channel {
                joint: 1,
                times: vec![0.0, 1.0],
                values: ChannelValues::Rotation(vec![[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.6, 0.8]]),
            }],
            morph_weights: None,
        }],
        ..Default::default()
    };
    a.inverse_binds = a.inverse_binds_from_rest();
    write_glb(&a, &Default::default()).expect("a valid asset")
}
