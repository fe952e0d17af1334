//! The README's main job, end to end through the binary: synthetic video -> reconstruction
//! -> rig -> GLB + USD + pictures (few iterations, so the numbers are loose); and `riggs info` on every kind of input.

use std::path::Path;
use std::process::Command;

#[test]
fn demo_writes_a_rigged_asset_and_pictures() {
    let d = std::env::temp_dir().join(format!("riggs-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let out = Command::new(env!("CARGO_BIN_EXE_riggs"))
        .args(["-q", "demo", "--iterations", "60", "--out"])
        .arg(&d)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "asset.glb",
        "asset.usda",
        "asset.png",
        "metrics.json",
        "rig/rig.json",
        "rig/skeleton.png",
        "rig/weights.png",
        "dataset/transforms_train.json",
    ] {
        let p = d.join(f);
        assert!(
            p.metadata().map(|m| m.len() > 0).unwrap_or(false),
            "{} missing or empty",
            p.display()
        );
    }
    let glb = std::fs::read(d.join("asset.glb")).unwrap();
    assert_eq!(&glb[..4], b"glTF");
    let usda = std::fs::read_to_string(d.join("asset.usda")).unwrap();
    assert!(usda.starts_with("#usda 1.0") && usda.contains("SkelRoot"));
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("metrics.json")).unwrap()).unwrap();
    // 60 iterations only: the reconstruction is coarse, but it must have learnt something.
    let psnr = m["psnr_nodes"].as_f64().unwrap();
    assert!(psnr > 12.0, "psnr_nodes {psnr}");
    assert!(m["cd_j2j_pct"].as_f64().is_some_and(f64::is_finite), "{m}");
    // `riggs info` describes each folder the demo wrote.
    let ds = info(&d.join("dataset"));
    assert_eq!(ds["kind"], "dnerf");
    assert!(
        ds["cameras"].as_u64().unwrap() > 0
            && ds["splits"]["train"]["frames"].as_u64().unwrap() > 0
    );
    let gt = info(&d.join("dataset/gt"));
    assert_eq!(gt["kind"], "ground_truth");
    assert_eq!(ds["ground_truth"], gt["ground_truth"]);
    let rig = info(&d.join("rig"));
    assert_eq!(rig["kind"], "rig");
    assert_eq!(rig["joints"], m["joints"]);
    assert_eq!(rig["frames"], gt["ground_truth"]["frames"]);
    // A jumping jack has no telescoping part.
    assert_eq!(rig["sliding_joints"], 0);
    std::fs::remove_dir_all(&d).unwrap();
}

/// `riggs info PATH --json`, which must succeed.
fn info(path: &Path) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_riggs"))
        .args(["info", "--json"])
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "info {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn info_describes_mesh_frames_gaussians_and_bvh() {
    use riggs::io::{gaussian_ply, ply};
    use riggs::scene::{Gaussians, Scales};
    let d = std::env::temp_dir().join(format!("riggs-info-kinds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    for (i, z) in [0.0f32, 0.5, 1.0].iter().enumerate() {
        ply::write(
            &d.join(format!("mesh/f{i}.ply")),
            &["x", "y", "z"],
            &[0.0, 0.0, *z, 1.0, 0.0, *z, 0.0, 1.0, *z],
            &[[0, 1, 2]],
        )
        .unwrap();
    }
    let m = info(&d.join("mesh"));
    assert_eq!(
        (
            m["kind"].as_str(),
            m["frames"].as_u64(),
            m["elements"].as_u64(),
            m["triangles"].as_u64()
        ),
        (Some("mesh_sequence"), Some(3), Some(3), Some(1))
    );
    let g = Gaussians {
        positions: vec![[0.0; 3], [1.0, 0.0, 0.0]],
        scales: Scales::Isotropic(vec![-2.0, -3.0]),
        rotations: vec![[1.0, 0.0, 0.0, 0.0]; 2],
        opacity_logits: vec![0.0, 1.0],
        sh_degree: 0,
        sh: vec![[0.5; 3]; 2],
    };
    for i in 0..2 {
        gaussian_ply::write(&d.join(format!("splats/frame_{i}.ply")), &g).unwrap();
    }
    let one = info(&d.join("splats/frame_0.ply"));
    assert_eq!(
        (
            one["kind"].as_str(),
            one["elements"].as_u64(),
            one["isotropic"].as_bool()
        ),
        (Some("gaussians"), Some(2), Some(true))
    );
    let seq = info(&d.join("splats"));
    assert_eq!(
        (
            seq["kind"].as_str(),
            seq["frames"].as_u64(),
            seq["elements"].as_u64()
        ),
        (Some("gaussian_sequence"), Some(2), Some(2))
    );
    let bvh = d.join("chain.bvh");
    std::fs::write(&bvh, "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 1 Zrotation\n JOINT b\n {\n  OFFSET 0 1 0\n  CHANNELS 1 Zrotation\n  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\nFrames: 3\nFrame Time: 0.5\n0 0\n10 10\n20 20\n").unwrap();
    let b = info(&bvh);
    assert_eq!(
        (
            b["kind"].as_str(),
            b["joints"].as_u64(),
            b["frames"].as_u64(),
            b["seconds"].as_f64()
        ),
        (Some("bvh"), Some(2), Some(3), Some(1.0))
    );
    std::fs::remove_dir_all(&d).unwrap();
}
