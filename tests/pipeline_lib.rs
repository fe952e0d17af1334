//! The pipeline called as a library, in-process: a tiny synthetic video through
//! `riggs::pipeline::run` gives a report with its figures and every file it promises,
//! progress comes as events, and a folder whose name is not UTF-8 works end to end.

use riggs::pipeline::{run, Preset, RunConfig};
use riggs::progress::Event;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("riggs-lib-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn small_video(dir: &Path) {
    let c = riggs::synth::build("jumpingjack", Path::new("-")).unwrap();
    let opt = riggs::synth::DatasetOptions {
        frames: 8,
        size: 32,
        samples: 1,
        ..Default::default()
    };
    riggs::synth::write(dir, &c, &opt, &riggs::progress::silent).unwrap();
}

fn tiny() -> RunConfig {
    let mut cfg = RunConfig::preset(Preset::Quick);
    cfg.recon.train.iterations = 40;
    cfg.finetune.iterations = 10;
    cfg
}

#[test]
fn the_pipeline_runs_in_process_and_reports() {
    let root = tmp("run");
    let data = root.join("data");
    small_video(&data);
    let out = root.join("out");
    let events = Mutex::new(Vec::new());
    let report = run(&data, &out, &tiny(), &|e| events.lock().unwrap().push(e)).unwrap();
    assert!(report.psnr_nodes.unwrap() > 10.0, "{report:?}");
    assert!(report.psnr_skinned.unwrap() > 10.0);
    assert!(report.joints >= 2);
    assert!(report.cd_j2j_pct.is_some(), "the synthetic truth is scored");
    assert_eq!(report.up["axis"], "+y");
    assert_eq!(report.finetune.iterations, 10);
    assert!(report.export.keys_after > 0);
    // A D-NeRF file's unit is taken as a metre: written at scale 1.
    assert_eq!(
        (report.export_scale, report.metres_per_unit),
        (1.0, Some(1.0))
    );
    for f in [
        "asset.glb",
        "asset.usda",
        "asset.png",
        "metrics.json",
        "recon/recon.json",
        "rig/rig.json",
        "rig/skeleton.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // metrics.json is the report.
    let written: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(written["joints"], report.joints);
    // Training reported every iteration to the caller, and the steps began and ended.
    let ev = events.into_inner().unwrap();
    let advanced = ev
        .iter()
        .filter(|e| {
            matches!(
                e,
                Event::Advance {
                    step: "reconstruct",
                    ..
                }
            )
        })
        .count();
    assert!(advanced >= 40, "{advanced} reconstruct events");
    for step in ["reconstruct", "rig", "fine-tune"] {
        assert!(
            ev.contains(&Event::Start {
                step,
                total: match step {
                    "reconstruct" => 40,
                    "fine-tune" => 10,
                    _ => 0,
                }
            }),
            "{step} never started"
        );
        assert!(
            ev.contains(&Event::Finish { step }),
            "{step} never finished"
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// The D-NeRF dataset `src` as a nerfstudio `transforms.json` in `dst` whose world is `k`
/// times larger (as a capture app in metres would write it), the RGBA frames shared.
fn as_metric_nerfstudio(src: &Path, dst: &Path, k: f64) {
    let mut frames = Vec::new();
    let mut lists = serde_json::Map::new();
    let mut fl = 0.0;
    for split in ["train", "test"] {
        let t: serde_json::Value = serde_json::from_slice(
            &std::fs::read(src.join(format!("transforms_{split}.json"))).unwrap(),
        )
        .unwrap();
        fl = 16.0 / (t["camera_angle_x"].as_f64().unwrap() / 2.0).tan();
        let mut names = Vec::new();
        for f in t["frames"].as_array().unwrap() {
            let rel = format!("{}.png", f["file_path"].as_str().unwrap());
            let mut m = f["transform_matrix"].clone();
            for r in 0..3 {
                m[r][3] = serde_json::json!(m[r][3].as_f64().unwrap() * k);
            }
            std::fs::create_dir_all(dst.join(&rel).parent().unwrap()).unwrap();
            std::fs::copy(src.join(&rel), dst.join(&rel)).unwrap();
            frames.push(
                serde_json::json!({"file_path": rel, "time": f["time"], "transform_matrix": m}),
            );
            names.push(serde_json::json!(rel));
        }
        lists.insert(format!("{split}_filenames"), names.into());
    }
    let mut doc = serde_json::json!({"fl_x": fl, "fl_y": fl, "cx": 16, "cy": 16, "w": 32, "h": 32, "frames": frames});
    doc.as_object_mut().unwrap().extend(lists);
    std::fs::write(dst.join("transforms.json"), doc.to_string()).unwrap();
}

/// The uniform scale of the GLB's root node (1 when it has none).
fn glb_root_scale(path: &Path) -> f64 {
    let b = std::fs::read(path).unwrap();
    let len = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    let doc: serde_json::Value = serde_json::from_slice(&b[20..20 + len]).unwrap();
    let root = doc["scenes"][0]["nodes"][0].as_u64().unwrap() as usize;
    doc["nodes"][root]["scale"][0].as_f64().unwrap_or(1.0)
}

/// The riggs binary run quietly with `args`; it must succeed.
fn riggs_cli(args: &[&std::ffi::OsStr]) -> std::process::Output {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_riggs"))
        .arg("-q")
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    o
}

#[test]
fn a_metric_capture_is_exported_at_its_own_size() {
    let root = tmp("metric");
    let data = root.join("data");
    small_video(&data);
    let metric = root.join("metric");
    as_metric_nerfstudio(&data, &metric, 2.5);
    let cfg = tiny();
    let base = run(&data, &root.join("base"), &cfg, &riggs::progress::silent).unwrap();
    let out = root.join("out");
    let r = run(&metric, &out, &cfg, &riggs::progress::silent).unwrap();
    let m = r.metres_per_unit.expect("a capture app's file is metric");
    assert_eq!(r.export_scale as f64, m as f32 as f64);
    assert!((glb_root_scale(&out.join("asset.glb")) - m).abs() < 1e-6 * m);
    assert_eq!(glb_root_scale(&root.join("base/asset.glb")), 1.0);
    // The reader moved the object to the presets' radius; undone, the rig's extent in metres is the
    // 2.5x larger world's, whatever the normalisation's own scale.
    let extent = |r: &riggs::pipeline::RunReport| r.rig.diagonal;
    let ratio = extent(&r) * m / extent(&base);
    assert!((ratio / 2.5 - 1.0).abs() < 0.25, "extent ratio {ratio}");
    // The rig folder keeps that size: re-exported without --scale, the asset is as large.
    let rig_size = |dir: &Path| {
        riggs::rig::Rig::load(&dir.join("rig"))
            .unwrap()
            .metres_per_unit
    };
    assert_eq!(rig_size(&out), Some(m));
    assert_eq!(rig_size(&root.join("base")), None);
    let (again, rig_dir) = (root.join("again.glb"), out.join("rig"));
    riggs_cli(&[
        "export".as_ref(),
        rig_dir.as_os_str(),
        "--glb".as_ref(),
        again.as_os_str(),
    ]);
    assert!((glb_root_scale(&again) - m).abs() < 1e-6 * m);
    let o = riggs_cli(&["info".as_ref(), "--json".as_ref(), rig_dir.as_os_str()]);
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["metres_per_unit"].as_f64(), Some(m), "{info}");
    // --scale replaces the capture's own, in the asset and in the rig folder.
    let mut fixed = cfg.clone();
    fixed.scale = Some(0.01);
    let r = run(
        &metric,
        &root.join("fixed"),
        &fixed,
        &riggs::progress::silent,
    )
    .unwrap();
    assert_eq!(r.export_scale, 0.01);
    assert_eq!(rig_size(&root.join("fixed")), Some(0.01f32 as f64));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn bad_settings_are_refused_before_reading() {
    let mut cfg = tiny();
    cfg.recon.train.iterations = 0;
    let e = run(
        Path::new("/nonexistent"),
        Path::new("/nonexistent-out"),
        &cfg,
        &riggs::progress::silent,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--iterations"), "{e}");
}

#[cfg(unix)]
#[test]
fn a_folder_name_that_is_not_utf8_works_end_to_end() {
    use std::os::unix::ffi::OsStrExt;
    let root = tmp("bytes").join(std::ffi::OsStr::from_bytes(b"caf\xe9"));
    let data = root.join("data");
    let out = root.join("run");
    let riggs = |args: &[&std::ffi::OsStr]| {
        riggs_cli(args);
    };
    let os = |s: &'static str| std::ffi::OsStr::new(s);
    riggs(&[
        os("synth"),
        os("--creature"),
        os("snake"),
        os("--frames"),
        os("6"),
        os("--size"),
        os("24"),
        os("--samples"),
        os("1"),
        os("--out"),
        data.as_os_str(),
    ]);
    riggs(&[
        os("run"),
        data.as_os_str(),
        os("--out"),
        out.as_os_str(),
        os("--quick"),
        os("--iterations"),
        os("20"),
        os("--finetune"),
        os("5"),
    ]);
    for f in ["asset.glb", "asset.usda", "asset.png", "metrics.json"] {
        assert!(out.join(f).is_file(), "{f} missing under a non-UTF-8 path");
    }
    let _ = std::fs::remove_dir_all(root.parent().unwrap());
}
