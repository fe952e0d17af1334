//! Every command with `--json` prints exactly one JSON document on stdout and nothing
//! else (human lines go to stderr), so `riggs X --json | jq .` works.

use std::path::{Path, PathBuf};
use std::process::Command;

fn riggs(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_riggs"))
        .args(args)
        .output()
        .expect("riggs runs");
    assert!(
        o.status.success(),
        "riggs {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).expect("UTF-8 stdout")
}

/// Parses all of `stdout` as one JSON value: a second document or a stray line fails.
fn one_document(args: &[&str]) -> serde_json::Value {
    let out = riggs(args);
    serde_json::from_str(&out)
        .unwrap_or_else(|e| panic!("riggs {args:?}: stdout is not one JSON document ({e}):\n{out}"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("riggs-json-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

#[test]
fn every_json_flag_prints_one_document() {
    let root = tmp("all");
    let data = root.join("data");
    riggs(&[
        "-q",
        "synth",
        "--creature",
        "snake",
        "--frames",
        "8",
        "--size",
        "32",
        "--samples",
        "1",
        "--out",
        &s(&data),
    ]);
    let info = one_document(&["info", &s(&data), "--json"]);
    assert_eq!(info["kind"], "dnerf");
    let rec = one_document(&[
        "-q",
        "reconstruct",
        &s(&data),
        "--out",
        &s(&root.join("recon")),
        "--quick",
        "--iterations",
        "20",
        "--json",
    ]);
    assert!(rec["psnr_nodes"].is_number(), "{rec}");
    let run = one_document(&[
        "-q",
        "run",
        &s(&data),
        "--out",
        &s(&root.join("run")),
        "--quick",
        "--iterations",
        "20",
        "--finetune",
        "10",
        "--json",
    ]);
    assert!(run["joints"].as_u64().unwrap() >= 1, "{run}");
    assert!(run["export"]["glb"]["bytes"].as_u64().unwrap() > 0, "{run}");
    let rig_dir = root.join("rig");
    let rig = one_document(&["-q", "rig", &s(&data), "--out", &s(&rig_dir), "--json"]);
    assert!(rig["rmse_pct"].is_number(), "{rig}");
    let eval = one_document(&["eval", &s(&rig_dir), "--gt", &s(&data), "--json"]);
    assert!(eval["cd_j2j_pct"].is_number(), "{eval}");
    let recall = eval["leaf_recall"].as_f64().expect("leaf_recall");
    assert!((0.0..=1.0).contains(&recall), "{eval}");
    assert!(eval["leaf_worst_pct"].as_f64().unwrap() >= 0.0, "{eval}");
    let export = one_document(&[
        "export",
        &s(&rig_dir),
        "--glb",
        &s(&root.join("a.glb")),
        "--usd",
        &s(&root.join("a.usda")),
        "--preview",
        &s(&root.join("a.png")),
        "--json",
    ]);
    assert_eq!(export["preview"], s(&root.join("a.png")), "{export}");
    let bench = one_document(&[
        "bench",
        "render",
        "--sizes",
        "16",
        "--gaussians",
        "100",
        "--threads",
        "1",
        "--repeats",
        "1",
        "--no-wgpu",
        "--json",
    ]);
    assert_eq!(bench["rows"].as_array().map(Vec::len), Some(1), "{bench}");
    let _ = std::fs::remove_dir_all(&root);
}
