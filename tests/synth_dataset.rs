//! `riggs synth` datasets: the D-NeRF reader accepts them, the ground truth beside them
//! reads back equal to the creature's, and the CLI reports bad options without panicking.

use riggs::io::{dnerf, ground_truth};
use riggs::synth::{self, Background, DatasetOptions};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("riggs-synth-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn small(frames: usize) -> DatasetOptions {
    DatasetOptions {
        frames,
        size: 40,
        samples: 1,
        ..DatasetOptions::default()
    }
}

#[test]
fn dataset_reads_back_through_the_dnerf_and_ground_truth_readers() {
    let d = tmp("rt");
    let c = synth::build("robotarm", Path::new("-")).unwrap();
    let ticks = AtomicUsize::new(0);
    let opt = DatasetOptions {
        views_per_time: 2,
        background: Background::Black,
        ..small(6)
    };
    let s = synth::write(&d, &c, &opt, &|e| {
        if matches!(e, riggs::progress::Event::Advance { .. }) {
            ticks.fetch_add(1, Ordering::Relaxed);
        }
    })
    .unwrap();
    assert_eq!(s.images, [12, 1, 2]);
    assert_eq!(ticks.load(Ordering::Relaxed), 15);
    assert_eq!(synth::dataset::image_count(&opt), 15);
    assert_eq!((s.joints, s.moving_joints), (8, 6));

    let ds = dnerf::read(&d, riggs::scene::up::UpChoice::Auto).unwrap();
    assert_eq!((ds.width, ds.height), (40, 40));
    let train = ds.split("train");
    assert_eq!(train.len(), 12);
    assert_eq!(train[0].image, d.join("train/r_000.png"));
    // Two views per time, times i / 5.
    assert_eq!(train[2].time, 0.2);
    assert_eq!(train[3].time, 0.2);
    assert_ne!(train[2].camera.position(), train[3].camera.position());
    let val = ds.split("val");
    assert_eq!(val[0].time, 0.5);
    for f in ds.split("test") {
        assert!(f.time > 0.0 && f.time < 1.0);
    }
    // Every camera looks at the creature: its centre projects inside the image.
    let gt = ground_truth::read(&d.join("gt")).unwrap();
    assert_eq!(gt, c.ground_truth(6).unwrap());
    for f in train {
        let p: glam::Vec3 = gt
            .sequence
            .frame(0)
            .iter()
            .map(|p| glam::Vec3::from(*p))
            .sum::<glam::Vec3>()
            / gt.sequence.n as f32;
        let (uv, depth) = f.camera.project(p);
        assert!(depth > 0.0 && uv.x > 0.0 && uv.x < 40.0 && uv.y > 0.0 && uv.y < 40.0);
        let img = dnerf::load_image(&f.image).unwrap();
        // Black background: RGB is 0 wherever alpha is 0, and something is drawn.
        assert!(img
            .pixels
            .iter()
            .filter(|p| p[3] == 0.0)
            .all(|p| p[..3] == [0.0; 3]));
        assert!(img.pixels.iter().any(|p| p[3] == 1.0));
    }
    assert_eq!(gt.sequence.times[5], 2.0);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("gt/creature.json")).unwrap())
            .unwrap();
    assert_eq!(meta["static_joints"], serde_json::json!(["base", "wrist"]));
    assert_eq!(meta["prismatic_joints"], serde_json::json!(["slide"]));
    let preview = dnerf::load_image(&d.join("preview.png")).unwrap();
    assert_eq!((preview.width, preview.height), (160, 40));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn out_of_range_options_are_errors() {
    let c = synth::build("snake", Path::new("-")).unwrap();
    let d = tmp("bad");
    for (opt, needle) in [
        (small(1), "--frames"),
        (
            DatasetOptions {
                size: 2,
                ..small(4)
            },
            "--size",
        ),
        (
            DatasetOptions {
                views_per_time: 0,
                ..small(4)
            },
            "--views-per-time",
        ),
        (
            DatasetOptions {
                samples: 0,
                ..small(4)
            },
            "--samples",
        ),
    ] {
        let e = synth::write(&d, &c, &opt, &riggs::progress::silent)
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "{e}");
    }
    assert!(!d.exists());
}

#[test]
fn cli_lists_the_zoo_writes_a_dataset_and_fails_cleanly() {
    let exe = env!("CARGO_BIN_EXE_riggs");
    let out = std::process::Command::new(exe)
        .args(["synth", "--list"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for name in ["snake", "jumpingjack", "quadruped", "robotarm", "walker"] {
        assert!(text.contains(name), "{text}");
    }
    let d = tmp("cli");
    let out = std::process::Command::new(exe)
        .args([
            "-q",
            "synth",
            "--creature",
            "snake",
            "--frames",
            "4",
            "--size",
            "32",
            "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("8 joints"));
    assert_eq!(
        dnerf::read(&d, riggs::scene::up::UpChoice::Auto)
            .unwrap()
            .split("train")
            .len(),
        4
    );
    std::fs::remove_dir_all(&d).unwrap();
    for (args, needle) in [
        (
            vec!["synth", "--creature", "dragon", "--out", "/tmp/x"],
            "unknown creature",
        ),
        (
            vec![
                "synth",
                "--creature",
                "walker",
                "--bvh",
                "/nonexistent.bvh",
                "--out",
                "/tmp/x",
            ],
            "/nonexistent.bvh",
        ),
        (
            vec!["synth", "--frames", "1", "--out", "/tmp/x"],
            "--frames",
        ),
        (
            vec![
                "synth",
                "--out",
                "/proc/riggs-no/x",
                "--frames",
                "2",
                "--size",
                "8",
            ],
            "/proc/riggs-no",
        ),
    ] {
        let out = std::process::Command::new(exe)
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(needle),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
}
