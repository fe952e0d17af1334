//! Writes a creature as a D-NeRF-format dataset: `transforms_{train,val,test}.json`, RGBA
//! PNGs from a monocular moving camera (orbiting and bobbing like D-NeRF's captures; val
//! and test from other cameras at times between the train times), the ground truth in
//! `gt/` (the folder format of `crate::io::ground_truth`) and a `preview.png` strip.

use super::creature::{train_times, Creature};
use super::raster::{render, RasterOptions};
use super::SynthError;
use crate::io::dnerf::{self, FrameOut, RgbaImage};
use crate::progress::{Event, Progress};
use crate::scene::up::{UpSource, WorldUp};
use crate::scene::Camera;
use glam::Vec3;
use rayon::prelude::*;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

/// Horizontal field of view of every camera (a 50 mm lens on a 36 mm sensor).
pub const CAMERA_ANGLE_X: f32 = 0.691_111_2;
/// Largest |normalised image coordinate| of any surface point in any view.
const FILL: f32 = 0.8;
/// Camera path jitter in degrees (seeded).
const JITTER_DEG: f32 = 1.5;
/// The lowest and highest camera elevation, in degrees, of either camera path.
const MIN_ELEVATION_DEG: f32 = 10.0;
/// See [`MIN_ELEVATION_DEG`].
const MAX_ELEVATION_DEG: f32 = 45.0;
/// Frames shown in `preview.png`.
const PREVIEW_FRAMES: usize = 4;

/// Colour behind the creature (alpha 0 there).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Background {
    /// RGB (1, 1, 1).
    White,
    /// RGB (0, 0, 0).
    Black,
}

impl Background {
    fn rgb(self) -> [f32; 3] {
        match self {
            Background::White => [1.0; 3],
            Background::Black => [0.0; 3],
        }
    }
}

/// What to write.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetOptions {
    /// Train times (frames of the ground truth), at least 2.
    pub frames: usize,
    /// Image width and height in pixels.
    pub size: u32,
    /// Train cameras per time (1 = monocular).
    pub views_per_time: usize,
    /// Background colour.
    pub background: Background,
    /// Seed of the camera path jitter.
    pub seed: u64,
    /// Supersampling per axis (1 = none).
    pub samples: u32,
    /// The written world's up direction: +Y is the zoo's own; +Z writes it as a Blender
    /// scene would. Cameras and ground truth are turned together, so the images are the same.
    pub world_up: glam::DVec3,
    /// How the camera moves from one time to the next.
    pub cameras: CameraPath,
}

/// How the camera moves from one time to the next.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CameraPath {
    /// A smooth orbit, as a person filming walks round (our videos).
    #[default]
    Orbit,
    /// A new direction every frame, uniform on the sphere band between the orbit's lowest and
    /// highest elevation: D-NeRF's synthetic scenes (RigGS' and SC-GS' benchmarks) do this, so
    /// one view per time still sees the object from all round.
    Teleport,
}

impl Default for DatasetOptions {
    fn default() -> Self {
        DatasetOptions {
            frames: 60,
            size: 200,
            views_per_time: 1,
            background: Background::White,
            seed: 0,
            samples: 3,
            world_up: glam::DVec3::Y,
            cameras: CameraPath::Orbit,
        }
    }
}

/// Figures of a written dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Ground-truth surface points (mesh vertices).
    pub vertices: usize,
    /// Mesh triangles.
    pub faces: usize,
    /// Skeleton joints.
    pub joints: usize,
    /// Joints that move over the clip (per `GroundTruth::moving_joints`).
    pub moving_joints: usize,
    /// Images per split (train, val, test).
    pub images: [usize; 3],
    /// Clip length in seconds.
    pub duration: f32,
    /// Camera distance from the creature's centre.
    pub camera_distance: f32,
}

/// One image to render.
struct Job {
    split: usize,
    index: usize,
    /// Normalised time.
    u: f32,
    /// Unit direction from the look-at centre to the camera.
    dir: Vec3,
}

const SPLITS: [&str; 3] = ["train", "val", "test"];

/// Tolerance of the moving-joint test on skinning matrices.
pub const MOVING_TOL: f32 = 1e-5;

/// Renders and writes the dataset of `creature` into `dir`, reporting each image to
/// `progress` (step "synth").
pub fn write(
    dir: &Path,
    creature: &Creature,
    opt: &DatasetOptions,
    progress: Progress,
) -> Result<Summary, SynthError> {
    check(opt)?;
    let done = AtomicU64::new(0);
    let mut gt = creature.ground_truth(opt.frames)?;
    // riggs' world (+Y up) -> the written one.
    let world = WorldUp::from_direction(opt.world_up, UpSource::Flag).inverse();
    let jobs = plan(opt);
    progress(Event::Start {
        step: "synth",
        total: jobs.len() as u64,
    });
    let posed: Vec<Vec<Vec3>> = jobs.par_iter().map(|j| creature.vertices_at(j.u)).collect();
    // Frame every view alike: one look-at centre and one distance for all cameras.
    let all: Vec<[f32; 3]> = posed.iter().flatten().map(|v| v.to_array()).collect();
    let (lo, hi) = crate::scene::bbox(&all);
    let centre = (Vec3::from(lo) + Vec3::from(hi)) * 0.5;
    let t = (0.5 * CAMERA_ANGLE_X).tan() * FILL;
    let mut distance = 0.0f32;
    for (j, verts) in jobs.iter().zip(&posed) {
        let (right, up) = basis(j.dir);
        for &p in verts {
            let q = p - centre;
            let m = q.dot(right).abs().max(q.dot(up).abs());
            distance = distance.max(q.dot(j.dir) + m / t);
        }
    }
    let distance = distance.max(1e-3);
    // In f64, so that a camera's image-right vector is horizontal to the last digit: a world
    // written tilted then reads back upright as exactly the cameras it was rendered with.
    let cam_to_world = |j: &Job| {
        let (eye, target) = ((centre + j.dir * distance).as_dvec3(), centre.as_dvec3());
        let mut m = glam::DMat4::look_at_rh(eye, target, glam::DVec3::Y).inverse();
        (m.x_axis.w, m.y_axis.w, m.z_axis.w, m.w_axis.w) = (0.0, 0.0, 0.0, 1.0);
        m
    };
    let camera = |j: &Job| {
        let mut c = Camera::from_fov_x(opt.size, opt.size, CAMERA_ANGLE_X, glam::Mat4::IDENTITY);
        c.cam_to_world = cam_to_world(j).as_mat4();
        c
    };
    let raster = RasterOptions {
        samples: opt.samples,
        background: opt.background.rgb(),
        ..RasterOptions::default()
    };
    let preview_idx: Vec<usize> = (0..PREVIEW_FRAMES.min(opt.frames))
        .map(|k| k * (opt.frames - 1) / (PREVIEW_FRAMES - 1).max(1) * opt.views_per_time)
        .collect();
    let results: Vec<Result<Option<(usize, RgbaImage)>, SynthError>> = jobs
        .par_iter()
        .zip(&posed)
        .map(|(j, verts)| {
            let img = render(
                &camera(j),
                verts,
                &creature.mesh.faces,
                &creature.mesh.colors,
                &raster,
            );
            let path = dir
                .join(SPLITS[j.split])
                .join(format!("r_{:03}.png", j.index));
            dnerf::save_image(&path, &img)?;
            progress(Event::Advance {
                step: "synth",
                done: done.fetch_add(1, Ordering::Relaxed) + 1,
                status: None,
            });
            Ok((j.split == 0 && preview_idx.contains(&j.index)).then_some((j.index, img)))
        })
        .collect();
    progress(Event::Finish { step: "synth" });
    let mut previews = Vec::new();
    for r in results {
        previews.extend(r?);
    }
    previews.sort_by_key(|p| p.0);
    let mut images = [0usize; 3];
    for (s, name) in SPLITS.iter().enumerate() {
        let frames: Vec<(String, &Job)> = jobs
            .iter()
            .filter(|j| j.split == s)
            .map(|j| (format!("./{name}/r_{:03}", j.index), j))
            .collect();
        images[s] = frames.len();
        let out: Vec<FrameOut> = frames
            .iter()
            .map(|(p, j)| FrameOut {
                file_path: p,
                time: j.u,
                cam_to_world: world.camera(cam_to_world(j)),
            })
            .collect();
        dnerf::write_split(dir, name, CAMERA_ANGLE_X, &out)?;
    }
    let gt_dir = dir.join("gt");
    gt.turn(&world);
    crate::io::ground_truth::write(&gt_dir, &gt)?;
    let moving = gt.moving_joints(MOVING_TOL);
    let names = |js: &[usize]| -> Vec<String> {
        js.iter()
            .map(|&j| creature.skeleton.names[j].clone())
            .collect()
    };
    let meta = serde_json::json!({
        "creature": creature.name,
        "duration_s": creature.duration,
        "time_definition": "time in transforms_*.json = seconds / duration_s",
        "static_joints": names(&creature.static_joints),
        "prismatic_joints": names(&creature.prismatic_joints),
        "moving_joints": moving,
        "moving_tolerance": MOVING_TOL,
        "seed": opt.seed,
        "camera_distance": distance,
        "look_at": world.point(centre.to_array()),
        "up": world.point([0.0, 1.0, 0.0]),
        "images": {"train": images[0], "val": images[1], "test": images[2]},
        "views_per_time": opt.views_per_time,
    });
    let meta_path = gt_dir.join("creature.json");
    let text = serde_json::to_string_pretty(&meta)
        .map_err(|e| crate::io::IoError::format(&meta_path, "encode", e.to_string()))?;
    crate::io::write_atomic(&meta_path, text.as_bytes())?;
    dnerf::save_image(
        &dir.join("preview.png"),
        &strip(&previews, opt.background.rgb()),
    )?;
    Ok(Summary {
        vertices: creature.mesh.len(),
        faces: creature.mesh.faces.len(),
        joints: creature.skeleton.len(),
        moving_joints: moving,
        images,
        duration: creature.duration,
        camera_distance: distance,
    })
}

/// Images `write` renders with these options (train + val + test).
pub fn image_count(opt: &DatasetOptions) -> usize {
    plan(opt).len()
}

fn check(opt: &DatasetOptions) -> Result<(), SynthError> {
    let bad = |m: String| Err(SynthError::Option(m));
    if !(2..=100_000).contains(&opt.frames) {
        return bad(format!("--frames {} is outside 2..=100000", opt.frames));
    }
    if !(8..=8192).contains(&opt.size) {
        return bad(format!("--size {} is outside 8..=8192 pixels", opt.size));
    }
    if !(1..=64).contains(&opt.views_per_time) {
        return bad(format!(
            "--views-per-time {} is outside 1..=64",
            opt.views_per_time
        ));
    }
    if !(1..=8).contains(&opt.samples) {
        return bad(format!("--samples {} is outside 1..=8", opt.samples));
    }
    let u = opt.world_up;
    if !(u.is_finite() && u.length() > 1e-6) {
        return bad(format!("--up {u} is not a direction"));
    }
    Ok(())
}

/// The cameras: on the orbit, train sweeps 1.5 turns with elevation bobbing between 10 and 45
/// degrees (low when seeing the creature's side, high along its long axis), several views per
/// time spread evenly around; val and test make one turn each from other azimuths and heights,
/// at times between the train times. Teleporting, every camera of every split is drawn anew.
fn plan(opt: &DatasetOptions) -> Vec<Job> {
    let mut jobs = Vec::new();
    let dir = |az_deg: f32, el_deg: f32| {
        let (az, el) = (az_deg.to_radians(), el_deg.to_radians());
        Vec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos())
    };
    let mid = 0.5 * (MIN_ELEVATION_DEG + MAX_ELEVATION_DEG);
    let half = 0.5 * (MAX_ELEVATION_DEG - MIN_ELEVATION_DEG);
    let elevation = |az_deg: f32| mid - half * (2.0 * az_deg.to_radians()).cos();
    let mut n = 0u64;
    let mut jitter = || {
        n += 1;
        JITTER_DEG * (2.0 * unit(opt.seed, n) - 1.0)
    };
    // Uniform on the band: azimuth uniform, and the sine of the elevation uniform.
    let (lo, hi) = (
        MIN_ELEVATION_DEG.to_radians().sin(),
        MAX_ELEVATION_DEG.to_radians().sin(),
    );
    let mut m = 1u64 << 32;
    let mut teleport = || {
        m += 2;
        let az = 360.0 * unit(opt.seed, m);
        let el = (lo + (hi - lo) * unit(opt.seed, m + 1)).asin().to_degrees();
        dir(az, el)
    };
    let v = opt.views_per_time;
    for (i, u) in train_times(opt.frames).into_iter().enumerate() {
        for k in 0..v {
            let az = 540.0 * u + 360.0 * k as f32 / v as f32;
            let d = match opt.cameras {
                CameraPath::Orbit => dir(az + jitter(), elevation(az) + jitter()),
                CameraPath::Teleport => teleport(),
            };
            jobs.push(Job {
                split: 0,
                index: i * v + k,
                u,
                dir: d,
            });
        }
    }
    let others = [
        (1, opt.frames.div_ceil(6), 77.0, 5.0),
        (2, opt.frames.div_ceil(3), 211.0, -4.0),
    ];
    for (split, count, az0, del) in others {
        for k in 0..count {
            let u = (k as f32 + 0.5) / count as f32;
            let az = az0 + 360.0 * u;
            let d = match opt.cameras {
                CameraPath::Orbit => dir(az, elevation(az) + del),
                CameraPath::Teleport => teleport(),
            };
            jobs.push(Job {
                split,
                index: k,
                u,
                dir: d,
            });
        }
    }
    jobs
}

/// Right and up of a camera looking from `dir` towards the centre (as `look_at_rh` builds them).
fn basis(dir: Vec3) -> (Vec3, Vec3) {
    let f = -dir;
    let right = f.cross(Vec3::Y).normalize_or(Vec3::X);
    (right, right.cross(f))
}

/// A uniform number in [0, 1) from (seed, n) by splitmix64, so the path does not depend
/// on evaluation order.
fn unit(seed: u64, n: u64) -> f32 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(n.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 24) as f32
}

/// The frames side by side, composited over the background (opaque).
fn strip(frames: &[(usize, RgbaImage)], bg: [f32; 3]) -> RgbaImage {
    let (w, h) = frames.first().map_or((1, 1), |f| (f.1.width, f.1.height));
    let total = w * frames.len().max(1) as u32;
    let mut pixels = vec![[bg[0], bg[1], bg[2], 1.0]; (total * h) as usize];
    for (k, (_, img)) in frames.iter().enumerate() {
        for y in 0..h {
            for x in 0..w {
                let p = img.pixels[(y * w + x) as usize];
                let a = p[3];
                let o = &mut pixels[(y * total + k as u32 * w + x) as usize];
                for c in 0..3 {
                    o[c] = p[c] * a + bg[c] * (1.0 - a);
                }
            }
        }
    }
    RgbaImage {
        width: total,
        height: h,
        pixels,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The elevation in degrees and the angle to the previous train camera of each train job.
    fn path(cameras: CameraPath) -> (Vec<f32>, Vec<f32>, Vec<Job>) {
        let opt = DatasetOptions {
            frames: 200,
            cameras,
            ..DatasetOptions::default()
        };
        let jobs = plan(&opt);
        let train: Vec<&Job> = jobs.iter().filter(|j| j.split == 0).collect();
        let el = train.iter().map(|j| j.dir.y.asin().to_degrees()).collect();
        let step = train
            .windows(2)
            .map(|w| w[0].dir.angle_between(w[1].dir).to_degrees())
            .collect();
        (el, step, jobs)
    }

    #[test]
    fn teleporting_cameras_jump_over_the_whole_band_and_the_orbit_does_not() {
        let (el, step, jobs) = path(CameraPath::Teleport);
        let tol = 1e-3;
        assert!(el
            .iter()
            .all(|e| (MIN_ELEVATION_DEG - tol..=MAX_ELEVATION_DEG + tol).contains(e)));
        // Uniform on the band (more of its area lies low): both halves of the elevation range
        // are visited, and azimuths all round.
        let low = el.iter().filter(|e| **e < 27.5).count();
        assert!(low > 60 && low < 140, "{low} of 200 below the middle");
        let mean_step = step.iter().sum::<f32>() / step.len() as f32;
        assert!(
            mean_step > 45.0,
            "teleporting cameras step {mean_step} degrees"
        );
        for q in 0..4 {
            let (a0, a1) = (q as f32 * 90.0, (q + 1) as f32 * 90.0);
            let n = jobs
                .iter()
                .filter(|j| {
                    let az = j.dir.x.atan2(j.dir.z).to_degrees().rem_euclid(360.0);
                    (a0..a1).contains(&az)
                })
                .count();
            assert!(n > 20, "{n} cameras in azimuths {a0}-{a1}");
        }
        // Held-out cameras are drawn too, not on the orbit.
        assert!(jobs.iter().any(|j| j.split == 2));
        let (_, orbit_step, _) = path(CameraPath::Orbit);
        let orbit_mean = orbit_step.iter().sum::<f32>() / orbit_step.len() as f32;
        assert!(orbit_mean < 10.0, "the orbit steps {orbit_mean} degrees");
        // The same seed draws the same cameras.
        let (_, _, again) = path(CameraPath::Teleport);
        assert!(jobs.iter().zip(&again).all(|(a, b)| a.dir == b.dir));
    }
}
