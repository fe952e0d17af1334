//! `riggs render` on a Gaussian PLY made here: the PNG has the requested size and
//! non-background pixels where the Gaussians are, and `--turntable 3` writes 3 files.

use riggs::scene::{Gaussians, Scales};
use std::process::Command;

/// Two opaque red Gaussians left and right of the centre, at the same height.
fn ply(dir: &std::path::Path) -> std::path::PathBuf {
    let g = Gaussians {
        positions: vec![[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0]],
        scales: Scales::Isotropic(vec![(0.15f32).ln(); 2]),
        rotations: vec![[1.0, 0.0, 0.0, 0.0]; 2],
        opacity_logits: vec![6.0; 2],
        sh_degree: 0,
        sh: vec![[1.5, -1.5, -1.5]; 2],
    };
    let path = dir.join("two.ply");
    riggs::io::gaussian_ply::write(&path, &g).unwrap();
    path
}

fn render(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_riggs"))
        .arg("render")
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "riggs render {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn render_writes_png_and_turntable() {
    let dir = std::env::temp_dir().join(format!("riggs-render-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let input = ply(&dir);
    let png = dir.join("front.png");
    render(&[
        input.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
        "--size",
        "64",
        "--elevation",
        "0",
    ]);
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (64, 64));
    // White background; the Gaussians are red, on the middle row, left and right.
    let red = |x: u32, y: u32| {
        let p = img.get_pixel(x, y);
        p[0] > 150 && p[1] < 100 && p[2] < 100
    };
    let row = 32;
    let left = (0..32).filter(|&x| red(x, row)).count();
    let right = (32..64).filter(|&x| red(x, row)).count();
    assert!(
        left > 2 && right > 2,
        "red pixels left {left}, right {right}"
    );
    assert!(!red(32, row), "the gap between the Gaussians is background");
    assert_eq!(*img.get_pixel(0, 0), image::Rgb([255, 255, 255]));
    let turn = dir.join("turn.png");
    render(&[
        input.to_str().unwrap(),
        "--out",
        turn.to_str().unwrap(),
        "--size",
        "24",
        "--turntable",
        "3",
    ]);
    for i in 0..3 {
        let f = dir.join(format!("turn_{i:03}.png"));
        let img = image::open(&f).unwrap();
        assert_eq!((img.width(), img.height()), (24, 24), "{}", f.display());
    }
    assert!(!dir.join("turn_003.png").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
