//! The stage-1 training loop: initialisation from the visual hull, one random training view
//! per iteration, losses `0.8 L1 + 0.2 (1 - SSIM) + mask + ARAP + projection`, Adam with
//! per-group rates, densification and pruning within a budget, node re-sampling by
//! farthest-point sampling in trajectory space.

use super::adam::Adam;
use super::data::View;
use super::hull::{silhouette_coverage, visual_hull, Hull, HullConfig, HullError};
use super::mlp::Mlp;
use super::model::{mlp_config, Model, MotionGrads};
use super::nodes::{self, Binding, Nodes};
use super::photo;
use super::project::Projector;
use super::rng::Rng;
use super::silhouette::AdaptiveWeight;
use crate::render::{self, loss, LogScales, Params, RenderError};

/// SH DC basis constant (colour = 0.5 + C0 * dc).
const SH_C0: f32 = 0.282_094_8;

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Initialisation from silhouettes failed.
    #[error("initialisation: {0}")]
    Hull(#[from] HullError),
    /// The renderer rejected its inputs.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// Nothing to train on.
    #[error("{0}")]
    Input(String),
}

/// Training settings (see [`TrainConfig::quick`] and [`TrainConfig::default`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainConfig {
    /// Iterations (one view each).
    pub iterations: usize,
    /// Control nodes.
    pub nodes: usize,
    /// Gaussians at the start (sampled from the hull).
    pub init_gaussians: usize,
    /// Gaussian budget for densification.
    pub max_gaussians: usize,
    /// MLP hidden width.
    pub mlp_width: usize,
    /// MLP hidden layers.
    pub mlp_depth: usize,
    /// Position encoding frequencies.
    pub pos_freqs: usize,
    /// Time encoding frequencies.
    pub time_freqs: usize,
    /// Weight of the alpha/mask L1 term.
    pub mask_weight: f32,
    /// Initial ARAP weight (decays linearly to 0 at `arap_until` of the iterations).
    pub arap_weight: f32,
    /// Fraction of training after which ARAP is off.
    pub arap_until: f32,
    /// Base weight of the projection loss (adaptive per frame).
    pub proj_weight: f32,
    /// Fraction of training at which nodes are re-sampled in trajectory space (none if >= 1).
    pub resample_at: f32,
    /// Densify every this many iterations.
    pub densify_every: usize,
    /// Densification window as fractions of training.
    pub densify_from: f32,
    /// End of densification.
    pub densify_until: f32,
    /// Rebind Gaussians to nodes every this many iterations.
    pub rebind_every: usize,
    /// Learning rate of Gaussian positions, times the scene extent (decays 100x).
    pub lr_position: f32,
    /// Learning rate of log-scales.
    pub lr_scale: f32,
    /// Learning rate of opacity logits.
    pub lr_opacity: f32,
    /// Learning rate of colours.
    pub lr_color: f32,
    /// Learning rate of node positions, times the extent.
    pub lr_node: f32,
    /// Learning rate of node radii and weights.
    pub lr_node_shape: f32,
    /// Learning rate of the MLP (decays 10x).
    pub lr_mlp: f32,
    /// Background colour the frames are composited on.
    pub background: [f32; 3],
    /// Train on a random background colour per iteration (targets recomposited from alpha),
    /// so that Gaussians cannot paint the background; evaluation keeps `background`.
    #[serde(default)]
    pub random_background: bool,
    /// Hull voxels along the longest side.
    pub hull_resolution: usize,
    /// Carve the initial hull from the views of the clip's first this many training times
    /// (0: from every view). The canonical space then starts in one pose, with the parts
    /// that move in it; a hull of the whole clip keeps only what most poses share.
    #[serde(default)]
    pub hull_times: usize,
    /// Also carve the hull of every view and keep it instead when it covers more of its
    /// silhouettes than the window's hull covers of the window's ([`HullChoice`]): an object
    /// that moves a lot within the window (a slithering snake) leaves the window no common
    /// core, and the whole clip's hull is then the better start.
    #[serde(default)]
    pub hull_compare: bool,
    /// Random seed.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            // Most of the test PSNR is reached by then (docs/RESULTS.md, speed against error).
            iterations: 9000,
            nodes: 512,
            init_gaussians: 8000,
            max_gaussians: 25_000,
            mlp_width: 128,
            mlp_depth: 6,
            pos_freqs: 10,
            time_freqs: 6,
            mask_weight: 0.1,
            arap_weight: 1e-4,
            arap_until: 0.25,
            proj_weight: 1e-3,
            resample_at: 0.1,
            densify_every: 100,
            densify_from: 0.05,
            densify_until: 0.6,
            rebind_every: 100,
            lr_position: 1.6e-4,
            lr_scale: 5e-3,
            lr_opacity: 5e-2,
            lr_color: 2.5e-3,
            lr_node: 1.6e-4,
            lr_node_shape: 1e-2,
            lr_mlp: 8e-4,
            background: [1.0; 3],
            random_background: false,
            hull_resolution: 64,
            // The first 13 times, unless the hull of every view covers its silhouettes
            // better: the hull of every view keeps only what most poses share, so moving
            // limbs must grow back; a fast snake leaves a window no common core
            // (docs/EXPERIMENTS.md, "The initial hull").
            hull_times: 13,
            hull_compare: true,
            seed: 0,
        }
    }
}

impl TrainConfig {
    /// A short run for demos and CI-sized checks.
    pub fn quick() -> Self {
        TrainConfig {
            // Iterations were the largest lever at 100x100, where an iteration is cheap.
            iterations: 3000,
            nodes: 256,
            init_gaussians: 3000,
            max_gaussians: 8000,
            mlp_width: 64,
            mlp_depth: 4,
            pos_freqs: 8,
            time_freqs: 6,
            hull_resolution: 48,
            // 8x the default's: the small MLP lags behind in short runs; the long default
            // run does better with the slower rate (docs/EXPERIMENTS.md).
            lr_mlp: 6.4e-3,
            ..Self::default()
        }
    }
}

/// One logged point of the training curve.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LogEntry {
    /// Iteration.
    pub iteration: usize,
    /// Seconds of training so far.
    pub seconds: f64,
    /// Mean loss over the last interval.
    pub loss: f64,
    /// Mean training PSNR over the last interval.
    pub psnr: f64,
    /// Gaussians now.
    pub gaussians: usize,
}

/// Indices of the optimiser groups.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Groups {
    /// Gaussian means.
    pub means: usize,
    /// Log-scales.
    pub scales: usize,
    /// Opacity logits.
    pub opacity: usize,
    /// Colours.
    pub color: usize,
    /// Node positions.
    pub node_pos: usize,
    /// Node log-radii.
    pub node_rho: usize,
    /// Node weight logits.
    pub node_omega: usize,
    /// MLP parameters.
    pub mlp: usize,
}

/// Training state: everything a checkpoint holds.
#[derive(Clone, Debug)]
pub struct Trainer {
    /// The settings.
    pub config: TrainConfig,
    /// The model.
    pub model: Model,
    /// The optimiser.
    pub adam: Adam,
    /// Its groups.
    pub groups: Groups,
    /// Iterations done.
    pub iteration: usize,
    /// Random state.
    pub rng: Rng,
    /// Per-frame projection weights.
    pub proj: AdaptiveWeight,
    /// Scene extent (hull diagonal).
    pub extent: f32,
    /// Accumulated view-space gradient norm per Gaussian (densification).
    pub grad_accum: Vec<f32>,
    /// Visible count per Gaussian (densification).
    pub grad_count: Vec<u32>,
    /// Whether the nodes were re-sampled.
    pub resampled: bool,
    /// Training curve.
    pub log: Vec<LogEntry>,
    /// Seconds trained before this process (for resumed runs).
    pub seconds: f64,
    /// The initial hull it started from.
    pub hull: HullChoice,
}

/// Per-iteration figures.
#[derive(Clone, Copy, Debug)]
pub struct StepStats {
    /// Total loss.
    pub loss: f64,
    /// PSNR of the training view.
    pub psnr: f64,
}

fn logit(p: f32) -> f32 {
    (p / (1.0 - p)).ln()
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Mean colour of each point over a few views where it projects inside the silhouette.
fn initial_colours(points: &[[f32; 3]], views: &[View], background: [f32; 3]) -> Vec<[f32; 3]> {
    let step = (views.len() / 8).max(1);
    let sample: Vec<(&View, Projector)> = views
        .iter()
        .step_by(step)
        .map(|v| (v, Projector::new(&v.camera)))
        .collect();
    points
        .iter()
        .map(|p| {
            let mut acc = [0.0f32; 3];
            let mut n = 0.0;
            for (v, pr) in &sample {
                let (uv, d) = pr.project(*p);
                if d > 0.0 && pr.inside(uv) {
                    let i = uv[1] as usize * v.camera.width as usize + uv[0] as usize;
                    if v.alpha[i] > 0.5 {
                        for c in 0..3 {
                            acc[c] += v.rgb[i][c];
                        }
                        n += 1.0;
                    }
                }
            }
            if n > 0.0 {
                acc.map(|c| c / n)
            } else {
                background.map(|c| 1.0 - c)
            }
        })
        .collect()
}

/// The views at the first `times` distinct times (all views when 0 or when there are fewer).
fn hull_views(views: &[View], times: usize) -> Vec<&View> {
    let mut ts: Vec<f32> = views.iter().map(|v| v.time).collect();
    ts.sort_by(f32::total_cmp);
    ts.dedup();
    match times.checked_sub(1).and_then(|i| ts.get(i)) {
        Some(&last) => views.iter().filter(|v| v.time <= last).collect(),
        None => views.iter().collect(),
    }
}

/// Which initial hull a run started from, and how much of the silhouettes each candidate
/// covered ([`silhouette_coverage`] over the views it was carved from).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HullChoice {
    /// The clip's first this many training times (0: every view).
    pub times: usize,
    /// Coverage of the window's hull (None when not carved, or no region was left).
    pub window_coverage: Option<f64>,
    /// Coverage of the hull of every view (None when not carved, or no region was left).
    pub every_view_coverage: Option<f64>,
}

/// The hull of `views`, relaxing the agreement when 90 % of them share no region (an object
/// that moves a lot), and how much of their silhouettes it covers.
fn carve_hull(views: &[&View], resolution: usize) -> Result<(Hull, f64), HullError> {
    let cams: Vec<_> = views.iter().map(|v| v.camera.clone()).collect();
    let masks: Vec<_> = views.iter().map(|v| v.mask()).collect();
    let base = HullConfig {
        resolution,
        ..HullConfig::default()
    };
    let mut hull = visual_hull(&cams, &masks, &base);
    for min_fraction in [0.7, 0.5, 0.3] {
        if !matches!(hull, Err(HullError::Empty { .. })) {
            break;
        }
        hull = visual_hull(
            &cams,
            &masks,
            &HullConfig {
                min_fraction,
                ..base.clone()
            },
        );
    }
    let hull = hull?;
    let coverage = silhouette_coverage(&hull, &cams, &masks);
    Ok((hull, coverage))
}

/// The initial hull: of the first `hull_times` times, or of every view when asked to compare
/// and that covers its silhouettes better (see [`TrainConfig::hull_compare`]).
fn initial_hull(views: &[View], config: &TrainConfig) -> Result<(Hull, HullChoice), HullError> {
    let window = hull_views(views, config.hull_times);
    let every = window.len() == views.len();
    let first = carve_hull(&window, config.hull_resolution);
    if every || !config.hull_compare {
        let (hull, c) = first?;
        let choice = HullChoice {
            times: if every { 0 } else { config.hull_times },
            window_coverage: (!every).then_some(c),
            every_view_coverage: every.then_some(c),
        };
        return Ok((hull, choice));
    }
    let all: Vec<&View> = views.iter().collect();
    let second = carve_hull(&all, config.hull_resolution);
    let cov = |r: &Result<(Hull, f64), HullError>| r.as_ref().ok().map(|x| x.1);
    let (wc, ec) = (cov(&first), cov(&second));
    let take_every = ec.is_some_and(|e| wc.is_none_or(|w| e > w));
    let choice = HullChoice {
        times: if take_every { 0 } else { config.hull_times },
        window_coverage: wc,
        every_view_coverage: ec,
    };
    let (hull, _) = if take_every { second? } else { first? };
    Ok((hull, choice))
}

impl Trainer {
    /// A fresh model: Gaussians and nodes sampled from the visual hull of the views (of the
    /// first `hull_times` times or of every view, see [`TrainConfig::hull_compare`]).
    pub fn new(config: TrainConfig, views: &[View]) -> Result<Self, TrainError> {
        if views.is_empty() {
            return Err(TrainError::Input("no training views".into()));
        }
        let (hull, hull_choice) = initial_hull(views, &config)?;
        let mut rng = Rng::new(config.seed);
        let pts = hull.points();
        let extent = crate::scene::bbox_diagonal(&pts).max(1e-6);
        // Surface voxels first: the images only see the surface.
        let mut pool = hull.surface_points();
        if pool.len() < config.init_gaussians {
            pool = pts.clone();
        }
        let n = config.init_gaussians.max(1);
        let means: Vec<[f32; 3]> = (0..n)
            .map(|_| {
                let p = pool[rng.below(pool.len())];
                let j = 0.5 * hull.voxel;
                [
                    p[0] + j * (2.0 * rng.uniform() - 1.0),
                    p[1] + j * (2.0 * rng.uniform() - 1.0),
                    p[2] + j * (2.0 * rng.uniform() - 1.0),
                ]
            })
            .collect();
        let colours = initial_colours(&means, views, config.background);
        let gaussians = Params {
            log_scales: LogScales::Isotropic(vec![(0.7 * hull.voxel).ln(); n]),
            rotations: vec![[1.0, 0.0, 0.0, 0.0]; n],
            opacity_logits: vec![logit(0.3); n],
            sh_degree: 0,
            sh: colours
                .iter()
                .map(|c| c.map(|v| (v - 0.5) / SH_C0))
                .collect(),
            means,
        };
        let idx = nodes::farthest_point_sampling(
            &pts.iter().flatten().copied().collect::<Vec<f32>>(),
            3,
            config.nodes.max(1),
        );
        let node_pos: Vec<[f32; 3]> = idx.iter().map(|&i| pts[i]).collect();
        let nodes = Nodes::new(node_pos, 0.1 * extent);
        let mlp = Mlp::new(
            mlp_config(
                config.pos_freqs,
                config.time_freqs,
                config.mlp_width,
                config.mlp_depth,
            ),
            config.seed ^ 0x5eed,
        );
        let mut model = Model {
            gaussians,
            nodes,
            mlp,
            pos_freqs: config.pos_freqs,
            time_freqs: config.time_freqs,
            binding: Binding {
                k: 0,
                idx: Vec::new(),
            },
            neighbours: Vec::new(),
        };
        model.rebind();
        let mut adam = Adam::default();
        let m = model.nodes.len();
        let groups = Groups {
            means: adam.add_group("means", n * 3, 3, config.lr_position * extent),
            scales: adam.add_group("scales", n, 1, config.lr_scale),
            opacity: adam.add_group("opacity", n, 1, config.lr_opacity),
            color: adam.add_group("color", n * 3, 3, config.lr_color),
            node_pos: adam.add_group("node_pos", m * 3, 3, config.lr_node * extent),
            node_rho: adam.add_group("node_rho", m, 1, config.lr_node_shape),
            node_omega: adam.add_group("node_omega", m, 1, config.lr_node_shape),
            mlp: adam.add_group("mlp", model.mlp.num_params(), 1, config.lr_mlp),
        };
        Ok(Trainer {
            proj: AdaptiveWeight::new(views.len()),
            grad_accum: vec![0.0; n],
            grad_count: vec![0; n],
            config,
            model,
            adam,
            groups,
            iteration: 0,
            rng,
            extent,
            resampled: false,
            log: Vec::new(),
            seconds: 0.0,
            hull: hull_choice,
        })
    }

    fn frac(&self) -> f32 {
        self.iteration as f32 / self.config.iterations.max(1) as f32
    }

    fn update_learning_rates(&mut self) {
        let f = self.frac().min(1.0);
        let c = &self.config;
        // Exponential decay: positions 100x, the MLP 10x over the run.
        self.adam.groups[self.groups.means].lr = c.lr_position * self.extent * 0.01f32.powf(f);
        self.adam.groups[self.groups.node_pos].lr = c.lr_node * self.extent * 0.01f32.powf(f);
        self.adam.groups[self.groups.mlp].lr = c.lr_mlp * 0.1f32.powf(f);
    }

    /// One iteration on a random view.
    pub fn step(&mut self, views: &[View]) -> Result<StepStats, TrainError> {
        let f = self.rng.below(views.len());
        let view = &views[f];
        let cam = &view.camera;
        let (w, h) = (cam.width, cam.height);
        let cfg = self.config.clone();
        self.update_learning_rates();
        if self.iteration > 0 && self.iteration.is_multiple_of(cfg.rebind_every.max(1)) {
            self.model.rebind();
        }
        // A nearby second time for ARAP.
        let dt = 1.0 / views.len().max(2) as f32;
        let t = view.time;
        let t2 = if t + dt <= 1.0 { t + dt } else { t - dt };
        let arap_w = if self.frac() < cfg.arap_until {
            cfg.arap_weight * (1.0 - self.frac() / cfg.arap_until)
        } else {
            0.0
        };
        let times: &[f32] = if arap_w > 0.0 { &[t, t2] } else { &[t] };
        let model = &self.model;
        let batch = model.motion(times);
        let wts = nodes::weights(&model.gaussians.means, &model.nodes, &model.binding);
        let means = nodes::warp(
            &model.gaussians.means,
            &model.nodes,
            &model.binding,
            &wts,
            &batch.motions[0],
        );
        let params = Params {
            means,
            ..model.gaussians.clone()
        };
        let (bg, recomposited);
        let target = if cfg.random_background {
            bg = [self.rng.uniform(), self.rng.uniform(), self.rng.uniform()];
            recomposited = view
                .rgb
                .iter()
                .zip(&view.alpha)
                .map(|(c, a)| {
                    std::array::from_fn(|k| c[k] + (bg[k] - cfg.background[k]) * (1.0 - a))
                })
                .collect::<Vec<[f32; 3]>>();
            &recomposited
        } else {
            bg = cfg.background;
            &view.rgb
        };
        let out = render::forward(&params, cam, bg)?;
        let il = photo::image_loss(
            &out.rgb,
            &out.alpha,
            target,
            &view.alpha,
            w,
            h,
            cfg.mask_weight,
        )?;
        let (psnr, mut total) = (il.psnr, il.loss);
        let grads = render::backward(&params, cam, &out, &il.d_rgb, &il.d_alpha)?;
        let wg = nodes::warp_backward(
            &model.gaussians.means,
            &model.nodes,
            &model.binding,
            &wts,
            &batch.motions[0],
            &grads.means,
        );
        let mut mg = MotionGrads::zeros(&batch);
        mg.t[0] = wg.t.clone();
        mg.r[0] = wg.r.clone();
        let mut node_pos_grad = wg.p.clone();
        // Projection loss: deformed nodes against this frame's 2D skeleton.
        let pa = model.deformed_nodes(&batch.motions[0]);
        let proj = Projector::new(cam);
        if let Some(sk) = &view.skeleton {
            let pj: Vec<Option<([f32; 2], [[f32; 3]; 2])>> =
                pa.iter().map(|p| proj.project_with_jacobian(*p)).collect();
            let uv: Vec<[f32; 2]> = pj
                .iter()
                .map(|o| o.map_or([f32::NAN; 2], |(uv, _)| uv))
                .collect();
            let (lp, guv) = sk.chamfer(&uv);
            let wp = self.proj.weight(f, cfg.proj_weight);
            self.proj.record(f, lp);
            total += (wp * lp) as f64;
            for (k, o) in pj.iter().enumerate() {
                if let Some((_, j)) = o {
                    for a in 0..3 {
                        let d = wp * (j[0][a] * guv[k][0] + j[1][a] * guv[k][1]);
                        mg.t[0][k][a] += d;
                        node_pos_grad[k][a] += d;
                    }
                }
            }
        }
        if arap_w > 0.0 {
            let pb = model.deformed_nodes(&batch.motions[1]);
            let (la, ga, gb) = nodes::arap(&pa, &pb, &model.neighbours);
            total += (arap_w * la) as f64;
            for k in 0..pa.len() {
                for a in 0..3 {
                    mg.t[0][k][a] += arap_w * ga[k][a];
                    mg.t[1][k][a] += arap_w * gb[k][a];
                    node_pos_grad[k][a] += arap_w * (ga[k][a] + gb[k][a]);
                }
            }
        }
        let mut mlp_grad = vec![0.0; model.mlp.num_params()];
        model.motion_backward(&batch, &mg, &mut mlp_grad, &mut node_pos_grad);
        // View-space gradient norm for densification: |dL/dx'| scaled to pixels.
        for (i, g) in grads.means.iter().enumerate() {
            let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            if n > 0.0 {
                let depth = -proj.to_cam(params.means[i])[2];
                self.grad_accum[i] += n * depth.max(1e-3) / cam.fx;
                self.grad_count[i] += 1;
            }
        }
        // Adam updates.
        let gr = self.groups;
        let model = &mut self.model;
        self.adam.step3(gr.means, &mut model.gaussians.means, &wg.x);
        if let (LogScales::Isotropic(s), LogScales::Isotropic(gs)) =
            (&mut model.gaussians.log_scales, &grads.log_scales)
        {
            self.adam.step(gr.scales, s, gs);
        }
        self.adam.step(
            gr.opacity,
            &mut model.gaussians.opacity_logits,
            &grads.opacity_logits,
        );
        self.adam
            .step3(gr.color, &mut model.gaussians.sh, &grads.sh);
        self.adam
            .step3(gr.node_pos, &mut model.nodes.positions, &node_pos_grad);
        self.adam.step(gr.node_rho, &mut model.nodes.rho, &wg.rho);
        self.adam
            .step(gr.node_omega, &mut model.nodes.omega, &wg.omega);
        self.adam.step(gr.mlp, &mut model.mlp.params, &mlp_grad);
        self.iteration += 1;
        let it = self.iteration;
        let de = cfg.densify_every.max(1);
        let fr = self.frac();
        if it.is_multiple_of(de) && fr > cfg.densify_from && fr <= cfg.densify_until {
            self.densify_and_prune();
        }
        if !self.resampled && fr >= cfg.resample_at {
            self.resample_nodes();
        }
        Ok(StepStats { loss: total, psnr })
    }

    /// Clones (small) or splits (large) the Gaussians with the largest mean view-space
    /// gradients, up to the budget, and prunes nearly transparent ones.
    pub fn densify_and_prune(&mut self) {
        let n = self.model.gaussians.len();
        let scales = self.model.log_scales().to_vec();
        let mut avg: Vec<(f32, usize)> = (0..n)
            .filter(|&i| self.grad_count[i] > 0)
            .map(|i| (self.grad_accum[i] / self.grad_count[i] as f32, i))
            .collect();
        avg.sort_by(|a, b| b.0.total_cmp(&a.0));
        let room = self.config.max_gaussians.saturating_sub(n);
        // The top tenth by gradient, when above the median of the visible ones (a quantile
        // rule: it needs no threshold tuned to the image size).
        let median = avg.get(avg.len() / 2).map_or(0.0, |a| a.0);
        let pick: Vec<usize> = avg
            .iter()
            .take((n / 10).min(room))
            .filter(|a| a.0 > 2.0 * median && a.0 > 0.0)
            .map(|a| a.1)
            .collect();
        let split_above = 0.01 * self.extent;
        let g = &mut self.model.gaussians;
        let mut added = 0;
        for &i in &pick {
            let s = scales[i].exp();
            let mut m = g.means[i];
            let mut ls = scales[i];
            if s > split_above {
                // Split: two smaller copies displaced by one sigma each way.
                let d = [self.rng.normal(), self.rng.normal(), self.rng.normal()];
                for a in 0..3 {
                    g.means[i][a] += s * d[a];
                    m[a] -= s * d[a];
                }
                ls -= 1.6f32.ln();
                if let LogScales::Isotropic(v) = &mut g.log_scales {
                    v[i] = ls;
                }
            }
            g.means.push(m);
            if let LogScales::Isotropic(v) = &mut g.log_scales {
                v.push(ls);
            }
            g.rotations.push([1.0, 0.0, 0.0, 0.0]);
            g.opacity_logits.push(g.opacity_logits[i]);
            g.sh.push(g.sh[i]);
            added += 1;
        }
        let gr = self.groups;
        for id in [gr.means, gr.scales, gr.opacity, gr.color] {
            self.adam.grow(id, added);
        }
        let total = g.len();
        let keep: Vec<bool> = (0..total)
            .map(|i| sigmoid(g.opacity_logits[i]) > 0.005)
            .collect();
        if keep.iter().filter(|k| **k).count() >= 16 {
            self.retain(&keep);
        }
        let n = self.model.gaussians.len();
        self.grad_accum = vec![0.0; n];
        self.grad_count = vec![0; n];
        self.model.rebind();
    }

    fn retain(&mut self, keep: &[bool]) {
        let g = &mut self.model.gaussians;
        retain_by(&mut g.means, keep);
        retain_by(&mut g.rotations, keep);
        retain_by(&mut g.opacity_logits, keep);
        retain_by(&mut g.sh, keep);
        if let LogScales::Isotropic(v) = &mut g.log_scales {
            retain_by(v, keep);
        }
        let gr = self.groups;
        for id in [gr.means, gr.scales, gr.opacity, gr.color] {
            self.adam.retain(id, keep);
        }
    }

    /// Re-samples the nodes by farthest-point sampling of the Gaussians' trajectories at 16
    /// times, so nodes spread over parts that move differently, not just over space.
    pub fn resample_nodes(&mut self) {
        self.resampled = true;
        let times: Vec<f32> = (0..16).map(|i| i as f32 / 15.0).collect();
        let (traj, _) = self.model.trajectories(&times);
        let n = traj.n;
        if n == 0 {
            return;
        }
        let mut feat = vec![0.0f32; n * 48];
        for t in 0..16 {
            for (i, p) in traj.frame(t).iter().enumerate() {
                feat[i * 48 + t * 3..i * 48 + t * 3 + 3].copy_from_slice(p);
            }
        }
        let idx = nodes::farthest_point_sampling(&feat, 48, self.config.nodes.max(1));
        let pos: Vec<[f32; 3]> = idx.iter().map(|&i| self.model.gaussians.means[i]).collect();
        self.model.nodes = Nodes::new(pos, 0.1 * self.extent);
        let m = self.model.nodes.len();
        let gr = self.groups;
        for (id, len) in [(gr.node_pos, m * 3), (gr.node_rho, m), (gr.node_omega, m)] {
            let g = &mut self.adam.groups[id];
            g.m = vec![0.0; len];
            g.v = vec![0.0; len];
            g.t = 0;
        }
        self.model.rebind();
    }
}

fn retain_by<T>(v: &mut Vec<T>, keep: &[bool]) {
    let mut i = 0;
    v.retain(|_| {
        i += 1;
        keep[i - 1]
    });
}

/// Mean PSNR and SSIM of the node-driven model over `views`.
pub fn evaluate(
    model: &Model,
    views: &[View],
    background: [f32; 3],
) -> Result<(f64, f64), TrainError> {
    if views.is_empty() {
        return Err(TrainError::Input("no views to evaluate".into()));
    }
    let (mut p, mut s) = (0.0, 0.0);
    for v in views {
        let b = model.motion(&[v.time]);
        let params = model.deformed_gaussians(&b.motions[0]);
        let out = render::forward(&params, &v.camera, background)?;
        let (w, h) = (v.camera.width, v.camera.height);
        p += loss::psnr(&out.rgb, &v.rgb, w, h)?.min(99.0);
        s += photo::ssim(&out.rgb, &v.rgb, w, h)?.0 as f64;
    }
    Ok((p / views.len() as f64, s / views.len() as f64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Camera;
    use glam::Vec3;

    fn view(time: f32) -> View {
        View {
            time,
            camera: Camera::look_at(4, 4, 0.8, Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::Y),
            rgb: vec![[1.0; 3]; 16],
            alpha: vec![0.0; 16],
            skeleton: None,
        }
    }

    /// View `k` of 24 around a ring, at time `k / 23`, of a sphere of radius 0.4 at `centre`.
    fn sphere_view(k: usize, centre: Vec3) -> View {
        let az = k as f32 / 24.0 * std::f32::consts::TAU;
        let eye = 4.0 * Vec3::new(az.cos(), 0.3, az.sin());
        let camera = Camera::look_at(32, 32, 0.8, eye, Vec3::ZERO, Vec3::Y);
        let alpha = crate::recon::hull::sphere_mask(&camera, centre, 0.4)
            .data
            .iter()
            .map(|&inside| f32::from(inside))
            .collect();
        View {
            time: k as f32 / 23.0,
            camera,
            rgb: vec![[0.5; 3]; 32 * 32],
            alpha,
            skeleton: None,
        }
    }

    #[test]
    fn the_hull_of_every_view_replaces_a_window_that_moves_too_much() {
        let jump = |k: usize| Vec3::new(if k.is_multiple_of(2) { 0.8 } else { -0.8 }, 0.0, 0.0);
        let config = TrainConfig {
            hull_times: 6,
            hull_compare: true,
            hull_resolution: 24,
            ..TrainConfig::quick()
        };
        // The sphere jumps about in the first 6 times, then stays: the whole clip's hull wins.
        let views: Vec<View> = (0..24)
            .map(|k| sphere_view(k, if k < 6 { jump(k) } else { Vec3::ZERO }))
            .collect();
        let (_, c) = initial_hull(&views, &config).unwrap();
        let (w, e) = (c.window_coverage.unwrap(), c.every_view_coverage.unwrap());
        assert_eq!(c.times, 0, "window {w}, every view {e}");
        // It stays for the first 6 times, then jumps about: the window wins.
        let views: Vec<View> = (0..24)
            .map(|k| sphere_view(k, if k < 6 { Vec3::ZERO } else { jump(k) }))
            .collect();
        let (_, c) = initial_hull(&views, &config).unwrap();
        let (w, e) = (c.window_coverage.unwrap(), c.every_view_coverage.unwrap());
        assert_eq!(c.times, 6, "window {w}, every view {e}");
        assert!(w > 0.9 && w > e, "window {w}, every view {e}");
        // Without the comparison the window is kept whatever it covers.
        let fixed = TrainConfig {
            hull_compare: false,
            ..config
        };
        let (_, c) = initial_hull(&views, &fixed).unwrap();
        assert_eq!((c.times, c.every_view_coverage), (6, None));
    }

    #[test]
    fn hull_views_keep_every_view_of_the_first_times() {
        // Unsorted, two views at t = 0.1.
        let views: Vec<View> = [0.3, 0.1, 0.0, 0.1, 0.2].map(view).into();
        let times = |n| -> Vec<f32> { hull_views(&views, n).iter().map(|v| v.time).collect() };
        assert_eq!(times(2), vec![0.1, 0.0, 0.1]);
        assert_eq!(times(1), vec![0.0]);
        // 0, or more times than there are: every view.
        assert_eq!(times(0).len(), 5);
        assert_eq!(times(9).len(), 5);
    }
}
