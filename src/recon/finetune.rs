//! RigGS stage 2: the rigged Gaussians fine-tuned by rendering. With the rig's weights and
//! poses fixed, a Gaussian's posed centre is affine in its rest position,
//! `mean_t(i) = A_t(i) rest_i + b_t(i)` with `A_t(i) = sum_j w_ij R_j(t)` and
//! `b_t(i) = sum_j w_ij t_j(t)`, so `dL/drest_i = A_t(i)^T dL/dmean_i`; scale, opacity and
//! colour gradients come straight from the renderer. Optionally a per-frame rigid correction
//! of the root (rotation about the root's posed pivot, and a translation) is learnt beside
//! them (opt-in: on jumpingjack it fitted each frame's single view and lowered the test
//! gain); it is written back into the root's rotation and translation, so the exported clip
//! carries it.

use super::adam::Adam;
use super::data::View;
use super::photo;
use super::rng::Rng;
use crate::render::{self, LogScales, Params, RenderError};
use crate::rig::fit::{self, Bones, Pose, Weights};
use crate::rig::math::Rigid;
use crate::rig::{rig_bones, Rig};
use crate::scene::Gaussians;
use glam::{DQuat, DVec3};
use rayon::prelude::*;
use std::time::Instant;

/// Why fine-tuning could not run.
#[derive(Debug, thiserror::Error)]
pub enum FinetuneError {
    /// The renderer rejected its inputs.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// The rig or the views do not fit together.
    #[error("fine-tuning: {0}")]
    Input(String),
}

/// Settings of the fine-tuning stage.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FinetuneConfig {
    /// Iterations (one training view each); 0 leaves the rig as it is.
    pub iterations: usize,
    /// Learning rate of rest positions, times the scene extent (decays 10x).
    pub lr_position: f32,
    /// Learning rate of log-scales.
    pub lr_scale: f32,
    /// Learning rate of opacity logits.
    pub lr_opacity: f32,
    /// Learning rate of colours (SH coefficients).
    pub lr_color: f32,
    /// Learn a per-frame rigid correction of the root.
    pub root: bool,
    /// Learning rate of the root's rotation correction (radians).
    pub lr_root_rotation: f32,
    /// Learning rate of the root's translation correction, times the scene extent.
    pub lr_root_translation: f32,
    /// Weight of the alpha/mask L1 term.
    pub mask_weight: f32,
    /// Background colour the frames are composited on.
    pub background: [f32; 3],
    /// Random seed (view order).
    pub seed: u64,
}

impl Default for FinetuneConfig {
    fn default() -> Self {
        FinetuneConfig {
            iterations: 1500,
            lr_position: 1.6e-4,
            lr_scale: 2.5e-3,
            lr_opacity: 2.5e-2,
            lr_color: 1.25e-3,
            root: false,
            lr_root_rotation: 1e-3,
            lr_root_translation: 1e-4,
            mask_weight: 0.1,
            background: [1.0; 3],
            seed: 0,
        }
    }
}

impl FinetuneConfig {
    /// The short preset (the demo).
    pub fn quick() -> Self {
        FinetuneConfig {
            iterations: 800,
            ..Self::default()
        }
    }
}

/// Each element's skinning map at one time, `x -> a x + b` (row-major 3x3 `a`).
#[derive(Clone, Debug, PartialEq)]
pub struct Skin {
    /// Blended linear parts.
    pub a: Vec<[[f32; 3]; 3]>,
    /// Blended translations.
    pub b: Vec<[f32; 3]>,
}

/// A rotation as a row-major 3x3 matrix.
fn rows3(q: DQuat) -> [[f64; 3]; 3] {
    let m = glam::DMat3::from_quat(q);
    std::array::from_fn(|r| std::array::from_fn(|c| m.col(c)[r]))
}

/// The frames `(lo, hi)` around time `t` in sorted `times` (equal at and beyond the ends).
fn bracket(times: &[f32], t: f32) -> (usize, usize) {
    let hi = times.partition_point(|&x| x < t).min(times.len() - 1);
    (hi.saturating_sub(1), hi)
}

impl Skin {
    /// The blended maps `sum_j w_ij G_j` of every element, followed by `post` (applied last).
    pub fn new(w: &Weights, g: &[Rigid], post: Rigid) -> Skin {
        let mats: Vec<([[f64; 3]; 3], DVec3)> = g
            .iter()
            .map(|r| (rows3(post.r * r.r), post.apply(r.t)))
            .collect();
        let (a, b) = (0..w.len())
            .into_par_iter()
            .map(|i| {
                let mut a = [[0.0f64; 3]; 3];
                let mut b = DVec3::ZERO;
                let mut total = 0.0;
                for s in 0..w.k {
                    let wt = w.w[i * w.k + s];
                    if wt > 0.0 {
                        let (m, t) = &mats[w.bone[i * w.k + s] as usize];
                        for r in 0..3 {
                            for c in 0..3 {
                                a[r][c] += wt * m[r][c];
                            }
                        }
                        b += *t * wt;
                        total += wt;
                    }
                }
                if total == 0.0 {
                    // An element without weight stays where the root correction puts it.
                    a = rows3(post.r);
                    b = post.t;
                }
                (a.map(|row| row.map(|v| v as f32)), b.as_vec3().to_array())
            })
            .unzip();
        Skin { a, b }
    }

    /// Posed positions of `rest`.
    pub fn apply(&self, rest: &[[f32; 3]]) -> Vec<[f32; 3]> {
        rest.par_iter()
            .zip(&self.a)
            .zip(&self.b)
            .map(|((x, a), b)| {
                std::array::from_fn(|r| a[r][0] * x[0] + a[r][1] * x[1] + a[r][2] * x[2] + b[r])
            })
            .collect()
    }

    /// Gradients w.r.t. the rest positions from gradients w.r.t. the posed ones (`a^T d`).
    pub fn pullback(&self, d: &[[f32; 3]]) -> Vec<[f32; 3]> {
        d.par_iter()
            .zip(&self.a)
            .map(|(g, a)| std::array::from_fn(|c| a[0][c] * g[0] + a[1][c] * g[1] + a[2][c] * g[2]))
            .collect()
    }
}

/// The rig's Gaussians with what poses them: bones, weights, per-frame poses.
#[derive(Clone, Debug)]
pub struct SkinnedModel {
    /// Rest skeleton.
    pub bones: Bones,
    /// Skinning weights (one element per Gaussian).
    pub weights: Weights,
    /// Pose per frame.
    pub poses: Vec<Pose>,
    /// Frame times in seconds.
    pub times: Vec<f32>,
    /// Rest-pose Gaussians.
    pub gaussians: Params<f32>,
}

impl SkinnedModel {
    /// The rig's Gaussians (at its rest points) and what poses them.
    pub fn from_rig(rig: &Rig) -> Result<Self, FinetuneError> {
        let g = rig
            .gaussians
            .as_ref()
            .ok_or_else(|| FinetuneError::Input("the rig has no Gaussians".into()))?;
        if g.len() != rig.rest_points.len() {
            return Err(FinetuneError::Input(format!(
                "the rig has {} Gaussians for {} elements",
                g.len(),
                rig.rest_points.len()
            )));
        }
        if rig.animation.frames() == 0 {
            return Err(FinetuneError::Input("the rig has no frames".into()));
        }
        let (bones, _, weights, poses) = rig_bones(rig);
        let mut gaussians = Params::from(g);
        gaussians.means.clone_from(&rig.rest_points);
        Ok(SkinnedModel {
            bones,
            weights,
            poses,
            times: rig.animation.times.clone(),
            gaussians,
        })
    }

    /// The pose at `t` seconds (interpolated between frames, clamped to the clip).
    pub fn pose_at(&self, t: f32) -> Pose {
        let times = &self.times;
        let t = t.clamp(times[0], times[times.len() - 1]);
        let (lo, hi) = bracket(times, t);
        fit::interpolate(
            &self.poses[lo],
            &self.poses[hi],
            times[lo] as f64,
            times[hi] as f64,
            t as f64,
        )
    }

    /// The skinning maps at `t` seconds.
    pub fn skin_at(&self, t: f32) -> Skin {
        let g = fit::globals(&self.bones, &self.pose_at(t));
        Skin::new(&self.weights, &g, Rigid::IDENTITY)
    }

    /// The Gaussians posed at `t` seconds.
    pub fn posed(&self, t: f32) -> Params<f32> {
        Params {
            means: self.skin_at(t).apply(&self.gaussians.means),
            ..self.gaussians.clone()
        }
    }

    /// Writes rest points, Gaussians and poses back into `rig` (its elements are these
    /// Gaussians; skeleton and weights are unchanged).
    pub fn write_into(&self, rig: &mut Rig) {
        rig.rest_points.clone_from(&self.gaussians.means);
        rig.gaussians = Some(Gaussians::from(&self.gaussians));
        let j = rig.animation.joints;
        for (f, p) in self.poses.iter().enumerate() {
            for (k, q) in p.local.iter().enumerate() {
                rig.animation.rotations[f * j + k] = q.as_quat().to_array();
            }
            rig.animation.root_translation[f] = p.tau.as_vec3().to_array();
        }
    }

    /// Whether a root correction can be written back into one root rotation and `tau`.
    fn single_root(&self) -> bool {
        !self.bones.is_empty()
            && self.bones.parents.iter().filter(|p| p.is_none()).count() == 1
            && self.bones.parents[0].is_none()
    }
}

/// What fine-tuning did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FinetuneStats {
    /// Iterations run.
    pub iterations: usize,
    /// Seconds.
    pub seconds: f64,
    /// Mean training PSNR over the first tenth of the iterations.
    pub psnr_first: f64,
    /// Mean training PSNR over the last tenth.
    pub psnr_last: f64,
    /// Whether the per-frame root correction was learnt.
    pub root: bool,
}

/// The log-scales as one flat slice (isotropic: one per Gaussian, else three).
fn log_scales(s: &LogScales<f32>) -> &[f32] {
    match s {
        LogScales::Isotropic(v) => v,
        LogScales::Anisotropic(v) => v.as_flattened(),
    }
}

/// The log-scales as one flat mutable slice.
fn log_scales_mut(s: &mut LogScales<f32>) -> &mut [f32] {
    match s {
        LogScales::Isotropic(v) => v,
        LogScales::Anisotropic(v) => v.as_flattened_mut(),
    }
}

/// The training frame of each view: the frame whose time is nearest the view's (seconds).
fn frames_of(times: &[f32], views: &[View], seconds_per_unit: f64) -> Vec<usize> {
    views
        .iter()
        .map(|v| {
            let t = (v.time as f64 * seconds_per_unit) as f32;
            let (lo, hi) = bracket(times, t);
            if (times[hi] - t).abs() < (times[lo] - t).abs() {
                hi
            } else {
                lo
            }
        })
        .collect()
}

/// Fine-tunes the rest-pose Gaussians (and, when asked, a per-frame root correction) of
/// `model` against `views`; `seconds_per_unit` converts the views' normalised times to the
/// rig's seconds. Each iteration is reported to `progress`.
pub fn finetune(
    model: &mut SkinnedModel,
    views: &[View],
    seconds_per_unit: f64,
    cfg: &FinetuneConfig,
    progress: crate::progress::Progress,
) -> Result<FinetuneStats, FinetuneError> {
    use crate::progress::Event;
    const STEP: &str = "fine-tune";
    let start = Instant::now();
    let n = model.gaussians.len();
    if cfg.iterations == 0 || n == 0 {
        return Ok(FinetuneStats {
            iterations: 0,
            seconds: 0.0,
            psnr_first: f64::NAN,
            psnr_last: f64::NAN,
            root: false,
        });
    }
    if views.is_empty() {
        return Err(FinetuneError::Input("no training views".into()));
    }
    if model.weights.len() != n || model.poses.len() != model.times.len() || model.times.is_empty()
    {
        return Err(FinetuneError::Input(format!(
            "{} Gaussians, {} weighted elements, {} poses at {} times",
            n,
            model.weights.len(),
            model.poses.len(),
            model.times.len()
        )));
    }
    if !(seconds_per_unit.is_finite() && seconds_per_unit > 0.0) {
        return Err(FinetuneError::Input(format!(
            "seconds per unit of time must be positive, not {seconds_per_unit}"
        )));
    }
    let frames = frames_of(&model.times, views, seconds_per_unit);
    let root = cfg.root && model.single_root();
    let nf = model.times.len();
    let extent = crate::scene::bbox_diagonal(&model.gaussians.means).max(1e-6);
    let mut adam = Adam::default();
    let g_means = adam.add_group("means", n * 3, 3, cfg.lr_position * extent);
    let ns = log_scales(&model.gaussians.log_scales).len();
    let g_scales = adam.add_group("scales", ns, ns / n.max(1), cfg.lr_scale);
    let g_opacity = adam.add_group("opacity", n, 1, cfg.lr_opacity);
    let g_color = adam.add_group("color", model.gaussians.sh.len() * 3, 3, cfg.lr_color);
    // One group per frame: each frame's correction steps only when its view is drawn.
    let g_root: Vec<(usize, usize)> = (0..if root { nf } else { 0 })
        .map(|_| {
            (
                adam.add_group("root_rotation", 3, 3, cfg.lr_root_rotation),
                adam.add_group("root_translation", 3, 3, cfg.lr_root_translation * extent),
            )
        })
        .collect();
    // The corrections: rotation vector and translation per frame, applied after skinning
    // about the root's posed pivot.
    let mut corr = vec![([0.0f32; 3], [0.0f32; 3]); nf];
    let mut rng = Rng::new(cfg.seed);
    let mut psnrs = Vec::with_capacity(cfg.iterations);
    progress(Event::Start {
        step: STEP,
        total: cfg.iterations as u64,
    });
    for it in 0..cfg.iterations {
        let f = rng.below(views.len());
        let view = &views[f];
        let frame = frames[f];
        let t = (view.time as f64 * seconds_per_unit) as f32;
        let pose = model.pose_at(t);
        let g = fit::globals(&model.bones, &pose);
        let (w_c, t_c) = corr[frame];
        let pivot = if root {
            g[0].apply(model.bones.joints[0])
        } else {
            DVec3::ZERO
        };
        let e = DQuat::from_scaled_axis(DVec3::from_array(w_c.map(|v| v as f64)));
        let post = if root {
            Rigid {
                r: e,
                t: pivot - e * pivot + DVec3::from_array(t_c.map(|v| v as f64)),
            }
        } else {
            Rigid::IDENTITY
        };
        let skin = Skin::new(&model.weights, &g, post);
        let params = Params {
            means: skin.apply(&model.gaussians.means),
            ..model.gaussians.clone()
        };
        let cam = &view.camera;
        let out = render::forward(&params, cam, cfg.background)?;
        let il = photo::image_loss(
            &out.rgb,
            &out.alpha,
            &view.rgb,
            &view.alpha,
            cam.width,
            cam.height,
            cfg.mask_weight,
        )?;
        psnrs.push(il.psnr);
        let grads = render::backward(&params, cam, &out, &il.d_rgb, &il.d_alpha)?;
        // Rates: positions decay 10x over the run.
        let fr = it as f32 / cfg.iterations as f32;
        adam.groups[g_means].lr = cfg.lr_position * extent * 0.1f32.powf(fr);
        let gs = &mut model.gaussians;
        adam.step3(g_means, &mut gs.means, &skin.pullback(&grads.means));
        adam.step(
            g_scales,
            log_scales_mut(&mut gs.log_scales),
            log_scales(&grads.log_scales),
        );
        adam.step(g_opacity, &mut gs.opacity_logits, &grads.opacity_logits);
        adam.step3(g_color, &mut gs.sh, &grads.sh);
        if root {
            // Left perturbation exp(d) of the correction about the pivot moves a point q
            // (relative to the corrected pivot) by d x q: dL/dd = sum q x g; dL/dtau = sum g.
            let c = pivot + DVec3::from_array(t_c.map(|v| v as f64));
            let (dw, dt) = params
                .means
                .par_iter()
                .zip(&grads.means)
                .map(|(m, g)| {
                    let q = DVec3::from_array(m.map(|v| v as f64)) - c;
                    let g = DVec3::from_array(g.map(|v| v as f64));
                    (q.cross(g), g)
                })
                .reduce(|| (DVec3::ZERO, DVec3::ZERO), |a, b| (a.0 + b.0, a.1 + b.1));
            let (gr, gt) = g_root[frame];
            // The gradient is for a left perturbation exp(d) E; stepping the rotation vector
            // additively agrees with it while the corrections stay small, as they do here.
            // The pivot comes from the view's time, the correction goes to its nearest frame
            // (exact when view times are frame times, as for D-NeRF training views).
            let mut wv = w_c;
            adam.step(gr, &mut wv, &dw.as_vec3().to_array());
            let mut tv = t_c;
            adam.step(gt, &mut tv, &dt.as_vec3().to_array());
            corr[frame] = (wv, tv);
        }
        progress(Event::Advance {
            step: STEP,
            done: it as u64 + 1,
            status: None,
        });
    }
    progress(Event::Finish { step: STEP });
    if root {
        // new root rotation = E R_0, new tau = tau + t (the pivot is the root's posed joint).
        for (p, (w_c, t_c)) in model.poses.iter_mut().zip(&corr) {
            let e = DQuat::from_scaled_axis(DVec3::from_array(w_c.map(|v| v as f64)));
            p.local[0] = (e * p.local[0]).normalize();
            p.tau += DVec3::from_array(t_c.map(|v| v as f64));
        }
    }
    let tenth = (psnrs.len() / 10).max(1);
    // NaN (a broken render) must show in the stats, and f64::min would turn it into 99.
    let cap = |p: f64| if p.is_nan() { p } else { p.min(99.0) };
    let mean = |s: &[f64]| s.iter().map(|p| cap(*p)).sum::<f64>() / s.len().max(1) as f64;
    Ok(FinetuneStats {
        iterations: cfg.iterations,
        seconds: start.elapsed().as_secs_f64(),
        psnr_first: mean(&psnrs[..tenth]),
        psnr_last: mean(&psnrs[psnrs.len() - tenth..]),
        root,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::loss;
    use crate::scene::Camera;
    use glam::Vec3;

    /// Two bones (a root at the origin and a child bent at y = 0.5), 24 Gaussians along them.
    fn tiny() -> (SkinnedModel, Camera) {
        let mut rng = Rng::new(7);
        let n = 24;
        let means: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                let y = i as f32 / n as f32;
                [0.2 * rng.normal(), y, 0.2 * rng.normal()]
            })
            .collect();
        let bones = Bones::new(
            vec![None, Some(0)],
            vec![DVec3::ZERO, DVec3::new(0.0, 1.0, 0.0)],
        );
        let weights = Weights {
            k: 2,
            bone: (0..n).flat_map(|_| [0u32, 1]).collect(),
            w: (0..n)
                .flat_map(|i| {
                    let s = i as f64 / n as f64;
                    [1.0 - s, s]
                })
                .collect(),
        };
        let pose = |a: f64| {
            Pose::new(
                vec![
                    DQuat::from_rotation_z(0.1 * a),
                    DQuat::from_rotation_x(0.6 * a),
                ],
                DVec3::new(0.05 * a, 0.0, 0.0),
            )
        };
        let gaussians = Params {
            means,
            log_scales: LogScales::Isotropic(vec![(0.12f32).ln(); n]),
            rotations: vec![[1.0, 0.0, 0.0, 0.0]; n],
            opacity_logits: vec![0.5; n],
            sh_degree: 0,
            sh: (0..n).map(|i| [i as f32 / n as f32, 0.3, -0.4]).collect(),
        };
        let model = SkinnedModel {
            bones,
            weights,
            poses: vec![pose(0.0), pose(1.0)],
            times: vec![0.0, 1.0],
            gaussians,
        };
        let cam = Camera::look_at(
            24,
            24,
            0.9,
            Vec3::new(0.4, 0.6, 3.0),
            Vec3::new(0.0, 0.5, 0.0),
            Vec3::Y,
        );
        (model, cam)
    }

    /// A smooth loss of the render: a fixed weighting of colour and coverage.
    fn loss_of(p: &Params<f64>, cam: &Camera) -> (f64, render::RenderOutput<f64>) {
        let out = render::forward(p, cam, [1.0; 3]).unwrap();
        let l = out
            .rgb
            .iter()
            .zip(&out.alpha)
            .enumerate()
            .map(|(i, (c, a))| (i % 7) as f64 * c[0] - (i % 5) as f64 * c[2] + (i % 3) as f64 * a)
            .sum();
        (l, out)
    }

    #[test]
    fn rest_position_gradient_matches_finite_differences() {
        let (model, cam) = tiny();
        let skin = model.skin_at(0.7);
        let posed = |rest: &[[f32; 3]]| {
            Params {
                means: skin.apply(rest),
                ..model.gaussians.clone()
            }
            .cast::<f64>()
        };
        let rest = model.gaussians.means.clone();
        let p = posed(&rest);
        let (_, out) = loss_of(&p, &cam);
        let d_rgb: Vec<[f64; 3]> = (0..out.rgb.len())
            .map(|i| [(i % 7) as f64, 0.0, -((i % 5) as f64)])
            .collect();
        let d_alpha: Vec<f64> = (0..out.alpha.len()).map(|i| (i % 3) as f64).collect();
        let g = render::backward(&p, &cam, &out, &d_rgb, &d_alpha).unwrap();
        let gm: Vec<[f32; 3]> = g.means.iter().map(|v| v.map(|x| x as f32)).collect();
        let analytic = skin.pullback(&gm);
        let scale = analytic
            .iter()
            .flatten()
            .fold(0.0f32, |m, v| m.max(v.abs()));
        assert!(scale > 1e-3, "the loss must depend on the rest positions");
        let eps = 1e-3f32;
        for &(i, a) in &[(0usize, 0usize), (5, 1), (11, 2), (17, 0), (23, 1)] {
            let mut plus = rest.clone();
            let mut minus = rest.clone();
            plus[i][a] += eps;
            minus[i][a] -= eps;
            let fd = (loss_of(&posed(&plus), &cam).0 - loss_of(&posed(&minus), &cam).0)
                / (2.0 * eps as f64);
            let an = analytic[i][a] as f64;
            assert!(
                (fd - an).abs() < 2e-2 * scale as f64 + 2e-2 * an.abs(),
                "Gaussian {i} axis {a}: finite difference {fd}, analytic {an}"
            );
        }
    }

    #[test]
    fn skin_matches_the_rig_skinning_and_pullback_is_its_transpose() {
        let (model, _) = tiny();
        let pose = model.pose_at(0.4);
        let g = fit::globals(&model.bones, &pose);
        let skin = Skin::new(&model.weights, &g, Rigid::IDENTITY);
        let posed = skin.apply(&model.gaussians.means);
        for (i, p) in posed.iter().enumerate() {
            let want = model
                .weights
                .skin(i, crate::rig::math::v(model.gaussians.means[i]), &g);
            assert!((DVec3::from_array(p.map(|v| v as f64)) - want).length() < 1e-5);
        }
        // <A x, y> = <x, A^T y> for one element.
        let x = [[0.3f32, -0.2, 0.9]; 24];
        let y = [[-0.5f32, 0.4, 0.1]; 24];
        let ax: Vec<[f32; 3]> = skin
            .apply(&x)
            .iter()
            .zip(&skin.b)
            .map(|(p, b)| std::array::from_fn(|r| p[r] - b[r]))
            .collect();
        let aty = skin.pullback(&y);
        for i in 0..24 {
            let l: f32 = (0..3).map(|r| ax[i][r] * y[i][r]).sum();
            let r: f32 = (0..3).map(|c| x[i][c] * aty[i][c]).sum();
            assert!((l - r).abs() < 1e-5);
        }
    }

    fn views_of(cam: &Camera, target: &SkinnedModel) -> Vec<View> {
        [0.0f32, 0.5, 1.0]
            .iter()
            .map(|&t| {
                let out = render::forward(&target.posed(t), cam, [1.0; 3]).unwrap();
                View {
                    time: t,
                    camera: cam.clone(),
                    rgb: out.rgb,
                    alpha: out.alpha,
                    skeleton: None,
                }
            })
            .collect()
    }

    #[test]
    fn finetuning_recovers_shifted_rest_positions_and_root_motion() {
        let (truth, cam) = tiny();
        let mut model = truth.clone();
        for m in &mut model.gaussians.means {
            m[0] += 0.04;
        }
        model.poses[1].tau.y += 0.03;
        // A small root turn too, so the rotation gradient and its write-back are checked.
        model.poses[1].local[0] =
            (DQuat::from_rotation_y(0.05) * model.poses[1].local[0]).normalize();
        let views = views_of(&cam, &truth);
        let before = model.clone();
        let cfg = FinetuneConfig {
            iterations: 150,
            root: true,
            lr_position: 2e-3,
            lr_root_translation: 2e-3,
            ..FinetuneConfig::default()
        };
        let stats = finetune(&mut model, &views, 1.0, &cfg, &crate::progress::silent).unwrap();
        assert!(stats.root);
        assert!(stats.psnr_last > stats.psnr_first + 3.0, "{stats:?}");
        let turn = model.poses[1].local[0].angle_between(truth.poses[1].local[0]);
        assert!(turn < 0.025, "root turn left {turn} of 0.05 rad");
        let err = |m: &SkinnedModel| -> f64 {
            views
                .iter()
                .map(|v| {
                    let out = render::forward(&m.posed(v.time), &v.camera, [1.0; 3]).unwrap();
                    loss::psnr(&out.rgb, &v.rgb, 24, 24).unwrap()
                })
                .sum::<f64>()
        };
        assert!(
            err(&model) > err(&before) + 9.0,
            "test PSNR must rise on every view"
        );
        // Written into a rig and read back, the fine-tuned model renders the same.
        let mut rig = rig_of(&before);
        model.write_into(&mut rig);
        let back = SkinnedModel::from_rig(&rig).unwrap();
        assert!((err(&back) - err(&model)).abs() < 1e-3);
    }

    /// A rig holding `m` (f32 round trip of poses and weights).
    fn rig_of(m: &SkinnedModel) -> Rig {
        use crate::scene::{Animation, Skeleton, SparseWeights};
        let j = m.bones.len();
        Rig {
            skeleton: Skeleton {
                names: (0..j).map(|i| format!("j{i}")).collect(),
                parents: m.bones.parents.clone(),
                rest: m
                    .bones
                    .joints
                    .iter()
                    .map(|p| p.as_vec3().to_array())
                    .collect(),
            },
            weights: SparseWeights {
                k: m.weights.k,
                joints: m.weights.bone.clone(),
                weights: m.weights.w.iter().map(|w| *w as f32).collect(),
            },
            animation: Animation {
                times: m.times.clone(),
                joints: j,
                rotations: m
                    .poses
                    .iter()
                    .flat_map(|p| p.local.iter().map(|q| q.as_quat().to_array()))
                    .collect(),
                root_translation: m.poses.iter().map(|p| p.tau.as_vec3().to_array()).collect(),
                slides: Vec::new(),
            },
            rest_points: m.gaussians.means.clone(),
            faces: Vec::new(),
            gaussians: Some(Gaussians::from(&m.gaussians)),
            rest_frame: 0,
            surface: None,
            metres_per_unit: None,
        }
    }

    #[test]
    fn degenerate_inputs_are_errors_or_no_ops() {
        let (mut model, cam) = tiny();
        let cfg = FinetuneConfig::default();
        assert!(matches!(
            finetune(&mut model, &[], 1.0, &cfg, &crate::progress::silent),
            Err(FinetuneError::Input(_))
        ));
        let truth = model.clone();
        let views = views_of(&cam, &truth);
        assert!(finetune(&mut model, &views, f64::NAN, &cfg, &crate::progress::silent).is_err());
        let none = FinetuneConfig {
            iterations: 0,
            ..cfg
        };
        assert_eq!(
            finetune(&mut model, &views, 1.0, &none, &crate::progress::silent)
                .unwrap()
                .iterations,
            0
        );
        assert_eq!(model.gaussians, truth.gaussians);
        let mut no_gaussians = rig_of(&model);
        no_gaussians.gaussians = None;
        assert!(SkinnedModel::from_rig(&no_gaussians).is_err());
        let mut broken = model.clone();
        broken.weights.w.truncate(2);
        broken.weights.bone.truncate(2);
        assert!(finetune(
            &mut broken,
            &views,
            1.0,
            &FinetuneConfig::default(),
            &crate::progress::silent
        )
        .is_err());
    }
}
