use anyhow::Context;
use riggs::io::{gltf, write_atomic};
use riggs_exporters::reduce::{reduce, ReduceOptions};
use riggs_exporters::{as_written, ExportOptions, SkinnedAsset, SplatLayout, UpAxis, WeightFormat};
use std::path::{Path, PathBuf};

/// Arguments of `riggs export`.
#[derive(clap::Args)]
#[command(
    after_help = "Writes a rig folder (from `riggs rig`) or a skinned glTF/GLB (re-export) as GLB and/or USDA.\n\
The report gives the RMSE, as % of the bounding-box diagonal, of the asset as written (top-k weights,\n\
quantisation, reduced keys) against the input's own motion at the input's frame times.\n\n\
Examples:\n  riggs export out/rig --glb out/asset.glb --usd out/asset.usda\n  \
riggs export ../shared/data/gltf/CesiumMan.glb --glb cesium.glb --key-tolerance 0 --json"
)]
pub struct Args {
    /// A rig folder (rig.json) or a skinned .glb/.gltf.
    pub input: PathBuf,
    /// Output GLB.
    #[arg(long)]
    pub glb: Option<PathBuf>,
    /// Output USD text (.usda).
    #[arg(long)]
    pub usd: Option<PathBuf>,
    /// Splat layout: rigid (grouped under joint nodes), skinned (JOINTS_0/WEIGHTS_0), none.
    #[arg(long, value_enum, default_value_t = Splats::Rigid)]
    pub splats: Splats,
    /// Influences kept per vertex (more than 4 adds JOINTS_1/WEIGHTS_1).
    #[arg(long, default_value_t = 4)]
    pub max_influences: usize,
    /// Keyframe reduction tolerance: largest position error a removed key may cost, in scene
    /// units (default 1e-4 of the bounding-box diagonal; 0 keeps every key that matters).
    #[arg(long)]
    pub key_tolerance: Option<f64>,
    /// Largest rotation between neighbouring rotation keys, radians (bounds slerp vs nlerp).
    #[arg(long, default_value_t = 0.5)]
    pub max_key_angle: f64,
    /// Up axis of the data (glTF gets a root rotation for z; USD records it).
    #[arg(long, value_enum, default_value_t = Up::Y)]
    pub up: Up,
    /// Metres per scene unit (glTF root scale, USD metersPerUnit).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f32,
    /// Storage of glTF weights.
    #[arg(long, value_enum, default_value_t = Weights::Float)]
    pub weights: Weights,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Debug output: comma-separated times (s) at which to dump riggs' own skinning of the
    /// asset as written (mesh vertices in file order, then splat centres) to --dump-out.
    #[arg(long, requires = "dump_out")]
    pub dump_skinned: Option<String>,
    /// JSON file for --dump-skinned: {"times", "diagonal", "mesh": [T][3V], "splats": [T][3S]}.
    #[arg(long)]
    pub dump_out: Option<PathBuf>,
}

/// Splat layout on the command line.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Splats {
    /// Grouped by dominant joint under joint nodes.
    Rigid,
    /// One skinned splat primitive.
    Skinned,
    /// No splats.
    None,
}

/// Up axis on the command line.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Up {
    /// +Y up.
    Y,
    /// +Z up.
    Z,
}

/// Weight storage on the command line.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Weights {
    /// float32.
    Float,
    /// normalised u16.
    U16,
    /// normalised u8.
    U8,
}

/// Runs `riggs export`.
pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.glb.is_some() || a.usd.is_some() || a.dump_out.is_some(),
        "nothing to write: give --glb and/or --usd"
    );
    anyhow::ensure!(
        a.scale.is_finite() && a.scale > 0.0,
        "--scale {} must be a positive number",
        a.scale
    );
    anyhow::ensure!(
        (1..=64).contains(&a.max_influences),
        "--max-influences {} must be in 1..=64",
        a.max_influences
    );
    anyhow::ensure!(a.max_key_angle > 0.0, "--max-key-angle must be positive");
    let (input, times, notes) = load(&a.input)?;
    riggs_exporters::check(&input)
        .with_context(|| format!("{}: refusing to export", a.input.display()))?;
    let opts = ExportOptions {
        splats: match a.splats {
            Splats::Rigid => SplatLayout::Rigid,
            Splats::Skinned => SplatLayout::Skinned,
            Splats::None => SplatLayout::None,
        },
        up: match a.up {
            Up::Y => UpAxis::Y,
            Up::Z => UpAxis::Z,
        },
        scale: a.scale,
        max_influences: a.max_influences,
        weight_format: match a.weights {
            Weights::Float => WeightFormat::Float,
            Weights::U16 => WeightFormat::U16,
            Weights::U8 => WeightFormat::U8,
        },
    };
    let reference = sample(&input, &input, &times);
    let diagonal = diagonal(&reference);
    let tolerance = a.key_tolerance.unwrap_or(1e-4 * diagonal);
    anyhow::ensure!(
        tolerance.is_finite() && tolerance >= 0.0,
        "--key-tolerance {tolerance} must be >= 0"
    );
    let mut asset = input.clone();
    let rep = reduce(
        &mut asset,
        &ReduceOptions {
            tolerance,
            max_key_angle: a.max_key_angle,
        },
    );
    let written = as_written(&asset, &opts);
    let got = sample(&input, &written, &times);
    let (rmse, max_err) = errors(&reference, &got);

    let glb = a
        .glb
        .as_ref()
        .map(|_| riggs_exporters::write_glb(&asset, &opts))
        .transpose()
        .with_context(|| format!("{}: refusing to export", a.input.display()))?;
    let usd = a
        .usd
        .as_ref()
        .map(|_| riggs_exporters::write_usda(&asset, &opts))
        .transpose()
        .with_context(|| format!("{}: refusing to export", a.input.display()))?;
    if let (Some(p), Some(b)) = (&a.glb, &glb) {
        write_atomic(p, b)?;
    }
    if let (Some(p), Some(u)) = (&a.usd, &usd) {
        write_atomic(p, u.as_bytes())?;
    }
    if let (Some(spec), Some(out)) = (&a.dump_skinned, &a.dump_out) {
        dump(&written, spec, out, diagonal)?;
    }

    let pct = |e: f64| {
        if diagonal > 0.0 {
            100.0 * e / diagonal
        } else {
            0.0
        }
    };
    let report = serde_json::json!({
        "input": a.input.display().to_string(),
        "glb": a.glb.as_ref().map(|p| serde_json::json!({"path": p.display().to_string(), "bytes": glb.as_ref().map_or(0, |b| b.len())})),
        "usd": a.usd.as_ref().map(|p| serde_json::json!({"path": p.display().to_string(), "bytes": usd.as_ref().map_or(0, |u| u.len())})),
        "joints": asset.joints.len(),
        "vertices": asset.mesh.as_ref().map_or(0, |m| m.positions.len()),
        "splats": if opts.splats == SplatLayout::None { 0 } else { asset.splats.as_ref().map_or(0, |s| s.positions.len()) },
        "clips": asset.clips.len(),
        "frames_compared": times.iter().map(Vec::len).sum::<usize>(),
        "key_tolerance": tolerance,
        "keys_before": rep.keys_before,
        "keys_after": rep.keys_after,
        "keys_removed": rep.removed(),
        "channels_dropped": rep.channels_dropped,
        "key_error_max": rep.max_error,
        "diagonal": diagonal,
        "rmse_percent_diagonal": pct(rmse),
        "max_error_percent_diagonal": pct(max_err),
        "notes": notes,
    });
    if a.json {
        println!("{report}");
    } else {
        for n in &notes {
            eprintln!("note: {}: {n}", a.input.display());
        }
        if let (Some(p), Some(b)) = (&a.glb, &glb) {
            println!("wrote {} ({} bytes)", p.display(), b.len());
        }
        if let (Some(p), Some(u)) = (&a.usd, &usd) {
            println!("wrote {} ({} bytes)", p.display(), u.len());
        }
        println!(
            "{} joints, {} vertices, {} splats; keys {} -> {} ({} removed, {} still channels dropped, worst key error {:.3e})",
            report["joints"], report["vertices"], report["splats"], rep.keys_before, rep.keys_after, rep.removed(), rep.channels_dropped, rep.max_error
        );
        println!(
            "as written vs input motion over {} frames: RMSE {:.2e} % of diagonal, max {:.2e} %",
            report["frames_compared"],
            pct(rmse),
            pct(max_err)
        );
    }
    Ok(())
}

/// The input as an asset, the frame times of each clip to compare at, and reader notes.
fn load(path: &Path) -> anyhow::Result<(SkinnedAsset, Vec<Vec<f32>>, Vec<String>)> {
    if path.is_dir() {
        let rig = riggs::rig::Rig::load(path)?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "rig".into());
        let asset = riggs::asset::from_rig(&rig, &name)
            .with_context(|| format!("{}: cannot build the asset", path.display()))?;
        return Ok((asset, vec![rig.animation.times.clone()], Vec::new()));
    }
    let g = gltf::read(path)?;
    let times = g
        .asset
        .clips
        .iter()
        .map(riggs_exporters::usd::sample_times)
        .collect();
    Ok((g.asset, times, g.notes))
}

/// Skinned mesh vertices then splat centres of `a`, per clip per time. Elements of
/// `shape` decide which sets are compared, so a dropped splat layout still lines up.
fn sample(shape: &SkinnedAsset, a: &SkinnedAsset, times: &[Vec<f32>]) -> Vec<Vec<[f32; 3]>> {
    let mut out = Vec::new();
    for (clip, ts) in a.clips.iter().zip(times) {
        for &t in ts {
            let mut p = a.skinned_mesh(clip, t);
            if let (Some(s), Some(_)) = (&a.splats, &shape.splats) {
                p.extend(riggs_exporters::asset::skin_points(
                    &a.skin_matrices(clip, t),
                    &s.positions,
                    &s.influences,
                ));
            }
            out.push(p);
        }
    }
    out
}

fn diagonal(frames: &[Vec<[f32; 3]>]) -> f64 {
    let all: Vec<[f32; 3]> = frames.iter().flatten().copied().collect();
    riggs::scene::bbox_diagonal(&all) as f64
}

/// (RMSE, max) distance between matching points; sets of different sizes (splats not
/// written) compare only the common prefix, the mesh.
fn errors(a: &[Vec<[f32; 3]>], b: &[Vec<[f32; 3]>]) -> (f64, f64) {
    let (mut sum, mut n, mut worst) = (0.0f64, 0usize, 0.0f64);
    for (fa, fb) in a.iter().zip(b) {
        for (p, q) in fa.iter().zip(fb) {
            let d2: f64 = (0..3).map(|i| (p[i] as f64 - q[i] as f64).powi(2)).sum();
            sum += d2;
            n += 1;
            worst = worst.max(d2.sqrt());
        }
    }
    ((sum / n.max(1) as f64).sqrt(), worst)
}

fn dump(a: &SkinnedAsset, spec: &str, out: &Path, diagonal: f64) -> anyhow::Result<()> {
    let times: Vec<f32> = spec
        .split(',')
        .map(|s| {
            s.trim()
                .parse::<f32>()
                .with_context(|| format!("--dump-skinned: {s:?} is not a time"))
        })
        .collect::<anyhow::Result<_>>()?;
    let clip = a.clips.first().cloned().unwrap_or_default();
    let flat = |v: Vec<[f32; 3]>| v.into_iter().flatten().collect::<Vec<f32>>();
    let mesh: Vec<Vec<f32>> = times
        .iter()
        .map(|&t| flat(a.skinned_mesh(&clip, t)))
        .collect();
    let splats: Vec<Vec<f32>> = times
        .iter()
        .map(|&t| {
            a.splats.as_ref().map_or(Vec::new(), |s| {
                flat(riggs_exporters::asset::skin_points(
                    &a.skin_matrices(&clip, t),
                    &s.positions,
                    &s.influences,
                ))
            })
        })
        .collect();
    let j =
        serde_json::json!({"times": times, "diagonal": diagonal, "mesh": mesh, "splats": splats});
    write_atomic(out, j.to_string().as_bytes())?;
    Ok(())
}
