//! `riggs bench rig` through the real binary on a tiny sweep: the table, the plot, and
//! `--assets false` leaving the shared glTF assets out; `riggs bench recon` on a tiny video.

use std::process::Command;

#[test]
fn bench_rig_prints_a_row_per_case_and_writes_the_plot() {
    let d = std::env::temp_dir().join(format!("riggs-cli-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let plot = d.join("bench.png");
    let out = riggs(&[
        "bench",
        "rig",
        "--elements",
        "160",
        "--frames",
        "6,12",
        "--iters",
        "1",
        "--split-rounds",
        "0",
        "--assets",
        "false",
        "--plot",
        plot.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<&str> = text.lines().filter(|l| l.starts_with("chain")).collect();
    assert_eq!(rows.len(), 2, "one row per frame count:\n{text}");
    for r in &rows {
        // elements, frames, iters, joints, seconds, MiB, rmse, held-out, ns: all numbers.
        let cols: Vec<&str> = r.split_whitespace().skip(1).collect();
        assert_eq!(cols.len(), 9, "{r}");
        assert!(cols.iter().all(|c| c.parse::<f64>().is_ok()), "{r}");
    }
    assert!(
        !text.contains("CesiumMan"),
        "assets were not left out:\n{text}"
    );
    assert!(text.contains("log-log slope"), "{text}");
    let png = image::open(&plot).unwrap();
    assert!(png.width() > 100 && png.height() > 100);
    std::fs::remove_dir_all(&d).unwrap();
}

fn riggs(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_riggs"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn bench_recon_evaluates_along_the_run_without_changing_it() {
    let d = std::env::temp_dir().join(format!("riggs-cli-bench-recon-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let ds = d.to_str().unwrap();
    let out = riggs(&[
        "bench",
        "recon",
        "--size",
        "32",
        "--frames",
        "8",
        "--presets",
        "quick",
        "--iterations",
        "120",
        "--evals",
        "3",
        "--out",
        ds,
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // preset, iteration, seconds, dB, SSIM, Gaussians, MiB.
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| l.starts_with("quick"))
        .map(|l| {
            l.split_whitespace()
                .skip(1)
                .map(|c| c.parse::<f64>().unwrap())
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), 3, "one row per evaluation:\n{text}");
    let its: Vec<f64> = rows.iter().map(|r| r[0]).collect();
    assert_eq!(its, vec![40.0, 80.0, 120.0], "{text}");
    assert!(rows.windows(2).all(|w| w[1][1] >= w[0][1]), "{text}");
    assert!(
        rows.iter().all(|r| r[2] > 5.0 && r[3] > 0.0 && r[3] <= 1.0),
        "{text}"
    );
    // The last row is the finished model: what `riggs reconstruct` reports for the same run.
    let rec = riggs(&[
        "reconstruct",
        d.join("data").to_str().unwrap(),
        "--out",
        d.join("recon").to_str().unwrap(),
        "--quick",
        "--iterations",
        "120",
        "--json",
        "-q",
    ]);
    assert!(
        rec.status.success(),
        "{}",
        String::from_utf8_lossy(&rec.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&rec.stdout).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("bench-recon.json")).unwrap()).unwrap();
    assert_eq!(json["rows"].as_array().unwrap().len(), 3);
    // Bit for bit: the probes cannot change the run.
    assert_eq!(
        v["psnr_nodes"].as_f64().unwrap(),
        json["rows"][2]["psnr"].as_f64().unwrap()
    );
    let png = image::open(d.join("bench-recon.png")).unwrap();
    assert!(png.width() > 100 && png.height() > 100);
    let bad = riggs(&["bench", "recon", "--evals", "0", "--out", ds]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--evals"));
    std::fs::remove_dir_all(&d).unwrap();
}
