//! `riggs reconstruct` and `riggs run` on a tiny synthetic video (32x32, a few iterations):
//! the metrics JSON has its keys, the asset files exist, bad input fails before training.

use std::path::{Path, PathBuf};
use std::process::Command;

fn riggs(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_riggs"))
        .arg("-q")
        .args(args)
        .output()
        .expect("riggs runs")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("riggs-recon-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn synth(dir: &Path) {
    let d = dir.to_string_lossy();
    let o = riggs(&[
        "synth",
        "--creature",
        "snake",
        "--frames",
        "8",
        "--size",
        "32",
        "--out",
        &d,
    ]);
    assert!(
        o.status.success(),
        "synth: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn run_writes_asset_and_metrics() {
    let root = tmp("run");
    let data = root.join("data");
    synth(&data);
    let out = root.join("out");
    let o = riggs(&[
        "run",
        &data.to_string_lossy(),
        "--out",
        &out.to_string_lossy(),
        "--quick",
        "--iterations",
        "20",
        "--json",
    ]);
    assert!(
        o.status.success(),
        "run: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    let line = stdout.lines().last().expect("a JSON line");
    let v: serde_json::Value = serde_json::from_str(line).expect("JSON");
    for k in [
        "psnr_nodes",
        "ssim_nodes",
        "psnr_skinned",
        "ssim_skinned",
        "joints",
        "cd_j2j_pct",
        "seconds",
    ] {
        assert!(v.get(k).is_some(), "metrics lack {k}: {v}");
    }
    assert!(v["psnr_nodes"].as_f64().unwrap() > 10.0, "{v}");
    // Stage 2 ran (the quick preset's iterations) and reports what it changed.
    assert_eq!(v["finetune"]["iterations"], 800, "{v}");
    assert!(v["psnr_skinned_before_finetune"].as_f64().is_some(), "{v}");
    assert!(v["joints"].as_u64().unwrap() >= 1);
    assert!(
        v["cd_j2j_pct"].as_f64().is_some() && v["cd_j2j_heads_pct"].as_f64().is_some(),
        "synthetic data has ground truth: {v}"
    );
    // The clip runs in seconds: the ground truth's span, not the normalised [0, 1].
    let gt: serde_json::Value =
        serde_json::from_slice(&std::fs::read(data.join("gt/ground_truth.json")).unwrap()).unwrap();
    let gt_times = gt["times"].as_array().unwrap();
    let span = gt_times.last().unwrap().as_f64().unwrap() - gt_times[0].as_f64().unwrap();
    assert!(
        (v["duration_seconds"].as_f64().unwrap() - span).abs() < 1e-4,
        "{v}"
    );
    assert_eq!(v["duration_source"], "gt/ground_truth.json");
    assert!((clip_seconds(&out.join("asset.glb")) - span).abs() < 1e-3);
    for f in [
        "asset.glb",
        "asset.usda",
        "metrics.json",
        "recon/checkpoint.bin",
        "recon/recon.json",
        "recon/test_0.png",
        "recon/training.png",
        "skinned_0.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // The exported rig carries the fine-tuned Gaussians at its rest points.
    let rig = riggs::rig::Rig::load(&out.join("rig")).expect("rig loads");
    let g = rig.gaussians.as_ref().expect("the rig has Gaussians");
    assert_eq!(g.positions, rig.rest_points);
    // Resuming a finished run trains nothing more and reports the same iteration count.
    let o = riggs(&[
        "reconstruct",
        &data.to_string_lossy(),
        "--out",
        &out.join("recon").to_string_lossy(),
        "--quick",
        "--iterations",
        "20",
        "--resume",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).unwrap();
    assert_eq!(v["iterations"], 20);
    std::fs::remove_dir_all(&root).unwrap();
}

/// `riggs reconstruct --seed S` into `out` (20 quick iterations): the process output.
fn reconstruct_seeded(data: &Path, out: &Path, seed: &str, resume: bool) -> std::process::Output {
    let (d, o) = (data.to_string_lossy(), out.to_string_lossy());
    let mut args = vec![
        "reconstruct",
        &d,
        "--out",
        &o,
        "--quick",
        "--iterations",
        "20",
        "--seed",
        seed,
        "--json",
    ];
    if resume {
        args.push("--resume");
    }
    riggs(&args)
}

/// The canonical Gaussians (PLY bytes) and test PSNR of a seeded reconstruction.
fn seeded_result(data: &Path, out: &Path, seed: &str) -> (Vec<u8>, f64) {
    let o = reconstruct_seeded(data, out, seed, false);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).expect("JSON");
    let ply = std::fs::read(out.join("gaussians.ply")).expect("the canonical Gaussians");
    (ply, v["psnr_nodes"].as_f64().expect("psnr_nodes"))
}

#[test]
fn a_seed_repeats_a_reconstruction_and_another_seed_changes_it() {
    let root = tmp("seed");
    let data = root.join("data");
    synth(&data);
    let (a, pa) = seeded_result(&data, &root.join("a"), "3");
    let (b, pb) = seeded_result(&data, &root.join("b"), "3");
    let (c, pc) = seeded_result(&data, &root.join("c"), "4");
    assert!(a == b && pa == pb, "seed 3 twice: {pa} vs {pb}");
    assert!(a != c && pa != pc, "seeds 3 and 4 gave the same run ({pa})");
    let rec: serde_json::Value =
        serde_json::from_slice(&std::fs::read(root.join("a/recon.json")).unwrap()).unwrap();
    assert_eq!(rec["config"]["seed"], 3);
    // Resuming under another seed would mix two runs: refused, the checkpoint untouched.
    let ck = || std::fs::read(root.join("a/checkpoint.bin")).expect("a checkpoint");
    let before = ck();
    let o = reconstruct_seeded(&data, &root.join("a"), "4", true);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("other settings"));
    assert!(ck() == before);
    std::fs::remove_dir_all(&root).unwrap();
}

/// Length of the first clip of a GLB, as `riggs info` reads it.
fn clip_seconds(glb: &Path) -> f64 {
    let o = riggs(&["info", &glb.to_string_lossy(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("info JSON");
    v["clips"][0]["seconds"].as_f64().expect("a clip")
}

#[test]
fn run_duration_sets_the_clip_length() {
    let root = tmp("duration");
    let data = root.join("data");
    synth(&data);
    // Without ground truth the duration comes from --duration (or 1 s per unit).
    std::fs::remove_dir_all(data.join("gt")).unwrap();
    let out = root.join("out");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "run",
            data.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quick",
            "--iterations",
            "5",
            "--json",
        ];
        args.extend_from_slice(extra);
        riggs(&args)
    };
    let o = run(&["--duration", "3.5"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&o.stdout).lines().last().unwrap()).unwrap();
    assert_eq!(v["duration_seconds"], 3.5);
    assert!(v["cd_j2j_pct"].is_null(), "no ground truth: {v}");
    // The training times span [0, 1]: the clip is the whole duration.
    assert!((clip_seconds(&out.join("asset.glb")) - 3.5).abs() < 1e-3);
    // A hand-made gt/joints.json (a two-joint chain at every training time) gives rig metrics
    // and the clip length.
    let tf: serde_json::Value =
        serde_json::from_slice(&std::fs::read(data.join("transforms_train.json")).unwrap())
            .unwrap();
    let times: Vec<f64> = tf["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["time"].as_f64().unwrap())
        .collect();
    let heads: Vec<_> = times
        .iter()
        .map(|t| serde_json::json!([[*t, 0.0, 0.0], [*t, 0.5, 0.0]]))
        .collect();
    std::fs::create_dir_all(data.join("gt")).unwrap();
    let joints = serde_json::json!({"joint_names": ["a", "b"], "parents": [-1, 0], "duration_s": 2.5,
        "splits": {"train": {"times": times, "joint_heads": heads}}});
    std::fs::write(data.join("gt/joints.json"), joints.to_string()).unwrap();
    let o = run(&["--finetune", "0"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&o.stdout).lines().last().unwrap()).unwrap();
    assert_eq!(v["duration_source"], "gt/joints.json");
    // Without stage 2 the skinned result is the rig's as fitted.
    assert_eq!(v["finetune"]["iterations"], 0);
    assert_eq!(v["psnr_skinned"], v["psnr_skinned_before_finetune"]);
    assert!((clip_seconds(&out.join("asset.glb")) - 2.5).abs() < 1e-3);
    assert!(v["cd_j2j_pct"].as_f64().is_some_and(|d| d > 0.0), "{v}");
    assert!(v["cd_j2j_heads_pct"].as_f64().is_some(), "{v}");
    assert!(v["rig"]["cd_b2b_pct"].as_f64().is_some(), "{v}");
    assert_eq!(v["rig"]["gt_moving_joints"], 1, "the root moves: {v}");
    for bad in ["--duration=0", "--duration=-1", "--duration=nan"] {
        let o = run(&[bad]);
        assert!(!o.status.success(), "--duration {bad} accepted");
        assert!(String::from_utf8_lossy(&o.stderr).contains("--duration"));
    }
    std::fs::remove_dir_all(&root).unwrap();
}

/// Rewrites the training split's times with `f`.
fn edit_times(data: &Path, f: impl Fn(usize, f64) -> f64) {
    let p = data.join("transforms_train.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    for (i, fr) in v["frames"].as_array_mut().unwrap().iter_mut().enumerate() {
        let t = fr["time"].as_f64().unwrap();
        fr["time"] = serde_json::json!(f(i, t));
    }
    std::fs::write(&p, serde_json::to_vec(&v).unwrap()).unwrap();
}

#[test]
fn bad_input_fails_before_training() {
    let root = tmp("bad");
    let data = root.join("data");
    synth(&data);
    let recon = |out: &str| {
        riggs(&[
            "reconstruct",
            &data.to_string_lossy(),
            "--out",
            &root.join(out).to_string_lossy(),
            "--quick",
            "--iterations",
            "5",
        ])
    };
    edit_times(&data, |i, t| if i == 1 { 0.9 } else { t });
    let o = recon("a");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("sorted"), "{e}");
    assert!(
        !root.join("a/checkpoint.bin").exists(),
        "training started on bad input"
    );
    edit_times(&data, |i, t| if i == 1 { 1.5 } else { t });
    let o = recon("b");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{e}");
    let missing = riggs(&[
        "reconstruct",
        &root.join("nope").to_string_lossy(),
        "--out",
        &root.join("c").to_string_lossy(),
    ]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nope"));
    let o = riggs(&[
        "reconstruct",
        &data.to_string_lossy(),
        "--out",
        &root.join("d").to_string_lossy(),
        "--iterations",
        "0",
    ]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("at least 1"));
    std::fs::remove_dir_all(&root).unwrap();
}
