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

/// A two-joint arm (the second joint turning about Z and the root sliding) with splats of
/// SH degree 1 bound to one joint or blended between both.
fn splat_arm(blended: bool) -> riggs_exporters::SkinnedAsset {
    use riggs_exporters::{Channel, ChannelValues, Clip, Influences, Joint, Splats, Trs};
    let n = 10;
    let joints = vec![
        Joint {
            name: "root".into(),
            parent: None,
            rest: Trs::default(),
        },
        Joint {
            name: "elbow".into(),
            parent: Some(0),
            // A turned rest pose, so the file's joint-local splats are turned too.
            rest: Trs {
                translation: [0.0, 1.0, 0.0],
                rotation: [0.24740396, 0.0, 0.0, 0.968_912_4],
                scale: [1.0; 3],
            },
        },
    ];
    let times: Vec<f32> = (0..5).map(|i| i as f32 * 0.25).collect();
    let turn = times
        .iter()
        .map(|t| {
            let (h, x) = (0.6 * t, 0.24740396f32);
            let q = glam::Quat::from_xyzw(x, 0.0, 0.0, (1.0 - x * x).sqrt())
                * glam::Quat::from_xyzw(0.0, 0.0, h.sin(), h.cos());
            q.to_array()
        })
        .collect();
    let mut a = riggs_exporters::SkinnedAsset {
        name: "arm".into(),
        joints,
        inverse_binds: Vec::new(),
        mesh: Some(riggs_exporters::ProxyMesh {
            positions: vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 2.0, 0.0]],
            indices: vec![0, 1, 2],
            influences: Influences {
                k: 1,
                joints: vec![0, 0, 1],
                weights: vec![1.0; 3],
            },
            ..Default::default()
        }),
        splats: Some(Splats {
            positions: (0..n).map(|i| [0.05, 0.2 * i as f32, -0.1]).collect(),
            rotations: vec![[0.0, 0.38268343, 0.0, 0.9238795]; n],
            scales: vec![[0.05, 0.1, 0.02]; n],
            opacities: (0..n).map(|i| 0.1 + 0.08 * i as f32).collect(),
            sh_degree: 1,
            sh: (0..n * 4)
                .map(|i| [0.1 * (i % 4) as f32, 0.5, -0.3])
                .collect(),
            influences: Influences {
                k: 2,
                joints: (0..n)
                    .flat_map(|i| if i < n / 2 { [0, 1] } else { [1, 0] })
                    .collect(),
                weights: (0..n)
                    .flat_map(|_| if blended { [0.7, 0.3] } else { [1.0, 0.0] })
                    .collect(),
            },
        }),
        clips: vec![Clip {
            name: "bend".into(),
            channels: vec![
                Channel {
                    joint: 1,
                    times: times.clone(),
                    values: ChannelValues::Rotation(turn),
                },
                Channel {
                    joint: 0,
                    times: times.clone(),
                    values: ChannelValues::Translation(
                        times.iter().map(|t| [0.4 * t, 0.0, 0.0]).collect(),
                    ),
                },
            ],
            morph_weights: None,
        }],
    };
    a.inverse_binds = a.inverse_binds_from_rest();
    a
}

#[test]
fn splats_read_back_and_pose_as_written_in_both_layouts() {
    use riggs_exporters::{ExportOptions, SplatLayout};
    for (layout, blended) in [
        (SplatLayout::Rigid, true),
        (SplatLayout::Skinned, true),
        (SplatLayout::Skinned, false),
    ] {
        let a = splat_arm(blended);
        let opts = ExportOptions {
            splats: layout,
            ..Default::default()
        };
        let want = riggs_exporters::as_written(&a, &opts);
        let p = std::env::temp_dir().join(format!(
            "riggs-gltf-splats-{}-{layout:?}-{blended}.glb",
            std::process::id()
        ));
        std::fs::write(&p, riggs_exporters::write_glb(&a, &opts).unwrap()).unwrap();
        let back = read(&p).unwrap();
        std::fs::remove_file(&p).unwrap();
        let s = back.asset.splats.as_ref().expect("the splats read back");
        assert_eq!((s.positions.len(), s.sh_degree), (10, 1), "{layout:?}");
        for t in [0.0, 0.37, 1.0] {
            let got = back.asset.posed_splats(&back.asset.clips[0], t).unwrap();
            let exp = want.posed_splats(&want.clips[0], t).unwrap();
            // Rigid splats are grouped by joint in the file: match them by opacity.
            for (i, o) in exp.opacities.iter().enumerate() {
                let j = got
                    .opacities
                    .iter()
                    .position(|x| (x - o).abs() < 1e-6)
                    .unwrap();
                let close = |a: &[f32], b: &[f32], what: &str| {
                    let d = a
                        .iter()
                        .zip(b)
                        .map(|(x, y)| (x - y).abs())
                        .fold(0.0, f32::max);
                    assert!(
                        d < 1e-5,
                        "{layout:?} t={t} splat {i} {what}: {a:?} vs {b:?}"
                    );
                };
                close(&got.positions[j], &exp.positions[i], "position");
                close(&got.scales[j], &exp.scales[i], "scale");
                let (q, r) = (got.rotations[j], exp.rotations[i]);
                let dot: f32 = q.iter().zip(&r).map(|(x, y)| x * y).sum();
                assert!(
                    dot.abs() > 1.0 - 1e-5,
                    "{layout:?} t={t} splat {i}: {q:?} vs {r:?}"
                );
                close(
                    got.sh[j * 4..j * 4 + 4].as_flattened(),
                    exp.sh[i * 4..i * 4 + 4].as_flattened(),
                    "sh",
                );
            }
        }
    }
}

#[test]
fn splats_under_a_scaled_root_and_without_a_joint() {
    use riggs_exporters::ExportOptions;
    // A 2x root scale is folded into the root joint, so the splats pose at twice the size.
    let a = splat_arm(false);
    let opts = ExportOptions {
        scale: 2.0,
        ..Default::default()
    };
    let want = riggs_exporters::as_written(&a, &ExportOptions::default());
    let p = std::env::temp_dir().join(format!("riggs-gltf-splats-x2-{}.glb", std::process::id()));
    std::fs::write(&p, riggs_exporters::write_glb(&a, &opts).unwrap()).unwrap();
    let back = read(&p).unwrap();
    let got = back.asset.posed_splats(&back.asset.clips[0], 0.5).unwrap();
    let exp = want.posed_splats(&want.clips[0], 0.5).unwrap();
    let mut got_p: Vec<[f32; 3]> = got.positions.clone();
    let mut exp_p: Vec<[f32; 3]> = exp.positions.iter().map(|p| p.map(|v| 2.0 * v)).collect();
    for v in [&mut got_p, &mut exp_p] {
        v.sort_by(|a, b| a[1].total_cmp(&b[1]));
    }
    for (g, e) in got_p.iter().zip(&exp_p) {
        assert!((0..3).all(|k| (g[k] - e[k]).abs() < 1e-5), "{g:?} vs {e:?}");
    }
    assert!((got.scales[0][0] - 0.1).abs() < 1e-6, "{:?}", got.scales[0]);
    // The same splat meshes on a node outside the joint tree follow no joint: skipped, noted.
    let bytes = std::fs::read(&p).unwrap();
    std::fs::remove_file(&p).unwrap();
    let glb = gltf::binary::Glb::from_slice(&bytes).unwrap();
    let mut doc: serde_json::Value = serde_json::from_slice(&glb.json).unwrap();
    let splat_nodes: Vec<usize> = (0..doc["nodes"].as_array().unwrap().len())
        .filter(|&i| {
            doc["nodes"][i]["name"]
                .as_str()
                .unwrap_or("")
                .ends_with("_splats")
        })
        .collect();
    for n in doc["nodes"].as_array_mut().unwrap() {
        if let Some(c) = n.get_mut("children").and_then(|c| c.as_array_mut()) {
            c.retain(|x| !splat_nodes.contains(&(x.as_u64().unwrap() as usize)));
        }
    }
    doc["scenes"][0]["nodes"]
        .as_array_mut()
        .unwrap()
        .extend(splat_nodes.iter().map(|&i| serde_json::json!(i)));
    let json = serde_json::to_vec(&doc).unwrap();
    let patched = gltf::binary::Glb {
        header: glb.header,
        json: json.into(),
        bin: glb.bin,
    }
    .to_vec()
    .unwrap();
    let q = std::env::temp_dir().join(format!(
        "riggs-gltf-splats-loose-{}.glb",
        std::process::id()
    ));
    std::fs::write(&q, patched).unwrap();
    let loose = read(&q).unwrap();
    std::fs::remove_file(&q).unwrap();
    assert!(loose.asset.splats.is_none());
    assert!(
        loose.notes.iter().any(|n| n.contains("follow no joint")),
        "{:?}",
        loose.notes
    );
}
