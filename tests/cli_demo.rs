//! The README's main job, end to end through the binary: synthetic creature -> rig ->
//! GLB + USD + pictures.

use std::process::Command;

#[test]
fn demo_writes_a_rigged_asset_and_pictures() {
    let d = std::env::temp_dir().join(format!("riggs-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let out = Command::new(env!("CARGO_BIN_EXE_riggs"))
        .args(["-q", "demo", "--creature", "snake", "--out"])
        .arg(&d)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "snake.glb",
        "snake.usda",
        "rig/rig.json",
        "rig/metrics.json",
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
    let glb = std::fs::read(d.join("snake.glb")).unwrap();
    assert_eq!(&glb[..4], b"glTF");
    let usda = std::fs::read_to_string(d.join("snake.usda")).unwrap();
    assert!(usda.starts_with("#usda 1.0") && usda.contains("SkelRoot"));
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("rig/metrics.json")).unwrap()).unwrap();
    let rmse = m["rmse_pct"].as_f64().unwrap();
    assert!(rmse.is_finite() && rmse < 5.0, "rmse {rmse}");
    assert!(m["joints"].as_u64().unwrap() >= 2);
    std::fs::remove_dir_all(&d).unwrap();
}
