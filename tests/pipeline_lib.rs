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
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_riggs"))
            .arg("-q")
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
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
