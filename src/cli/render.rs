use anyhow::Context;
use glam::Vec3;
use riggs::render::{self, bench as rbench, png::save_png, Params};
use riggs::scene::Camera;
use std::path::{Path, PathBuf};

/// Arguments of `riggs render`.
#[derive(clap::Args)]
#[command(
    after_help = "Renders a Gaussian PLY, or the splats of an exported GLB posed at --time, from an orbit camera around the Gaussians' centre (or from --eye towards --target).\n\nExamples:\n  riggs render scene.ply --out img.png\n  riggs render scene.ply --azimuth 45 --elevation 30 --size 800 --out img.png\n  riggs render scene.ply --turntable 8 --out turn.png   (writes turn_000.png ... turn_007.png)\n  riggs render out/asset.glb --time 0.5 --out pose.png\n  riggs render out/asset.glb --eye 0,1,3 --target 0,0.5,0 --fov 45 --out view.png"
)]
pub struct Args {
    /// A 3DGS Gaussian PLY, or a GLB/glTF whose KHR_gaussian_splatting splats follow its skin.
    pub input: PathBuf,
    /// Output PNG (with --turntable, the frame number is added before the extension).
    #[arg(long)]
    pub out: PathBuf,
    /// Image width and height in pixels.
    #[arg(long, default_value_t = 512)]
    pub size: u32,
    /// Camera azimuth around +Y in degrees (0 looks from +Z).
    #[arg(long, default_value_t = 0.0)]
    pub azimuth: f32,
    /// Camera elevation in degrees.
    #[arg(long, default_value_t = 20.0)]
    pub elevation: f32,
    /// Distance from the centre (default: the bounding sphere fills the view).
    #[arg(long)]
    pub distance: Option<f32>,
    /// Horizontal field of view in degrees.
    #[arg(long, default_value_t = 40.0)]
    pub fov: f32,
    /// Background colour as r,g,b in [0, 1].
    #[arg(long, default_value = "1,1,1", value_parser = parse_rgb)]
    pub background: [f32; 3],
    /// Write RGBA with the coverage as alpha.
    #[arg(long)]
    pub alpha: bool,
    /// Render N views evenly spaced in azimuth, starting at --azimuth.
    #[arg(long)]
    pub turntable: Option<u32>,
    /// Camera position x,y,z (with --target; replaces the orbit camera).
    #[arg(long, value_parser = parse_xyz, requires = "target", conflicts_with = "turntable", allow_hyphen_values = true)]
    pub eye: Option<[f32; 3]>,
    /// The point the camera looks at, x,y,z (with --eye; +Y stays up).
    #[arg(long, value_parser = parse_xyz, requires = "eye", allow_hyphen_values = true)]
    pub target: Option<[f32; 3]>,
    /// GLB/glTF input: seconds into the clip at which the splats are posed.
    #[arg(long, default_value_t = 0.0)]
    pub time: f32,
    /// GLB/glTF input: the clip, by name or index (default: the first).
    #[arg(long)]
    pub clip: Option<String>,
}

fn parse_xyz(s: &str) -> Result<[f32; 3], String> {
    three(s, f32::is_finite, "three finite numbers like 0,1,3")
}

/// The Gaussians to draw: a PLY as it is, a glTF's splats posed at `time` of `clip`.
fn load(a: &Args) -> anyhow::Result<riggs::scene::Gaussians> {
    let ext = a
        .input
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(ext.as_deref(), Some("glb" | "gltf")) {
        return Ok(riggs::io::gaussian_ply::read(&a.input)?);
    }
    anyhow::ensure!(
        a.time.is_finite(),
        "--time {} must be finite seconds",
        a.time
    );
    let read = riggs::io::gltf::read(&a.input)?;
    let asset = &read.asset;
    // A file without clips still draws, in its rest pose.
    let rest = riggs_exporters::Clip::default();
    let clip = if asset.clips.is_empty() && a.clip.is_none() {
        &rest
    } else {
        riggs::io::gltf::pick_clip(asset, a.clip.as_deref())
            .map_err(|e| anyhow::anyhow!("{}: {e}", a.input.display()))?
    };
    let splats = asset.posed_splats(clip, a.time).ok_or_else(|| {
        anyhow::anyhow!(
            "{}: holds no KHR_gaussian_splatting splats that follow its skin: nothing to render{}",
            a.input.display(),
            if read.notes.is_empty() {
                String::new()
            } else {
                format!(" ({})", read.notes.join("; "))
            }
        )
    })?;
    Ok(riggs::asset::gaussians_of(&splats))
}

fn parse_rgb(s: &str) -> Result<[f32; 3], String> {
    three(
        s,
        |c| (0.0..=1.0).contains(&c),
        "three numbers in [0, 1] like 1,1,1",
    )
}

/// `a,b,c` as three numbers that each pass `ok`; else an error saying it wants `want`.
fn three(s: &str, ok: fn(f32) -> bool, want: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>().map_err(|e| format!("{t:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match v[..] {
        [a, b, c] if v.iter().all(|x| ok(*x)) => Ok([a, b, c]),
        _ => Err(format!("{s:?}: want {want}")),
    }
}

/// Centre and radius of the central 96% of the points per axis (robust to stray splats).
fn frame(points: &[[f32; 3]]) -> (Vec3, f32) {
    if points.is_empty() {
        return (Vec3::ZERO, 1.0);
    }
    let mut lo = [0.0f32; 3];
    let mut hi = [0.0f32; 3];
    for a in 0..3 {
        let mut v: Vec<f32> = points.iter().map(|p| p[a]).collect();
        v.sort_unstable_by(f32::total_cmp);
        lo[a] = v[v.len() * 2 / 100];
        hi[a] = v[(v.len() * 98 / 100).min(v.len() - 1)];
    }
    let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
    (0.5 * (lo + hi), (0.5 * (hi - lo).length()).max(1e-6))
}

/// `img.png` -> `img_003.png`.
fn numbered(out: &Path, i: u32) -> PathBuf {
    let mut name = out.file_stem().unwrap_or_default().to_os_string();
    name.push(format!("_{i:03}."));
    name.push(out.extension().unwrap_or(std::ffi::OsStr::new("png")));
    out.with_file_name(name)
}

/// Runs `riggs render`.
pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=16384).contains(&a.size),
        "--size {} must be in 1..=16384",
        a.size
    );
    anyhow::ensure!(
        a.fov > 0.0 && a.fov < 179.0,
        "--fov {} must be in (0, 179) degrees",
        a.fov
    );
    anyhow::ensure!(a.turntable != Some(0), "--turntable needs at least 1 view");
    anyhow::ensure!(
        a.azimuth.is_finite() && a.elevation.is_finite(),
        "--azimuth {} and --elevation {} must be finite degrees",
        a.azimuth,
        a.elevation
    );
    let g = load(&a)?;
    g.validate()
        .with_context(|| format!("{}", a.input.display()))?;
    anyhow::ensure!(
        !g.is_empty(),
        "{}: holds no Gaussians: nothing to render",
        a.input.display()
    );
    let params = Params::from(&g);
    let (centre, radius) = frame(&g.positions);
    let fov = a.fov.to_radians();
    let dist = a.distance.unwrap_or(1.1 * radius / (0.5 * fov).sin());
    anyhow::ensure!(
        dist.is_finite() && dist > 0.0,
        "--distance {dist} must be positive"
    );
    let views = a.turntable.unwrap_or(1);
    for i in 0..views {
        let az = (a.azimuth + 360.0 * i as f32 / views as f32).to_radians();
        let el = a.elevation.to_radians();
        let (eye, target) = match (a.eye, a.target) {
            (Some(e), Some(t)) => (Vec3::from(e), Vec3::from(t)),
            _ => (
                centre + dist * Vec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos()),
                centre,
            ),
        };
        let dir = (target - eye).normalize_or_zero();
        anyhow::ensure!(dir != Vec3::ZERO, "--eye and --target are the same point");
        // Looking straight up or down: any horizontal up vector works.
        let up = if dir.y.abs() > 1.0 - 1e-8 {
            Vec3::Z
        } else {
            Vec3::Y
        };
        let cam = Camera::look_at(a.size, a.size, fov, eye, target, up);
        let out = render::forward(&params, &cam, a.background)?;
        let path = if a.turntable.is_some() {
            numbered(&a.out, i)
        } else {
            a.out.clone()
        };
        save_png(
            &path,
            a.size,
            a.size,
            &out.rgb,
            a.alpha.then_some(&out.alpha[..]),
        )?;
        eprintln!(
            "{}: {} of {} Gaussians visible",
            path.display(),
            out.stats().visible,
            params.len()
        );
    }
    Ok(())
}

/// Arguments of `riggs bench render`.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  riggs bench render\n  riggs bench render --sizes 400 --gaussians 50k --threads 2\n  riggs bench render --json > bench.json"
)]
pub struct BenchArgs {
    /// Square image sides, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "200,400,800")]
    pub sizes: Vec<u32>,
    /// Scene sizes, comma-separated; k and M suffixes allowed.
    #[arg(long, value_delimiter = ',', default_value = "10k,50k,100k,1M", value_parser = parse_count)]
    pub gaussians: Vec<usize>,
    /// CPU thread counts, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub threads: Vec<usize>,
    /// Timed repeats per row (median reported).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// SH degree of the scene (0..=3).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=3))]
    pub sh_degree: u8,
    /// Anisotropic Gaussians instead of isotropic ones.
    #[arg(long)]
    pub anisotropic: bool,
    /// Skip the CPU rows.
    #[arg(long)]
    pub no_cpu: bool,
    /// Skip the wgpu rows.
    #[arg(long)]
    pub no_wgpu: bool,
    /// Print one JSON document, {"adapter", "rows": [...]}, instead of a table.
    #[arg(long)]
    pub json: bool,
}

fn parse_count(s: &str) -> Result<usize, String> {
    let t = s.trim();
    let (num, mul) = match t.chars().last() {
        Some('k' | 'K') => (&t[..t.len() - 1], 1_000.0),
        Some('m' | 'M') => (&t[..t.len() - 1], 1_000_000.0),
        _ => (t, 1.0),
    };
    let v: f64 = num.parse().map_err(|e| format!("{s:?}: {e}"))?;
    if !(v * mul >= 0.0 && v * mul <= 1e8) {
        return Err(format!("{s:?}: want 0..100M Gaussians"));
    }
    Ok((v * mul).round() as usize)
}

/// Runs `riggs bench render`.
pub fn bench(a: BenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.sizes.iter().all(|&s| (1..=8192).contains(&s)),
        "--sizes must be in 1..=8192"
    );
    anyhow::ensure!(
        a.threads.iter().all(|&t| (1..=1024).contains(&t)),
        "--threads must be in 1..=1024"
    );
    let cfg = rbench::Config {
        sizes: a.sizes,
        gaussians: a.gaussians,
        threads: a.threads,
        repeats: a.repeats,
        sh_degree: a.sh_degree,
        anisotropic: a.anisotropic,
    };
    if !a.json {
        println!(
            "{:>9} {:>9} {:>7} {:>7} {:>10} {:>11} {:>10} {:>8} {:>8} {:>9} {:>8} {:>10}",
            "size",
            "gaussians",
            "backend",
            "threads",
            "fwd ms",
            "bwd ms",
            "fwd+bwd",
            "proj ms",
            "bin ms",
            "blend ms",
            "peak MiB",
            "blend/peak"
        );
    }
    let rows = std::cell::RefCell::new(Vec::new());
    let print = |r: rbench::Row| {
        if a.json {
            rows.borrow_mut().push(r);
        } else {
            // The wgpu rows have no CPU-side breakdown.
            let cpu = r.backend == "cpu";
            let part = |v: f64, prec: usize| {
                if cpu {
                    format!("{v:.prec$}")
                } else {
                    "-".into()
                }
            };
            println!(
                "{:>9} {:>9} {:>7} {:>7} {:>10.2} {:>11.2} {:>10.2} {:>8} {:>8} {:>9} {:>8.0} {:>10}",
                format!("{}x{}", r.width, r.height),
                r.gaussians,
                r.backend,
                r.threads,
                r.forward_ms,
                r.backward_ms,
                r.forward_ms + r.backward_ms,
                part(r.project_ms, 2),
                part(r.bin_ms, 2),
                part(r.blend_ms, 2),
                r.peak_mib,
                if cpu {
                    format!("{:.2}%", 100.0 * r.peak_fraction)
                } else {
                    "-".into()
                }
            );
        }
    };
    if !a.no_cpu {
        rbench::run_cpu(&cfg, print)?;
    }
    let mut adapter = None;
    if !a.no_wgpu {
        match render::gpu::Gpu::new()? {
            Some(gpu) => {
                if !a.json {
                    println!("wgpu adapter: {}", gpu.adapter);
                }
                adapter = Some(gpu.adapter.clone());
                rbench::run_wgpu(&cfg, &gpu, print)?;
            }
            None => eprintln!("no wgpu adapter: wgpu rows skipped"),
        }
    }
    if a.json {
        let doc = serde_json::json!({"adapter": adapter, "rows": rows.into_inner()});
        println!("{doc}");
    }
    Ok(())
}
