//! Tests of the glTF reader and sampling: the shared assets' figures and Blender's
//! skinned vertices, and hand-made documents with splats, bad indices and bad bytes.

use super::*;
use std::path::PathBuf;

fn shared(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/gltf")
        .join(name);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipping: {} not found (../shared is absent)", p.display());
        None
    }
}

#[test]
fn shared_assets_have_their_documented_figures() {
    for (name, joints, verts, secs, frames) in [
        ("CesiumMan.glb", 19, 3273, 2.0, 49),
        ("RiggedFigure.glb", 19, 370, 1.25, 31),
        ("RiggedSimple.glb", 2, 96, 2.0417, 50),
        ("SimpleSkin.gltf", 2, 10, 5.5, 133),
    ] {
        let Some(p) = shared(name) else { return };
        let a = read(&p).unwrap();
        assert_eq!(a.asset.joints.len(), joints, "{name}");
        assert_eq!(
            a.asset.mesh.as_ref().unwrap().positions.len(),
            verts,
            "{name}"
        );
        let clip = &a.asset.clips[0];
        let (t0, t1) = clip.range().unwrap();
        assert!(((t1 - t0) - secs).abs() < 1e-3, "{name}: {t0}..{t1}");
        let times = sample_times(clip, 24.0).unwrap();
        assert_eq!(times.len(), frames, "{name}");
        assert_eq!(frame_count(clip, 24.0), frames, "{name}");
        let gt = to_ground_truth(&a.asset, clip, &times).unwrap();
        gt.skeleton.validate().unwrap();
        gt.weights.validate(joints).unwrap();
    }
}

#[test]
fn cesiumman_matches_blender_skinned_vertices() {
    // Blender's evaluated mesh, Z up: glTF (x, y, z) arrives as (x, -z, y).
    let Some(p) = shared("CesiumMan.glb") else {
        return;
    };
    let npy = p
        .parent()
        .unwrap()
        .join("../video/cesiumman/gt/train_vertices.npy");
    let Ok(bytes) = std::fs::read(&npy) else {
        return;
    };
    let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let data: Vec<f32> = bytes[10 + header_len..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let a = read(&p).unwrap();
    let clip = &a.asset.clips[0];
    let v = a.asset.mesh.as_ref().unwrap().positions.len();
    let diag = crate::scene::bbox_diagonal(&a.asset.skinned_mesh(clip, 0.0));
    let mut worst = 0f32;
    for frame in [0usize, 33, 99] {
        let t = frame as f32 / 99.0 * 2.0;
        let ours = a.asset.skinned_mesh(clip, t);
        for (i, q) in ours.iter().enumerate() {
            let b = &data[(frame * v + i) * 3..][..3];
            let d = ((q[0] - b[0]).powi(2) + (-q[2] - b[1]).powi(2) + (q[1] - b[2]).powi(2)).sqrt();
            worst = worst.max(d / diag);
        }
    }
    assert!(worst < 1e-4, "worst {worst} of the diagonal");
}

#[test]
fn splat_primitives_are_skipped_not_refused() {
    let Some(p) = shared("SimpleSkin.gltf") else {
        return;
    };
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    let prim = v["meshes"][0]["primitives"][0].clone();
    let mut splat = serde_json::json!({"mode": 0, "attributes": {"POSITION": prim["attributes"]["POSITION"]},
        "extensions": {"KHR_gaussian_splatting": {"kernel": "ellipse", "colorSpace": "srgb_rec709_display"}}});
    splat["attributes"]["KHR_gaussian_splatting:OPACITY"] = prim["attributes"]["POSITION"].clone();
    v["meshes"][0]["primitives"]
        .as_array_mut()
        .unwrap()
        .push(splat);
    let d = std::env::temp_dir().join(format!("riggs-gltf-splat-{}.gltf", std::process::id()));
    std::fs::write(&d, serde_json::to_vec(&v).unwrap()).unwrap();
    let a = read(&d).unwrap();
    std::fs::remove_file(&d).unwrap();
    assert_eq!(a.asset.mesh.as_ref().unwrap().positions.len(), 10);
    assert!(
        a.notes.iter().any(|n| n.contains("Points")),
        "{:?}",
        a.notes
    );
}

/// A one-triangle skinned glTF (two joints, one rotation clip) as JSON with its buffer
/// inline.
fn triangle_gltf() -> serde_json::Value {
    let mut bin: Vec<u8> = Vec::new();
    for v in [0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
        bin.extend(v.to_le_bytes()); // POSITION, 36 bytes at 0
    }
    bin.extend([0u8, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0]); // JOINTS_0, 12 bytes at 36
    for v in [1f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0] {
        bin.extend(v.to_le_bytes()); // WEIGHTS_0, 48 bytes at 48
    }
    // A quarter turn rounded to four digits, as files store it.
    #[allow(clippy::approx_constant)]
    for v in [0f32, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.7071, 0.7071] {
        bin.extend(v.to_le_bytes()); // key times (8 bytes at 96), rotations (32 at 104)
    }
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(&bin)
    );
    let view = |offset: usize, length: usize| serde_json::json!({"buffer": 0, "byteOffset": offset, "byteLength": length});
    serde_json::json!({
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": bin.len(), "uri": uri}],
        "bufferViews": [view(0, 36), view(36, 12), view(48, 48), view(96, 8), view(104, 32)],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 0.0]},
            {"bufferView": 1, "componentType": 5121, "count": 3, "type": "VEC4"},
            {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC4"},
            {"bufferView": 3, "componentType": 5126, "count": 2, "type": "SCALAR",
             "min": [0.0], "max": [1.0]},
            {"bufferView": 4, "componentType": 5126, "count": 2, "type": "VEC4"}
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2}}]}],
        "nodes": [{"mesh": 0, "skin": 0}, {"children": [2]}, {"translation": [1.0, 0.0, 0.0]}],
        "skins": [{"joints": [1, 2]}],
        "animations": [{"channels": [{"sampler": 0, "target": {"node": 2, "path": "rotation"}}],
                        "samplers": [{"input": 3, "output": 4}]}],
        "scenes": [{"nodes": [0, 1]}],
        "scene": 0
    })
}

#[test]
fn out_of_range_indices_types_and_strides_are_errors_not_panics() {
    let d = std::env::temp_dir().join(format!("riggs-gltf-idx-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let write = |name: &str, v: &serde_json::Value| {
        let p = d.join(name);
        std::fs::write(&p, serde_json::to_vec(v).unwrap()).unwrap();
        p
    };
    let ok = read(&write("ok.gltf", &triangle_gltf())).unwrap();
    assert_eq!((ok.asset.joints.len(), ok.asset.clips.len()), (2, 1));
    let cases: [(&str, serde_json::Value, &str); 6] = [
        (
            "/meshes/0/primitives/0/attributes/POSITION",
            99.into(),
            "attributes.POSITION: index 99",
        ),
        (
            "/animations/0/channels/0/target/node",
            77.into(),
            "target.node: index 77",
        ),
        (
            // On the weights' 48-byte view, so that the size check passes.
            "/accessors/1",
            serde_json::json!({"bufferView": 2, "componentType": 5125, "count": 3, "type": "VEC4"}),
            "JOINTS_0: accessor 1 is Vec4 of U32",
        ),
        (
            "/accessors/4/componentType",
            5125.into(),
            "sampler.output: accessor 4 is Vec4 of U32",
        ),
        (
            "/bufferViews/0/byteStride",
            4.into(),
            "byteStride 4 is less than its 12-byte",
        ),
        (
            "/accessors/0/count",
            (1u64 << 62).into(),
            "runs past the end of its buffer",
        ),
    ];
    for (i, (pointer, bad, needle)) in cases.into_iter().enumerate() {
        let mut v = triangle_gltf();
        let (parent, key) = pointer.rsplit_once('/').unwrap();
        match v.pointer_mut(parent).unwrap() {
            serde_json::Value::Array(a) => a[key.parse::<usize>().unwrap()] = bad,
            o => o[key] = bad,
        }
        let name = format!("case{i}.gltf");
        let e = read(&write(&name, &v)).unwrap_err().to_string();
        assert!(e.contains(&name) && e.contains(needle), "{pointer}: {e}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn bad_files_are_clear_errors() {
    let d = std::env::temp_dir().join(format!("riggs-gltf-bad-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let cases: [(&str, &[u8], &str); 3] = [
        ("trunc.glb", b"glTF\x02\x00\x00\x00", "GLB header"),
        (
            "noskin.gltf",
            br#"{"asset": {"version": "2.0"}}"#,
            "no skin",
        ),
        ("bad.gltf", b"{ not json", "document"),
    ];
    for (name, bytes, needle) in cases {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains(name) && e.contains(needle), "{e}");
    }
    if let Some(src) = shared("CesiumMan.glb") {
        let bytes = std::fs::read(src).unwrap();
        let p = d.join("cut.glb");
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        assert!(read(&p).unwrap_err().to_string().contains("cut.glb"));
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn appearance_reads_back_as_written() {
    // A textured, coloured triangle: normals, UVs, COLOR_0 and the embedded texture return.
    let png = {
        let mut b = Vec::new();
        let img =
            image::RgbImage::from_fn(4, 2, |x, y| image::Rgb([x as u8 * 60, y as u8 * 90, 7]));
        image::DynamicImage::ImageRgb8(img)
            .write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png)
            .unwrap();
        b
    };
    let mut a = riggs_exporters::SkinnedAsset {
        name: "tri".into(),
        joints: vec![riggs_exporters::Joint {
            name: "root".into(),
            parent: None,
            rest: riggs_exporters::Trs::default(),
        }],
        inverse_binds: Vec::new(),
        mesh: Some(riggs_exporters::ProxyMesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            indices: vec![0, 1, 2],
            influences: riggs_exporters::Influences {
                k: 1,
                joints: vec![0; 3],
                weights: vec![1.0; 3],
            },
            normals: vec![[0.0, 0.0, 1.0]; 3],
            uvs: vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
            colors: vec![[0.5, 0.25, 1.0]; 3],
            material: Some(riggs_exporters::Material {
                name: "skin".into(),
                base_color_png: png.clone(),
                base_color_over_vertex_png: png.clone(),
                texture_size: 4,
                roughness: 0.75,
                metallic: 0.0,
            }),
            ..Default::default()
        }),
        splats: None,
        clips: Vec::new(),
    };
    a.inverse_binds = a.inverse_binds_from_rest();
    let bytes = riggs_exporters::write_glb(&a, &Default::default()).unwrap();
    let p = std::env::temp_dir().join(format!("riggs-gltf-look-{}.glb", std::process::id()));
    std::fs::write(&p, bytes).unwrap();
    let back = read(&p).unwrap().asset.mesh.unwrap();
    std::fs::remove_file(&p).unwrap();
    let mesh = a.mesh.unwrap();
    assert_eq!(back.normals, mesh.normals);
    assert_eq!(back.uvs, mesh.uvs);
    for (b, m) in back.colors.iter().zip(&mesh.colors) {
        assert!((0..3).all(|i| (b[i] - m[i]).abs() < 1e-6), "{b:?} vs {m:?}");
    }
    let mat = back.material.unwrap();
    // glTF's texture is the one over COLOR_0; USD's true-colour texture is not in the file.
    assert_eq!(mat.base_color_over_vertex_png, png);
    assert!(mat.base_color_png.is_empty());
    assert_eq!(
        (mat.name.as_str(), mat.texture_size, mat.roughness),
        ("skin", 4, 0.75)
    );
}
