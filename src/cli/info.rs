use anyhow::Context;
use riggs::io::{bvh, dnerf, gaussian_ply, gltf, ground_truth, mesh_seq};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Arguments of `riggs info`.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  riggs info ../shared/data/gltf/CesiumMan.glb\n  riggs info ../shared/data/video/cesiumman --json\n  riggs info out/snake"
)]
pub struct Args {
    /// A D-NeRF dataset folder, mesh-sequence folder, Gaussian PLY (file or folder), glTF/GLB, BVH or ground-truth folder.
    pub path: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Up axis of a dataset's world (auto: read off the cameras; x, y, z, -x, -y, -z).
    #[arg(long, default_value = "auto", allow_hyphen_values = true)]
    pub up: riggs::scene::up::UpChoice,
}

/// Runs `riggs info`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let v =
        describe(&a.path, a.up).with_context(|| format!("cannot describe {}", a.path.display()))?;
    let mut text = String::new();
    if a.json {
        text = serde_json::to_string_pretty(&v)? + "\n";
    } else {
        print_text(&v, 0, &mut text);
    }
    // A reader that stops early (`riggs info X | head`) is not an error.
    use std::io::Write;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

fn print_text(v: &Value, indent: usize, out: &mut String) {
    let pad = " ".repeat(indent);
    if let Value::Object(m) = v {
        for (k, x) in m {
            match x {
                Value::Object(_) => {
                    *out += &format!("{pad}{k}:\n");
                    print_text(x, indent + 2, out);
                }
                Value::Array(items) if items.iter().any(Value::is_object) => {
                    *out += &format!("{pad}{k}:\n");
                    for it in items {
                        print_text(it, indent + 2, out);
                        out.push('\n');
                    }
                }
                _ => *out += &format!("{pad}{k}: {x}\n"),
            }
        }
    }
}

fn describe(p: &Path, up: riggs::scene::up::UpChoice) -> anyhow::Result<Value> {
    let ext = riggs::io::extension(p);
    if p.is_file() {
        return match ext.as_deref() {
            Some("glb" | "gltf") => {
                let g = gltf::read(p)?;
                let a = &g.asset;
                let mesh = a.mesh.as_ref();
                let clips: Vec<Value> = a
                    .clips
                    .iter()
                    .map(|c| {
                        let (t0, t1) = c.range().unwrap_or((0.0, 0.0));
                        let keys = c.channels.iter().map(|ch| ch.times.len()).max().unwrap_or(0);
                        json!({"name": c.name, "seconds": t1 - t0, "start": t0, "keys": keys, "channels": c.channels.len(),
                               "frames_at_24fps": gltf::frame_count(c, 24.0)})
                    })
                    .collect();
                let skel = crate::cli::skeleton_of(a);
                Ok(
                    json!({"kind": "gltf", "joints": a.joints.len(), "max_depth": skel.max_depth(),
                          "vertices": mesh.map_or(0, |m| m.positions.len()), "triangles": mesh.map_or(0, |m| m.indices.len() / 3),
                          "influences": mesh.map_or(0, |m| m.influences.k), "morph_targets": mesh.map_or(0, |m| m.morph_targets.len()),
                          "splats": a.splats.as_ref().map_or(0, |s| s.positions.len()),
                          "clips": clips, "notes": g.notes}),
                )
            }
            Some("bvh") => {
                let b = bvh::read(p)?;
                Ok(
                    json!({"kind": "bvh", "joints": b.len(), "max_depth": b.skeleton().max_depth(), "frames": b.frames,
                          "frame_time": b.frame_time, "fps": 1.0 / b.frame_time, "seconds": b.duration()}),
                )
            }
            Some("ply") => {
                let g = gaussian_ply::read(p)?;
                let iso = matches!(g.scales, riggs::scene::Scales::Isotropic(_));
                Ok(
                    json!({"kind": "gaussians", "elements": g.len(), "sh_degree": g.sh_degree, "isotropic": iso,
                          "bbox_diagonal": riggs::scene::bbox_diagonal(&g.positions)}),
                )
            }
            _ => anyhow::bail!("unknown file type (expected .glb, .gltf, .bvh, .ply or a folder)"),
        };
    }
    anyhow::ensure!(p.is_dir(), "no such file or folder");
    let mut out = serde_json::Map::new();
    // exists(), not is_file(): a split file that cannot be read must be reported, not skipped.
    if p.join("transforms_train.json").exists()
        || p.join("transforms.json").exists()
        || riggs::io::colmap::model_dir(p).is_some()
    {
        let ds = dnerf::read(p, up)?;
        let splits: serde_json::Map<String, Value> = ds
            .splits
            .iter()
            .map(|(n, f)| (n.clone(), json!({"frames": f.len(), "time_min": f.first().map(|x| x.time), "time_max": f.last().map(|x| x.time)})))
            .collect();
        out.insert("kind".into(), json!(ds.layout.name()));
        out.insert("units".into(), json!(ds.units()));
        if !ds.placement.is_identity() {
            out.insert(
                "placement".into(),
                json!({"centre": ds.placement.centre.to_array(), "scale": ds.placement.scale}),
            );
        }
        let masks: std::collections::BTreeSet<&str> = ds
            .splits
            .iter()
            .flat_map(|(_, f)| f.iter().map(|x| x.mask.describe()))
            .collect();
        out.insert("masks".into(), json!(masks));
        let lens = ds
            .splits
            .iter()
            .flat_map(|(_, f)| f.iter())
            .any(|x| x.lens.is_some());
        out.insert("distortion_removed_on_load".into(), json!(lens));
        out.insert("width".into(), json!(ds.width));
        out.insert("height".into(), json!(ds.height));
        out.insert(
            "cameras".into(),
            json!(ds.splits.iter().map(|(_, f)| f.len()).sum::<usize>()),
        );
        out.insert("splits".into(), Value::Object(splits));
        out.insert("up".into(), ds.world.to_json());
        out.insert("up_description".into(), json!(ds.world.describe()));
    }
    for gt_dir in [p.to_path_buf(), p.join("gt")] {
        if gt_dir.join(ground_truth::JSON_NAME).is_file() {
            let gt = ground_truth::read(&gt_dir)?;
            let s = &gt.sequence;
            let gtv = json!({"frames": s.frames(), "elements": s.n, "triangles": s.faces.len(), "joints": gt.skeleton.len(),
                             "moving_joints": gt.moving_joints(1e-5), "max_depth": gt.skeleton.max_depth(),
                             "seconds": s.times.last().copied().unwrap_or(0.0) - s.times.first().copied().unwrap_or(0.0)});
            if out.is_empty() {
                out.insert("kind".into(), json!("ground_truth"));
            }
            out.insert("ground_truth".into(), gtv);
            break;
        }
    }
    if !out.is_empty() {
        return Ok(Value::Object(out));
    }
    if p.join(riggs::rig::RIG_JSON).is_file() {
        let r = riggs::rig::Rig::load(p)?;
        let t = &r.animation.times;
        return Ok(
            json!({"kind": "rig", "joints": r.skeleton.len(), "max_depth": r.skeleton.max_depth(),
                  "sliding_joints": r.animation.sliding().iter().filter(|s| **s).count(),
                  "elements": r.rest_points.len(), "triangles": r.faces.len(), "gaussians": r.gaussians.is_some(),
                  "influences": r.weights.k, "frames": t.len(), "rest_frame": r.rest_frame,
                  "seconds": t.last().copied().unwrap_or(0.0) - t.first().copied().unwrap_or(0.0),
                  "metres_per_unit": r.metres_per_unit}),
        );
    }
    let plys = mesh_seq::natural_files(p, &["ply"])?;
    if let Some(first) = plys.first() {
        if gaussian_ply::is_gaussian(first)? {
            let (g, s) = gaussian_ply::read_sequence(p, 24.0)?;
            return Ok(
                json!({"kind": "gaussian_sequence", "frames": s.frames(), "elements": g.len(), "sh_degree": g.sh_degree}),
            );
        }
    }
    let s = mesh_seq::read(p, 24.0)?;
    Ok(
        json!({"kind": "mesh_sequence", "frames": s.frames(), "elements": s.n, "triangles": s.faces.len()}),
    )
}
