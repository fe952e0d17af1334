//! `riggs bench rig` through the real binary on a tiny sweep: the table, the plot, and
//! `--assets false` leaving the shared glTF assets out.

use std::process::Command;

#[test]
fn bench_rig_prints_a_row_per_case_and_writes_the_plot() {
    let d = std::env::temp_dir().join(format!("riggs-cli-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let plot = d.join("bench.png");
    let out = Command::new(env!("CARGO_BIN_EXE_riggs"))
        .args([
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
        ])
        .arg(&plot)
        .output()
        .unwrap();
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
