//! Stage 0 for real captures: a video into a dataset riggs reads. Frames come out of the video
//! with ffmpeg (evenly spaced), the object's masks from a folder or a chroma key, and the
//! cameras from COLMAP (CPU SIFT features kept off the moving object by the masks, sequential
//! matching, the incremental mapper), all written as a nerfstudio `transforms.json` beside
//! the COLMAP model, with a picture of the recovered camera path over the sparse points.
//! Everything is built in a temporary folder beside the output and renamed into place only
//! when every step worked, so a failed capture leaves nothing half-written.

use crate::io::colmap;
use crate::io::dnerf::{read_with, DatasetOptions, Layout};
use crate::io::masks::ChromaKey;
use crate::io::nerfstudio::natural;
use crate::progress::{Event, Progress};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::Command;

/// How a video is prepared.
#[derive(Clone, Debug, PartialEq)]
pub struct PrepareOptions {
    /// Frames per second to take from the video (None: every frame, up to `max_frames`).
    pub fps: Option<f64>,
    /// Most frames to take, evenly spaced over the video.
    pub max_frames: usize,
    /// A folder with one mask per video frame (white = object), in the frames' order.
    pub masks: Option<PathBuf>,
    /// The masks mark what to ignore (black = object).
    pub invert_masks: bool,
    /// A backdrop colour to key the object out of, when there are no masks.
    pub key: Option<ChromaKey>,
}

impl Default for PrepareOptions {
    fn default() -> Self {
        PrepareOptions {
            fps: None,
            max_frames: 150,
            masks: None,
            invert_masks: false,
            key: None,
        }
    }
}

/// Why a video could not be prepared; each names the step and what to change.
#[derive(Debug, thiserror::Error)]
pub enum PrepareError {
    /// A tool riggs runs is not installed.
    #[error("{tool} is not installed (Debian package {package}; tools/setup.sh installs it)")]
    Missing {
        /// The program.
        tool: &'static str,
        /// Its package.
        package: &'static str,
    },
    /// The inputs or options are unusable.
    #[error("{0}")]
    Input(String),
    /// A step failed.
    #[error("{step}: {problem}")]
    Step {
        /// ffmpeg, feature extraction, matching, mapping, reading back.
        step: &'static str,
        /// What happened and what to change.
        problem: String,
    },
    /// Reading back what was written.
    #[error(transparent)]
    Io(#[from] crate::io::IoError),
}

/// What was prepared.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PrepareReport {
    /// Frames taken from the video.
    pub frames: usize,
    /// Frames COLMAP registered.
    pub registered: usize,
    /// The video's frame rate and the rate of the frames taken.
    pub video_fps: f64,
    /// Frames per second of the dataset.
    pub fps: f64,
    /// Seconds per step.
    pub seconds: Vec<(String, f64)>,
}

fn which(tool: &'static str, package: &'static str) -> Result<(), PrepareError> {
    let found = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join(tool).is_file()))
        .unwrap_or(false);
    if found {
        Ok(())
    } else {
        Err(PrepareError::Missing { tool, package })
    }
}

/// Runs a program, returning its stdout; a failure names `step` and the end of its stderr.
fn run(step: &'static str, cmd: &mut Command) -> Result<String, PrepareError> {
    let out = cmd
        .env("QT_QPA_PLATFORM", "offscreen")
        .output()
        .map_err(|e| PrepareError::Step {
            step,
            problem: format!("could not start {:?}: {e}", cmd.get_program()),
        })?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let tail: Vec<&str> = err.lines().rev().take(6).collect();
        return Err(PrepareError::Step {
            step,
            problem: format!(
                "{:?} failed ({}): {}",
                cmd.get_program(),
                out.status,
                tail.into_iter().rev().collect::<Vec<_>>().join(" / ")
            ),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The video's frame rate and frame count, from ffprobe.
fn probe(video: &Path) -> Result<(f64, usize), PrepareError> {
    let out = run(
        "reading the video",
        Command::new("ffprobe")
            .args(["-v", "error", "-select_streams", "v:0", "-count_packets"])
            .args([
                "-show_entries",
                "stream=r_frame_rate,nb_read_packets",
                "-of",
                "json",
            ])
            .arg(video),
    )?;
    let bad = |what: &str| PrepareError::Step {
        step: "reading the video",
        problem: format!(
            "{}: ffprobe gave no {what}: is it a video?",
            video.display()
        ),
    };
    let v: serde_json::Value = serde_json::from_str(&out).map_err(|_| bad("answer"))?;
    let s = v["streams"].get(0).ok_or_else(|| bad("video stream"))?;
    let rate = s["r_frame_rate"]
        .as_str()
        .ok_or_else(|| bad("frame rate"))?;
    let fps = match rate.split_once('/') {
        Some((a, b)) => a.parse::<f64>().unwrap_or(0.0) / b.parse::<f64>().unwrap_or(0.0),
        None => rate.parse().unwrap_or(0.0),
    };
    let n: usize = s["nb_read_packets"]
        .as_str()
        .and_then(|n| n.parse().ok())
        .ok_or_else(|| bad("frame count"))?;
    if !(fps.is_finite() && fps > 0.0) || n == 0 {
        return Err(bad("frames"));
    }
    Ok((fps, n))
}

/// Prepares `video` into the dataset folder `out` (which must not exist yet).
pub fn prepare(
    video: &Path,
    out: &Path,
    o: &PrepareOptions,
    progress: Progress,
) -> Result<PrepareReport, PrepareError> {
    for (tool, package) in [
        ("ffmpeg", "ffmpeg"),
        ("ffprobe", "ffmpeg"),
        ("colmap", "colmap"),
    ] {
        which(tool, package)?;
    }
    if !video.is_file() {
        return Err(PrepareError::Input(format!(
            "{}: no such video file",
            video.display()
        )));
    }
    if out.exists() {
        return Err(PrepareError::Input(format!(
            "{} already exists: give a new folder for the dataset",
            out.display()
        )));
    }
    if o.max_frames < 2 {
        return Err(PrepareError::Input(
            "--max-frames must be at least 2".into(),
        ));
    }
    if o.masks.is_none() && o.key.is_none() {
        return Err(PrepareError::Input(
            "a video has no alpha: give the object's masks (--masks DIR, one per video frame) or a backdrop colour (--key green|blue|R,G,B)".into(),
        ));
    }
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let work = out.with_file_name(format!(".{name}.partial"));
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(work.join("images")).map_err(|e| crate::io::IoError::os(&work, e))?;
    let result = steps(video, &work, o, progress);
    match result {
        Ok(report) => {
            std::fs::rename(&work, out).map_err(|e| crate::io::IoError::os(out, e))?;
            Ok(report)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&work);
            Err(e)
        }
    }
}

fn steps(
    video: &Path,
    work: &Path,
    o: &PrepareOptions,
    progress: Progress,
) -> Result<PrepareReport, PrepareError> {
    let mut seconds: Vec<(String, f64)> = Vec::new();
    let io = |p: &Path, e: std::io::Error| PrepareError::Io(crate::io::IoError::os(p, e));

    let t = std::time::Instant::now();
    progress(Event::Start {
        step: "frames",
        total: 0,
    });
    let (video_fps, total) = probe(video)?;
    let step = match o.fps {
        Some(f) if !(f.is_finite() && f > 0.0) => {
            return Err(PrepareError::Input(format!(
                "--fps {f} must be a positive frame rate"
            )))
        }
        Some(f) => ((video_fps / f).round() as usize).max(1),
        None => 1,
    }
    .max(total.div_ceil(o.max_frames));
    run(
        "extracting frames",
        Command::new("ffmpeg")
            .args(["-v", "error", "-i"])
            .arg(video)
            .args([
                "-vf",
                &format!("select=not(mod(n\\,{step}))"),
                "-vsync",
                "vfr",
                "-start_number",
                "0",
            ])
            .arg(work.join("images/frame_%05d.png")),
    )?;
    let mut frames: Vec<String> = std::fs::read_dir(work.join("images"))
        .map_err(|e| io(work, e))?
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .collect();
    frames.sort_by(|a, b| natural(a, b));
    if frames.len() < 2 {
        return Err(PrepareError::Step {
            step: "extracting frames",
            problem: format!(
                "{} frames came out of {}: riggs needs a video of at least 2",
                frames.len(),
                video.display()
            ),
        });
    }
    progress(Event::Finish { step: "frames" });
    seconds.push(("frames".into(), t.elapsed().as_secs_f64()));

    // The object's masks, named like the frames.
    let t = std::time::Instant::now();
    progress(Event::Start {
        step: "masks",
        total: frames.len() as u64,
    });
    std::fs::create_dir_all(work.join("masks")).map_err(|e| io(work, e))?;
    std::fs::create_dir_all(work.join("colmap_masks")).map_err(|e| io(work, e))?;
    let sources: Option<Vec<PathBuf>> = match &o.masks {
        None => None,
        Some(dir) => {
            let mut m: Vec<PathBuf> = std::fs::read_dir(dir)
                .map_err(|e| io(dir, e))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file())
                .collect();
            m.sort_by(|a, b| natural(&a.to_string_lossy(), &b.to_string_lossy()));
            let picked: Vec<PathBuf> = if m.len() == frames.len() {
                m
            } else if m.len() >= total {
                (0..frames.len()).map(|k| m[k * step].clone()).collect()
            } else {
                return Err(PrepareError::Input(format!(
                    "{} holds {} masks; the video has {total} frames (and {} are taken): give one mask per video frame",
                    dir.display(),
                    m.len(),
                    frames.len()
                )));
            };
            Some(picked)
        }
    };
    for (k, f) in frames.iter().enumerate() {
        let frame = work.join("images").join(f);
        let (mut rgba, _) = crate::io::masks::decode_checked(&frame)?;
        let mask = match &sources {
            Some(src) => crate::io::masks::Mask::File {
                path: src[k].clone(),
                invert: o.invert_masks,
            },
            None => crate::io::masks::Mask::Key(o.key.unwrap_or(ChromaKey {
                rgb: [0.0, 1.0, 0.0],
                tolerance: ChromaKey::TOLERANCE,
            })),
        };
        crate::io::masks::apply(&mut rgba, &frame, &mask)?;
        let (w, h) = rgba.dimensions();
        let alpha: Vec<u8> = rgba
            .pixels()
            .map(|p| (p.0[3].clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect();
        let save = |path: PathBuf, px: Vec<u8>| -> Result<(), PrepareError> {
            image::GrayImage::from_raw(w, h, px)
                .ok_or_else(|| PrepareError::Input("mask size".into()))?
                .save(&path)
                .map_err(|e| PrepareError::Input(format!("{}: {e}", path.display())))
        };
        save(work.join("masks").join(f), alpha.clone())?;
        // COLMAP keeps features where its mask is white: the static background.
        save(
            work.join("colmap_masks").join(format!("{f}.png")),
            alpha
                .iter()
                .map(|a| if *a > 127 { 0 } else { 255 })
                .collect(),
        )?;
        progress(Event::Advance {
            step: "masks",
            done: k as u64 + 1,
            status: None,
        });
    }
    progress(Event::Finish { step: "masks" });
    seconds.push(("masks".into(), t.elapsed().as_secs_f64()));

    let db = work.join("colmap.db");
    let colmap =
        |step: &'static str, label: &'static str, args: &[&str]| -> Result<f64, PrepareError> {
            let t = std::time::Instant::now();
            progress(Event::Start {
                step: label,
                total: 0,
            });
            let mut c = Command::new("colmap");
            c.args(args);
            run(step, &mut c)?;
            progress(Event::Finish { step: label });
            Ok(t.elapsed().as_secs_f64())
        };
    let (db_s, images_s, masks_s) = (
        db.to_string_lossy().into_owned(),
        work.join("images").to_string_lossy().into_owned(),
        work.join("colmap_masks").to_string_lossy().into_owned(),
    );
    let s = colmap(
        "COLMAP feature extraction",
        "features",
        &[
            "feature_extractor",
            "--database_path",
            &db_s,
            "--image_path",
            &images_s,
            "--ImageReader.mask_path",
            &masks_s,
            "--ImageReader.single_camera",
            "1",
            "--ImageReader.camera_model",
            "SIMPLE_RADIAL",
            "--SiftExtraction.use_gpu",
            "0",
        ],
    )?;
    seconds.push(("features".into(), s));
    let s = colmap(
        "COLMAP matching",
        "matching",
        &[
            "sequential_matcher",
            "--database_path",
            &db_s,
            "--SiftMatching.use_gpu",
            "0",
            "--SequentialMatching.overlap",
            "12",
        ],
    )?;
    seconds.push(("matching".into(), s));
    let sparse = work.join("sparse");
    std::fs::create_dir_all(&sparse).map_err(|e| io(&sparse, e))?;
    let sparse_s = sparse.to_string_lossy().into_owned();
    let s = colmap(
        "COLMAP mapping",
        "mapping",
        &[
            "mapper",
            "--database_path",
            &db_s,
            "--image_path",
            &images_s,
            "--output_path",
            &sparse_s,
        ],
    )?;
    seconds.push(("mapping".into(), s));
    // The mapper may leave several disconnected models: keep the one with most images.
    let mut best: Option<(usize, PathBuf)> = None;
    for e in std::fs::read_dir(&sparse)
        .map_err(|e| io(&sparse, e))?
        .flatten()
    {
        let p = e.path();
        if let Ok(n) = colmap::registered(&p) {
            if best.as_ref().is_none_or(|(m, _)| n > *m) {
                best = Some((n, p));
            }
        }
    }
    let Some((registered, model)) = best else {
        return Err(PrepareError::Step {
            step: "COLMAP mapping",
            problem: "COLMAP registered no frames: film more of the static surroundings (texture, not a blank wall), move the camera around the object instead of turning it in place, and keep the object's masks tight".into(),
        });
    };
    if registered < frames.len() {
        return Err(PrepareError::Step {
            step: "COLMAP mapping",
            problem: format!(
                "COLMAP registered {registered} of {} frames: move the camera more slowly (or take more frames with --fps), keep textured background in view, and check that the masks cover only the object",
                frames.len()
            ),
        });
    }
    let zero = sparse.join("0");
    if model != zero {
        let _ = std::fs::remove_dir_all(&zero);
        std::fs::rename(&model, &zero).map_err(|e| io(&zero, e))?;
    }
    // Only COLMAP needed these; the dataset keeps the model.
    let _ = std::fs::remove_dir_all(work.join("colmap_masks"));
    let _ = std::fs::remove_file(&db);

    // Read back through riggs' own COLMAP reader and write the nerfstudio file it reads first.
    let t = std::time::Instant::now();
    let fps = video_fps / step as f64;
    let ds = read_with(
        work,
        &DatasetOptions {
            fps: Some(fps),
            ..DatasetOptions::default()
        },
    )
    .map_err(|e| PrepareError::Step {
        step: "reading the cameras back",
        problem: e.to_string(),
    })?;
    debug_assert_eq!(ds.layout, Layout::Colmap);
    let mut all: Vec<&crate::io::dnerf::Frame> =
        ds.splits.iter().flat_map(|(_, f)| f.iter()).collect();
    all.sort_by(|a, b| a.time.total_cmp(&b.time));
    // The upright world riggs turned the cameras into is kept as the file's world.
    let rows = |m: glam::Mat4| -> Vec<Vec<f64>> {
        let a = m.as_dmat4().transpose().to_cols_array_2d();
        a.iter().map(|r| r.to_vec()).collect()
    };
    let frames_json: Vec<serde_json::Value> = all
        .iter()
        .map(|f| {
            let rel = |p: &Path| p.strip_prefix(work).unwrap_or(p).to_string_lossy().into_owned();
            let c = &f.camera;
            let mut v = json!({
                "file_path": rel(&f.image),
                "mask_path": format!("masks/{}", f.image.file_name().unwrap_or_default().to_string_lossy()),
                "transform_matrix": rows(c.cam_to_world),
                "fl_x": c.fx, "fl_y": c.fy, "cx": c.cx, "cy": c.cy,
            });
            match f.lens {
                Some(crate::io::lens::Distortion::Brown { k, p }) => {
                    v["camera_model"] = json!("OPENCV");
                    for (key, val) in [("k1", k[0]), ("k2", k[1]), ("k3", k[2]), ("p1", p[0]), ("p2", p[1])] {
                        v[key] = json!(val);
                    }
                }
                Some(crate::io::lens::Distortion::Fisheye { k }) => {
                    v["camera_model"] = json!("OPENCV_FISHEYE");
                    for (i, val) in k.iter().enumerate() {
                        v[format!("k{}", i + 1)] = json!(val);
                    }
                }
                None => v["camera_model"] = json!("PINHOLE"),
            }
            v
        })
        .collect();
    let doc = json!({"w": ds.width, "h": ds.height, "fps": fps, "frames": frames_json,
        "riggs_prepare": {"video": video.to_string_lossy(), "video_fps": video_fps, "every_nth_frame": step,
                          "units": ds.units()}});
    let text =
        serde_json::to_string_pretty(&doc).map_err(|e| PrepareError::Input(e.to_string()))?;
    crate::io::write_atomic(&work.join("transforms.json"), text.as_bytes())?;
    camera_path_png(&all, &ds.points, &work.join("cameras.png"))?;
    seconds.push(("write".into(), t.elapsed().as_secs_f64()));
    Ok(PrepareReport {
        frames: frames.len(),
        registered,
        video_fps,
        fps,
        seconds,
    })
}

/// A top view (along up) of the camera centres, joined in time order, over the sparse points,
/// around the object at the origin.
fn camera_path_png(
    frames: &[&crate::io::dnerf::Frame],
    points: &[[f32; 3]],
    path: &Path,
) -> Result<(), PrepareError> {
    let size = 400u32;
    let mut img = image::RgbImage::from_pixel(size, size, image::Rgb([255, 255, 255]));
    let pts: Vec<(f32, f32)> = frames
        .iter()
        .map(|f| {
            let c = f.camera.cam_to_world.w_axis;
            (c.x, c.z)
        })
        .collect();
    let r = pts
        .iter()
        .map(|(x, z)| x.abs().max(z.abs()))
        .fold(1.0f32, f32::max)
        * 1.15;
    let to_px = |(x, z): (f32, f32)| {
        (
            ((x / r * 0.5 + 0.5) * (size - 1) as f32) as i64,
            ((z / r * 0.5 + 0.5) * (size - 1) as f32) as i64,
        )
    };
    for p in points {
        let (x, y) = to_px((p[0], p[2]));
        if x >= 0 && y >= 0 && x < size as i64 && y < size as i64 {
            img.put_pixel(x as u32, y as u32, image::Rgb([150, 150, 150]));
        }
    }
    let mut dot = |(x, y): (i64, i64), rad: i64, c: [u8; 3]| {
        for dy in -rad..=rad {
            for dx in -rad..=rad {
                let (px, py) = (x + dx, y + dy);
                if dx * dx + dy * dy <= rad * rad
                    && px >= 0
                    && py >= 0
                    && px < size as i64
                    && py < size as i64
                {
                    img.put_pixel(px as u32, py as u32, image::Rgb(c));
                }
            }
        }
    };
    for w in pts.windows(2) {
        let (a, b) = (to_px(w[0]), to_px(w[1]));
        let n = (a.0 - b.0).abs().max((a.1 - b.1).abs()).max(1);
        for s in 0..=n {
            let t = s as f32 / n as f32;
            dot(
                (
                    (a.0 as f32 + (b.0 - a.0) as f32 * t) as i64,
                    (a.1 as f32 + (b.1 - a.1) as f32 * t) as i64,
                ),
                0,
                [120, 120, 120],
            );
        }
    }
    for (k, p) in pts.iter().enumerate() {
        let shade = (200.0 * k as f32 / pts.len().max(1) as f32) as u8;
        dot(to_px(*p), 3, [220, shade, 40]);
    }
    dot(to_px((0.0, 0.0)), 5, [30, 60, 220]);
    img.save(path)
        .map_err(|e| PrepareError::Input(format!("{}: {e}", path.display())))
}
