//! `riggs render` on a Gaussian PLY made here: the PNG has the requested size and
//! non-background pixels where the Gaussians are, and `--turntable 3` writes 3 files; on a
//! GLB, its splats follow their joint through the clip.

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

fn riggs_render(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_riggs"))
        .arg("render")
        .args(args)
        .output()
        .unwrap()
}

fn render(args: &[&str]) {
    let out = riggs_render(args);
    assert!(
        out.status.success(),
        "riggs render {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A GLB whose one red splat rides on a child joint that slides 1 unit along +X in 1 s
/// (`splats` false: the same asset without splats).
fn sliding_splat_glb(dir: &std::path::Path, splats: bool) -> std::path::PathBuf {
    use riggs_exporters::*;
    let mut a = SkinnedAsset {
        name: "slide".into(),
        joints: vec![
            Joint {
                name: "root".into(),
                parent: None,
                rest: Trs::default(),
            },
            Joint {
                name: "carriage".into(),
                parent: Some(0),
                rest: Trs::default(),
            },
        ],
        inverse_binds: Vec::new(),
        mesh: Some(ProxyMesh {
            positions: vec![[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]],
            indices: vec![0, 1, 2],
            influences: Influences {
                k: 1,
                joints: vec![0; 3],
                weights: vec![1.0; 3],
            },
            ..Default::default()
        }),
        splats: splats.then(|| Splats {
            positions: vec![[0.0, 0.0, 0.0]],
            rotations: vec![[0.0, 0.0, 0.0, 1.0]],
            scales: vec![[0.15; 3]],
            opacities: vec![0.99],
            sh_degree: 0,
            sh: vec![[1.5, -1.5, -1.5]],
            influences: Influences {
                k: 1,
                joints: vec![1],
                weights: vec![1.0],
            },
        }),
        clips: vec![Clip {
            name: "slide".into(),
            channels: vec![Channel {
                joint: 1,
                times: vec![0.0, 1.0],
                values: ChannelValues::Translation(vec![[0.0; 3], [1.0, 0.0, 0.0]]),
            }],
            morph_weights: None,
        }],
    };
    a.inverse_binds = a.inverse_binds_from_rest();
    let path = dir.join(if splats { "slide.glb" } else { "bare.glb" });
    std::fs::write(&path, write_glb(&a, &ExportOptions::default()).unwrap()).unwrap();
    path
}

#[test]
fn a_glb_s_splats_render_posed_at_the_given_time() {
    let dir = std::env::temp_dir().join(format!("riggs-render-glb-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let glb = sliding_splat_glb(&dir, true);
    // Red pixels' mean column, seen from +Z towards x = 0.5 (60 degrees wide).
    let red_column = |time: &str| {
        let png = dir.join(format!("t{time}.png"));
        render(&[
            glb.to_str().unwrap(),
            "--out",
            png.to_str().unwrap(),
            "--size",
            "64",
            "--eye",
            "0.5,0,2",
            "--target",
            "0.5,0,0",
            "--fov",
            "60",
            "--time",
            time,
        ]);
        let img = image::open(&png).unwrap().to_rgb8();
        let cols: Vec<u32> = img
            .enumerate_pixels()
            .filter(|(_, _, p)| p[0] > 150 && p[1] < 100 && p[2] < 100)
            .map(|(x, _, _)| x)
            .collect();
        assert!(cols.len() > 5, "t={time}: {} red pixels", cols.len());
        cols.iter().sum::<u32>() as f32 / cols.len() as f32
    };
    // 0.5 units off-centre at 2 units away, focal 32 / tan 30 = 55.4 px: 13.9 px off-centre.
    let (start, end) = (red_column("0"), red_column("1"));
    assert!((start - (32.0 - 13.9)).abs() < 2.0, "t=0 at column {start}");
    assert!((end - (32.0 + 13.9)).abs() < 2.0, "t=1 at column {end}");
    // A GLB without splats is a clear error that names the file, and writes nothing.
    let bare = sliding_splat_glb(&dir, false);
    let png = dir.join("bare.png");
    let out = riggs_render(&[bare.to_str().unwrap(), "--out", png.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && err.contains("bare.glb")
            && err.contains("no KHR_gaussian_splatting"),
        "{err}"
    );
    assert!(!png.exists());
    std::fs::remove_dir_all(&dir).unwrap();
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
