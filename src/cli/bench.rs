use riggs_exporters::reduce::{reduce, ReduceOptions};
use riggs_exporters::{
    Channel, ChannelValues, Clip, ExportOptions, Influences, Joint, SkinnedAsset, Splats, Trs,
};
use std::time::Instant;

/// Arguments of `riggs bench`.
#[derive(clap::Args)]
pub struct Args {
    /// What to time.
    #[command(subcommand)]
    pub what: Bench,
}

/// The benchmarks.
#[derive(clap::Subcommand)]
pub enum Bench {
    /// Export a synthetic splat asset to GLB and USDA (goal: 100k splats, 50 joints x 200 frames under 1 s on 2 cores).
    Export(ExportArgs),
    /// Renderer forward and backward ms per frame over image and scene sizes and CPU threads.
    Render(super::render::BenchArgs),
    /// Motion-MLP forward + backward ms over widths 64/128/256 and depths 2/4/8.
    Mlp(super::reconstruct::MlpBenchArgs),
    /// Rigging time, memory and error over 1k-100k elements x 20-200 frames and solver effort, plus the glTF assets.
    Rig(super::rig::BenchArgs),
    /// Reconstruction speed against error: test PSNR against iterations and training seconds per preset (table, JSON, plot).
    Recon(super::reconstruct::ReconBenchArgs),
}

/// Arguments of `riggs bench export`.
#[derive(clap::Args)]
pub struct ExportArgs {
    /// Splats.
    #[arg(long, default_value_t = 100_000)]
    pub splats: usize,
    /// Joints (a chain with side branches).
    #[arg(long, default_value_t = 50)]
    pub joints: usize,
    /// Frames.
    #[arg(long, default_value_t = 200)]
    pub frames: usize,
    /// SH degree of the splats.
    #[arg(long, default_value_t = 0)]
    pub sh_degree: u8,
}

/// Runs `riggs bench`.
pub fn run(a: Args) -> anyhow::Result<()> {
    match a.what {
        Bench::Export(e) => export(e),
        Bench::Render(r) => super::render::bench(r),
        Bench::Rig(r) => super::rig::bench(r),
        Bench::Mlp(m) => super::reconstruct::bench_mlp(m),
        Bench::Recon(r) => super::reconstruct::bench_recon(r),
    }
}

fn export(a: ExportArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.joints >= 1 && a.joints <= 1000,
        "--joints must be in 1..=1000"
    );
    anyhow::ensure!(
        a.frames >= 2 && a.sh_degree <= 3 && a.splats >= 1,
        "need >= 2 frames, >= 1 splat, SH degree <= 3"
    );
    let asset = synthetic(a.splats, a.joints, a.frames, a.sh_degree);
    let opts = ExportOptions::default();
    let t0 = Instant::now();
    riggs_exporters::check(&asset)?;
    let t_check = t0.elapsed();
    let mut reduced = asset.clone();
    let t1 = Instant::now();
    let rep = reduce(
        &mut reduced,
        &ReduceOptions {
            tolerance: 1e-4,
            ..Default::default()
        },
    );
    let t_reduce = t1.elapsed();
    let t2 = Instant::now();
    let glb = riggs_exporters::write_glb(&reduced, &opts)?;
    let t_glb = t2.elapsed();
    let t3 = Instant::now();
    let usd = riggs_exporters::write_usda(&reduced, &opts)?;
    let t_usd = t3.elapsed();
    let total = t_check + t_reduce + t_glb + t_usd;
    println!(
        "riggs bench export: {} splats (SH {}), {} joints x {} frames, {} threads",
        a.splats,
        a.sh_degree,
        a.joints,
        a.frames,
        rayon::current_num_threads()
    );
    println!("{:<10} {:>10} {:>14}", "stage", "ms", "bytes");
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    println!("{:<10} {:>10.1} {:>14}", "check", ms(t_check), "-");
    println!(
        "{:<10} {:>10.1} {:>14}",
        "reduce",
        ms(t_reduce),
        format!("{} keys -> {}", rep.keys_before, rep.keys_after)
    );
    println!("{:<10} {:>10.1} {:>14}", "glb", ms(t_glb), glb.len());
    println!("{:<10} {:>10.1} {:>14}", "usda", ms(t_usd), usd.len());
    println!(
        "{:<10} {:>10.1} {:>14}  (goal < 1000 ms)",
        "total",
        ms(total),
        glb.len() + usd.len()
    );
    Ok(())
}

/// A chain of joints along +Y (every 4th with a side joint), splats spread along it bound
/// to their two nearest chain joints, and a swaying clip on every joint plus root motion.
fn synthetic(n: usize, nj: usize, frames: usize, degree: u8) -> SkinnedAsset {
    let mut joints = Vec::with_capacity(nj);
    let mut chain = Vec::new();
    for j in 0..nj {
        let side = j % 4 == 3 && j > 0;
        let (parent, t) = if j == 0 {
            (None, [0.0, 0.0, 0.0])
        } else if side {
            (Some(*chain.last().unwrap_or(&0)), [0.3, 0.0, 0.0])
        } else {
            (Some(*chain.last().unwrap_or(&0)), [0.0, 0.1, 0.0])
        };
        if !side {
            chain.push(j);
        }
        joints.push(Joint {
            name: format!("j{j}"),
            parent,
            rest: Trs {
                translation: t,
                ..Trs::default()
            },
        });
    }
    let height = 0.1 * (chain.len().max(2) - 1) as f32;
    let coeffs = (degree as usize + 1).pow(2);
    let mut s = Splats {
        sh_degree: degree,
        ..Default::default()
    };
    let mut hash = 0x9E37_79B9u32;
    let mut rnd = || {
        hash ^= hash << 13;
        hash ^= hash >> 17;
        hash ^= hash << 5;
        hash as f32 / u32::MAX as f32
    };
    let (mut ij, mut iw) = (Vec::with_capacity(2 * n), Vec::with_capacity(2 * n));
    for _ in 0..n {
        let y = rnd() * height;
        s.positions.push([rnd() * 0.2 - 0.1, y, rnd() * 0.2 - 0.1]);
        s.rotations.push([0.0, 0.0, 0.0, 1.0]);
        s.scales.push([0.01, 0.01 + 0.01 * rnd(), 0.01]);
        s.opacities.push(rnd());
        s.sh.extend((0..coeffs).map(|_| [rnd() - 0.5, rnd() - 0.5, rnd() - 0.5]));
        let c = ((y / 0.1) as usize).min(chain.len() - 1);
        let f = (y / 0.1 - c as f32).clamp(0.0, 1.0);
        let next = chain[(c + 1).min(chain.len() - 1)];
        ij.extend([chain[c] as u16, next as u16]);
        if next == chain[c] {
            iw.extend([1.0, 0.0]);
        } else {
            iw.extend([1.0 - f, f]);
        }
    }
    s.influences = Influences {
        k: 2,
        joints: ij,
        weights: iw,
    };
    let times: Vec<f32> = (0..frames).map(|f| f as f32 / 30.0).collect();
    let mut channels: Vec<Channel> = (0..nj)
        .map(|j| {
            let rot = times
                .iter()
                .map(|t| {
                    let h = 0.5 * 0.3 * (t * 2.0 + j as f32 * 0.4).sin();
                    [0.0, 0.0, h.sin(), h.cos()]
                })
                .collect();
            Channel {
                joint: j,
                times: times.clone(),
                values: ChannelValues::Rotation(rot),
            }
        })
        .collect();
    channels.push(Channel {
        joint: 0,
        times: times.clone(),
        values: ChannelValues::Translation(times.iter().map(|t| [0.2 * t, 0.0, 0.0]).collect()),
    });
    let mut a = SkinnedAsset {
        name: "bench".into(),
        joints,
        inverse_binds: Vec::new(),
        mesh: None,
        splats: Some(s),
        clips: vec![Clip {
            name: "sway".into(),
            channels,
            morph_weights: None,
        }],
    };
    a.inverse_binds = a.inverse_binds_from_rest();
    a
}
