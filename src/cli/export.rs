use anyhow::Context;
use riggs::asset::export::Targets;
use riggs::asset::report::{self, Settings};
use riggs::asset::ProxyOptions;
use riggs::io::write_atomic;
use riggs_exporters::{ExportOptions, SplatLayout, UpAxis, WeightFormat};
use std::path::PathBuf;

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
    #[arg(long, default_value_t = ExportOptions::default().max_influences)]
    pub max_influences: usize,
    /// Keyframe reduction tolerance: largest position error a removed key may cost, in scene
    /// units (default 1e-4 of the bounding-box diagonal; 0 keeps every key that matters).
    #[arg(long)]
    pub key_tolerance: Option<f64>,
    /// Largest rotation between neighbouring rotation keys, radians (bounds slerp vs nlerp).
    #[arg(long, default_value_t = Settings::default().max_key_angle)]
    pub max_key_angle: f64,
    /// Up axis of the data (glTF gets a root rotation for z; USD records it).
    #[arg(long, value_enum, default_value_t = Up::Y)]
    pub up: Up,
    /// Metres per scene unit (glTF root scale, USD metersPerUnit). Default: a rig folder's
    /// own (rig.json's metres_per_unit: what `riggs run` exported it at, from a metric capture
    /// or its --scale), else 1.
    #[arg(long)]
    pub scale: Option<f32>,
    /// Storage of glTF weights.
    #[arg(long, value_enum, default_value_t = Weights::Float)]
    pub weights: Weights,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Debug output: comma-separated times (s) at which to dump riggs' own skinning of the
    /// asset as written (mesh vertices in file order, then splat centres) to --dump-out.
    #[arg(long, requires = "dump_out", hide = true)]
    pub dump_skinned: Option<String>,
    /// JSON file for --dump-skinned: {"times", "diagonal", "mesh": [T][3V], "splats": [T][3S]}.
    #[arg(long, hide = true)]
    pub dump_out: Option<PathBuf>,
    /// Most triangles of the proxy mesh extracted from a Gaussian-only rig's density.
    #[arg(long, default_value_t = ProxyOptions::default().budget)]
    pub proxy_budget: usize,
    /// The capture the rig was fitted to (any `riggs rig` input): bake what skinning misses
    /// of it as morph targets with animated weights.
    #[arg(long, requires = "morphs")]
    pub detail_from: Option<PathBuf>,
    /// Morph targets to bake from --detail-from (top principal components of the residuals).
    #[arg(long, requires = "detail_from")]
    pub morphs: Option<usize>,
    /// Frames per second for --detail-from inputs that need a sampling rate.
    #[arg(long, default_value_t = 24.0)]
    pub detail_fps: f32,
    /// PNG picture of the written GLB (re-read from the file): its mesh at the clip's start
    /// and middle, side by side, with the skeleton drawn over it.
    #[arg(long, requires = "glb")]
    pub preview: Option<PathBuf>,
    /// Width in pixels of each preview panel (height is 3/4 of it).
    #[arg(long, default_value_t = riggs::asset::preview::DEFAULT_WIDTH)]
    pub preview_width: u32,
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

/// Runs `riggs export`: arguments onto the library's settings, export, print.
pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.glb.is_some() || a.usd.is_some() || a.dump_out.is_some(),
        "nothing to write: give --glb and/or --usd"
    );
    if let Some(scale) = a.scale {
        anyhow::ensure!(
            scale.is_finite() && scale > 0.0,
            "--scale {scale} must be a positive number"
        );
    }
    anyhow::ensure!(
        (1..=64).contains(&a.max_influences),
        "--max-influences {} must be in 1..=64",
        a.max_influences
    );
    anyhow::ensure!(a.max_key_angle > 0.0, "--max-key-angle must be positive");
    let dump_times: Option<Vec<f32>> = a
        .dump_skinned
        .as_deref()
        .map(|spec| {
            spec.split(',')
                .map(|s| {
                    s.trim()
                        .parse::<f32>()
                        .ok()
                        .filter(|t| t.is_finite())
                        .with_context(|| format!("--dump-skinned: {s:?} is not a finite time"))
                })
                .collect::<anyhow::Result<_>>()
        })
        .transpose()?;
    let proxy = ProxyOptions {
        budget: a.proxy_budget,
        ..ProxyOptions::default()
    };
    let targets = Targets {
        glb: a.glb.clone(),
        usd: a.usd.clone(),
        preview: a.preview.clone(),
        preview_width: a.preview_width,
    };
    if let Some(png) = &a.preview {
        // Before anything is read or written.
        use riggs::asset::preview::{check_size, panel_height};
        check_size(a.preview_width, panel_height(a.preview_width))
            .with_context(|| format!("--preview-width for {}", png.display()))?;
    }
    let input = report::load_input(&a.input, &proxy)?;
    let detail = match (&a.detail_from, a.morphs) {
        (Some(p), Some(n)) => {
            let opt = riggs::io::LoadOptions {
                fps: a.detail_fps,
                ..riggs::io::LoadOptions::default()
            };
            let m = riggs::io::load_motion(p, &opt)
                .with_context(|| format!("--detail-from {}", p.display()))?;
            Some((m, n))
        }
        _ => None,
    };
    let settings = Settings {
        export: ExportOptions {
            splats: match a.splats {
                Splats::Rigid => SplatLayout::Rigid,
                Splats::Skinned => SplatLayout::Skinned,
                Splats::None => SplatLayout::None,
            },
            up: match a.up {
                Up::Y => UpAxis::Y,
                Up::Z => UpAxis::Z,
            },
            scale: a.scale.unwrap_or_else(|| {
                input
                    .rig
                    .as_ref()
                    .and_then(|r| r.metres_per_unit)
                    .map_or(ExportOptions::default().scale, |m| m as f32)
            }),
            max_influences: a.max_influences,
            weight_format: match a.weights {
                Weights::Float => WeightFormat::Float,
                Weights::U16 => WeightFormat::U16,
                Weights::U8 => WeightFormat::U8,
            },
        },
        key_tolerance: a.key_tolerance,
        max_key_angle: a.max_key_angle,
        detail,
    };
    let (p, summary) = riggs::asset::export::export(&input, &a.input, &settings, &targets)
        .with_context(|| format!("{}: refusing to export", a.input.display()))?;
    if let (Some(times), Some(out)) = (&dump_times, &a.dump_out) {
        let d = report::dump_skinned(&p.written, times, p.diagonal);
        write_atomic(out, serde_json::to_string(&d)?.as_bytes())?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&summary)?);
        return Ok(());
    }
    for n in &summary.notes {
        eprintln!("note: {}: {n}", a.input.display());
    }
    for w in [&summary.glb, &summary.usd].into_iter().flatten() {
        println!("wrote {} ({} bytes)", w.path, w.bytes);
    }
    let s = &summary;
    println!(
        "{} joints, {} vertices ({} triangles), {} splats; keys {} -> {} ({} removed, {} still channels dropped, worst key error {:.3e})",
        s.joints, s.vertices, s.triangles, s.splats, s.keys_before, s.keys_after, s.keys_removed, s.channels_dropped, s.key_error_max
    );
    println!(
        "as written vs input motion over {} frames: RMSE {:.2e} % of diagonal, max {:.2e} %",
        s.frames_compared, s.rmse_percent_diagonal, s.max_error_percent_diagonal
    );
    if let Some(png) = &s.preview {
        println!("wrote {png}");
    }
    if let Some(d) = &s.detail {
        println!(
            "vs the capture: RMSE {:.3} % of diagonal without morphs, {:.3} % with {} targets ({:.1} % of the residual energy)",
            d.rmse_percent_diagonal_without,
            d.rmse_percent_diagonal_with,
            d.targets,
            100.0 * d.energy_kept
        );
    }
    Ok(())
}
