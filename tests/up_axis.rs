//! The dataset's up axis: the same synthetic video written Y up (the zoo's own), Z up (as
//! a Blender scene), X up and tilted by 30 degrees is read upright from its cameras, so
//! `riggs run` makes the same asset from each, scored against its ground truth in the
//! right convention.

use std::path::{Path, PathBuf};
use std::process::Command;

fn riggs(args: &[&str]) -> std::process::Output {
    let o = Command::new(env!("CARGO_BIN_EXE_riggs"))
        .arg("-q")
        .args(args)
        .output()
        .expect("riggs runs");
    assert!(
        o.status.success(),
        "riggs {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("riggs-up-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Synthesises the jumping jack written with world up `up`, runs the quick product on it
/// and returns the run folder and its metrics.
fn run_in_world(root: &Path, name: &str, up: &str) -> (PathBuf, serde_json::Value) {
    let data = root.join(format!("data-{name}"));
    let out = root.join(format!("run-{name}"));
    let s = |p: &Path| p.to_string_lossy().into_owned();
    riggs(&[
        "synth",
        "--creature",
        "jumpingjack",
        "--frames",
        "10",
        "--size",
        "32",
        "--samples",
        "1",
        "--up",
        up,
        "--out",
        &s(&data),
    ]);
    let o = riggs(&[
        "run",
        &s(&data),
        "--out",
        &s(&out),
        "--quick",
        "--iterations",
        "60",
        "--finetune",
        "20",
        "--json",
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    let metrics = serde_json::from_str(text.lines().last().expect("a JSON line")).expect("JSON");
    (out, metrics)
}

fn rest_joints(run: &Path) -> Vec<[f32; 3]> {
    riggs::rig::Rig::load(&run.join("rig"))
        .expect("the rig reads back")
        .skeleton
        .rest
}

#[test]
fn every_world_gives_the_same_upright_asset() {
    let root = tmp("worlds");
    let (y_run, y) = run_in_world(&root, "y", "y");
    assert_eq!(y["up"]["axis"], "+y", "{}", y["up"]);
    let reference = rest_joints(&y_run);
    let rig = riggs::rig::Rig::load(&y_run.join("rig")).unwrap();
    let diagonal = riggs::scene::bbox_diagonal(&rig.rest_points) as f32;
    let tilt = format!(
        "0,{},{}",
        30f64.to_radians().cos(),
        30f64.to_radians().sin()
    );
    for (name, up, axis) in [
        ("z", "z", "+z"),
        ("x", "x", "+x"),
        ("tilt", tilt.as_str(), ""),
    ] {
        let (run, m) = run_in_world(&root, name, up);
        if axis.is_empty() {
            assert!(m["up"]["axis"].is_null(), "{name}: {}", m["up"]);
            let d = &m["up"]["direction"];
            let tilt_deg = d[1].as_f64().unwrap().clamp(-1.0, 1.0).acos().to_degrees();
            assert!((tilt_deg - 30.0).abs() < 1e-3, "{name}: {}", m["up"]);
        } else {
            assert_eq!(m["up"]["axis"], axis, "{name}: {}", m["up"]);
        }
        let joints = rest_joints(&run);
        assert_eq!(joints.len(), reference.len(), "{name}: joint count");
        let worst = joints
            .iter()
            .zip(&reference)
            .map(|(a, b)| glam::Vec3::from(*a).distance(glam::Vec3::from(*b)))
            .fold(0.0f32, f32::max);
        assert!(
            worst <= 1e-4 * diagonal,
            "{name}: a joint is {:.2e} of the diagonal from the Y-up run's",
            worst / diagonal
        );
        // Scored against the truth turned the same way: the same figures.
        for k in ["cd_j2j_pct", "psnr_nodes", "psnr_skinned", "joints"] {
            let (a, b) = (m[k].as_f64().unwrap(), y[k].as_f64().unwrap());
            assert!(
                (a - b).abs() <= 1e-3 * b.abs().max(1.0),
                "{name}: {k} {a} vs {b}"
            );
        }
        if !axis.is_empty() {
            // A quarter turn only moves and negates coordinates: the same file, bit for bit.
            let bytes = |r: &Path| std::fs::read(r.join("asset.glb")).unwrap();
            assert!(bytes(&run) == bytes(&y_run), "{name}: asset.glb differs");
        }
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn info_names_the_axis_and_up_overrides_it() {
    let root = tmp("info");
    let data = root.join("data");
    let d = data.to_string_lossy().into_owned();
    riggs(&[
        "synth",
        "--creature",
        "snake",
        "--frames",
        "4",
        "--size",
        "16",
        "--samples",
        "1",
        "--up",
        "-z",
        "--out",
        &d,
    ]);
    let info = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec!["info", d.as_str(), "--json"];
        args.extend_from_slice(extra);
        serde_json::from_slice(&riggs(&args).stdout).expect("JSON")
    };
    let found = info(&[]);
    assert_eq!(found["up"]["axis"], "-z", "{found}");
    assert_eq!(found["up"]["source"], "camera_horizon", "{found}");
    let forced = info(&["--up", "y"]);
    assert_eq!(forced["up"]["axis"], "+y", "{forced}");
    assert_eq!(forced["up"]["source"], "flag", "{forced}");
    // A bad axis is refused by name.
    let o = Command::new(env!("CARGO_BIN_EXE_riggs"))
        .args(["info", &d, "--up", "w"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not an axis"));
    let _ = std::fs::remove_dir_all(&root);
}
