//! Skinning weights and poses fitted to the motion by pointwise supervision.
//!
//! Solver: alternating closed-form blocks in f64, in the spirit of SSDR (Le & Deng 2012)
//! but on the RigGS hierarchy. Per frame, bones are visited parents first; bone j's world
//! rotation is the weighted Procrustes solution of its residual (the target minus every
//! other bone's contribution) with its pivot pinned at the parent's transformed joint, so
//! the hierarchy holds exactly after every sweep; the root also gets the free translation
//! tau. Frames are independent given the weights (rayon over frames). Weights are then
//! solved per element (rayon over elements) as a least-squares problem over its nearest
//! bones with w >= 0 and sum w = 1, a small ridge toward the RBF prior, and top-k sparsity.
//! Each block is a global minimiser of its sub-problem, so the objective never increases.
//! After the sweeps, a few Levenberg-Marquardt iterations move all of a frame's rotations
//! together (the sweeps alone crawl where bones are coupled); their normal equations come
//! from moments per pair of influence bones, and each step is a Cholesky solve.
//!
//! Weights keep the RigGS form `w_ij ∝ exp(-d_ij^2 / (2 r_j^2)) eta_ij` (d_ij: distance to
//! bone segment (J_p, J_j)): the RBF gives the initial weights and the candidate bones,
//! the fitted weights are the RBF times per-element factors eta_ij = w_ij / rbf_ij.
//!
//! Temporal smoothness: each rotation is pulled (weakly) toward the mean of its
//! neighbouring frames' rotations from the previous iteration, which also fixes the
//! rotation about the line for collinear supports; quaternions are kept in one hemisphere
//! frame to frame.

use super::math::{
    chordal_mean, fit_rigid, outer, rotation_from_covariance, segment_distance, simplex_qp,
    solve_spd, sym_eigen3, v, PointMap, QpScratch, Rigid,
};
use glam::{DAffine3, DMat3, DQuat, DVec3};
use rayon::prelude::*;

/// A rest skeleton: joint positions and parents (parents before children, joint 0 the root).
#[derive(Clone, Debug, PartialEq)]
pub struct Bones {
    /// Parent of each joint.
    pub parents: Vec<Option<usize>>,
    /// Rest joint positions.
    pub joints: Vec<DVec3>,
    /// Bones that also translate against their parent (a prismatic joint: a telescoping
    /// arm); the others only turn about their pivot.
    pub sliding: Vec<bool>,
}

impl Bones {
    /// A skeleton whose bones only turn.
    pub fn new(parents: Vec<Option<usize>>, joints: Vec<DVec3>) -> Bones {
        let sliding = vec![false; parents.len()];
        Bones {
            parents,
            joints,
            sliding,
        }
    }
    /// True when bone j translates against its parent (never for a root: tau moves it).
    pub fn slides(&self, j: usize) -> bool {
        self.parents[j].is_some() && self.sliding.get(j).copied().unwrap_or(false)
    }
    /// Number of bones (= joints).
    pub fn len(&self) -> usize {
        self.parents.len()
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.parents.is_empty()
    }
    /// The point bone j rotates about: its parent joint, or the root joint itself.
    pub fn pivot(&self, j: usize) -> DVec3 {
        self.joints[self.parents[j].unwrap_or(j)]
    }
    /// The segment of bone j (a point for the root).
    pub fn segment(&self, j: usize) -> (DVec3, DVec3) {
        (self.pivot(j), self.joints[j])
    }
    /// Children of every joint.
    pub fn children(&self) -> Vec<Vec<usize>> {
        let mut c = vec![Vec::new(); self.len()];
        for (j, p) in self.parents.iter().enumerate() {
            if let Some(p) = p {
                c[*p].push(j);
            }
        }
        c
    }
}

/// One frame's pose: local rotation per bone about its pivot, the root translation, and the
/// slide of each sliding bone.
#[derive(Clone, Debug, PartialEq)]
pub struct Pose {
    /// Local rotations.
    pub local: Vec<DQuat>,
    /// Root translation tau.
    pub tau: DVec3,
    /// Translation of each bone in its parent's frame, applied after its rotation (zero
    /// for bones that do not slide): `A_j = [R_j | c - R_j c + s_j]`.
    pub slide: Vec<DVec3>,
}

impl Pose {
    /// The rest pose.
    pub fn identity(j: usize) -> Pose {
        Pose::new(vec![DQuat::IDENTITY; j], DVec3::ZERO)
    }
    /// A pose of rotations and a root translation, no bone sliding.
    pub fn new(local: Vec<DQuat>, tau: DVec3) -> Pose {
        let slide = vec![DVec3::ZERO; local.len()];
        Pose { local, tau, slide }
    }
}

/// World transforms G_j (tau included) by the RigGS forward kinematics.
pub fn globals(b: &Bones, p: &Pose) -> Vec<Rigid> {
    let mut g: Vec<Rigid> = Vec::with_capacity(b.len());
    for j in 0..b.len() {
        let mut a = Rigid::about(p.local[j], b.pivot(j));
        if b.slides(j) {
            a.t += p.slide[j];
        }
        g.push(match b.parents[j] {
            Some(pa) => g[pa].mul(&a),
            None => Rigid {
                r: a.r,
                t: a.t + p.tau,
            },
        });
    }
    g
}

/// Local pose from world transforms that satisfy the hierarchy (a bone that does not slide
/// keeps only its rotation against its parent).
pub fn pose_from_globals(b: &Bones, g: &[Rigid]) -> Pose {
    let mut slide = vec![DVec3::ZERO; b.len()];
    let local: Vec<DQuat> = (0..b.len())
        .map(|j| match b.parents[j] {
            Some(p) => {
                let r = (g[p].r.inverse() * g[j].r).normalize();
                if b.slides(j) {
                    // A_j = G_p^-1 G_j; its translation less the turn about the pivot.
                    let c = b.pivot(j);
                    let t = g[p].r.inverse() * (g[j].t - g[p].t);
                    slide[j] = t - (c - r * c);
                }
                r
            }
            None => g[j].r,
        })
        .collect();
    let p0 = b.pivot(0);
    let tau = if b.is_empty() {
        DVec3::ZERO
    } else {
        g[0].t - (p0 - g[0].r * p0)
    };
    Pose { local, tau, slide }
}

/// Sparse weights in f64: `k` (bone, weight) slots per element, zero-weight slots unused.
#[derive(Clone, Debug, PartialEq)]
pub struct Weights {
    /// Slots per element.
    pub k: usize,
    /// Bone of each slot.
    pub bone: Vec<u32>,
    /// Weight of each slot.
    pub w: Vec<f64>,
}

impl Weights {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.w.len() / self.k.max(1)
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.w.is_empty()
    }
    /// Skinned position of element `i` under world transforms `g` (rigid transforms, or
    /// their matrices from [`affines`] in the hot loops: a matrix product is cheaper than a
    /// quaternion rotation).
    pub fn skin<T: PointMap>(&self, i: usize, u: DVec3, g: &[T]) -> DVec3 {
        let mut x = DVec3::ZERO;
        for s in 0..self.k {
            let w = self.w[i * self.k + s];
            if w > 0.0 {
                x += g[self.bone[i * self.k + s] as usize].map_point(u) * w;
            }
        }
        x
    }
    /// Total weight on each of `bones` bones.
    pub fn support(&self, bones: usize) -> Vec<f64> {
        let mut s = vec![0.0; bones];
        for (b, w) in self.bone.iter().zip(&self.w) {
            s[*b as usize] += w.max(0.0);
        }
        s
    }
    /// Every element wholly on its dominant bone.
    pub fn hardened(&self) -> Weights {
        let mut out = self.clone();
        for i in 0..self.len() {
            let d = self.dominant(i) as u32;
            for s in 0..self.k {
                out.bone[i * self.k + s] = if s == 0 { d } else { 0 };
                out.w[i * self.k + s] = if s == 0 { 1.0 } else { 0.0 };
            }
        }
        out
    }
    /// The bone with the largest weight of element i.
    pub fn dominant(&self, i: usize) -> usize {
        (0..self.k)
            .max_by(|&a, &b| self.w[i * self.k + a].total_cmp(&self.w[i * self.k + b]))
            .map(|s| self.bone[i * self.k + s] as usize)
            .unwrap_or(0)
    }
}

/// Rigid transforms as affine matrices.
pub fn affines(g: &[Rigid]) -> Vec<DAffine3> {
    g.iter().map(Rigid::affine).collect()
}

/// Options of the pose and weight fit.
#[derive(Clone, Debug, PartialEq)]
pub struct FitOptions {
    /// Influences per element.
    pub k: usize,
    /// Outer iterations (poses then weights).
    pub iters: usize,
    /// Bone sweeps per frame per pose solve.
    pub sweeps: usize,
    /// Levenberg-Marquardt iterations per frame after the sweeps.
    pub gn_iters: usize,
    /// Strength of the temporal-smoothness prior on rotations (relative to the data term).
    pub smooth: f64,
    /// Ridge of the weight solve toward the RBF prior, as a distance in units of the
    /// scene diagonal (a weight change of 1 costs as much as this error in every frame).
    pub ridge: f64,
    /// Start from hard (largest-RBF) weights instead of the soft RBF top-k.
    pub hard_init: bool,
    /// Candidate bones per element beyond k.
    pub extra_candidates: usize,
    /// Most elements the poses are fitted on (an even spread of them; 0: all).
    pub pose_elements: usize,
    /// Solve the rest shape in every alternation too (see [`fit_rest`]), not only in the
    /// final polish of `rig_motion`.
    pub solve_rest: bool,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            k: 4,
            iters: 6,
            sweeps: 2,
            gn_iters: 3,
            smooth: 1e-4,
            ridge: 1e-4,
            extra_candidates: 8,
            hard_init: true,
            pose_elements: 2000,
            solve_rest: false,
        }
    }
}

/// Per-element candidate bones (nearest by segment distance) and their RBF values.
pub struct Candidates {
    /// Candidates per element.
    pub c: usize,
    /// Bone indices, `c` per element.
    pub bone: Vec<u32>,
    /// Normalised RBF weights over those bones.
    pub rbf: Vec<f64>,
}

/// RBF radii per bone: half the bone length, at least a quarter of the mean bone length.
fn radii(b: &Bones) -> Vec<f64> {
    let lens: Vec<f64> = (0..b.len())
        .map(|j| {
            let (a, c) = b.segment(j);
            (c - a).length()
        })
        .collect();
    let nonzero: Vec<f64> = lens.iter().copied().filter(|l| *l > 0.0).collect();
    let mean = if nonzero.is_empty() {
        1.0
    } else {
        nonzero.iter().sum::<f64>() / nonzero.len() as f64
    };
    lens.iter().map(|l| 0.5 * l.max(0.5 * mean)).collect()
}

/// The candidate bones of every element and their RBF weights (computed in log space so
/// far elements never underflow to all-zero rows).
pub fn candidates(b: &Bones, rest: &[DVec3], c: usize) -> Candidates {
    let c = c.min(b.len()).max(1);
    let r = radii(b);
    let rows: Vec<(Vec<u32>, Vec<f64>)> = rest
        .par_iter()
        .map(|&u| {
            let mut d: Vec<(f64, usize)> = (0..b.len())
                .map(|j| {
                    let (a, e) = b.segment(j);
                    let dj = segment_distance(u, a, e);
                    (-(dj * dj) / (2.0 * r[j] * r[j]), j)
                })
                .collect();
            d.sort_by(|x, y| y.0.total_cmp(&x.0));
            d.truncate(c);
            let top = d[0].0;
            let e: Vec<f64> = d.iter().map(|(l, _)| (l - top).exp()).collect();
            let s: f64 = e.iter().sum();
            (
                d.iter().map(|(_, j)| *j as u32).collect(),
                e.iter().map(|x| x / s).collect(),
            )
        })
        .collect();
    let mut out = Candidates {
        c,
        bone: Vec::with_capacity(rest.len() * c),
        rbf: Vec::with_capacity(rest.len() * c),
    };
    for (bj, w) in rows {
        out.bone.extend(bj);
        out.rbf.extend(w);
    }
    out
}

/// Top-k of the RBF weights, renormalised: the initial weights.
pub fn rbf_weights(cand: &Candidates, k: usize) -> Weights {
    let n = cand.bone.len() / cand.c;
    let mut w = Weights {
        k,
        bone: vec![0; n * k],
        w: vec![0.0; n * k],
    };
    for i in 0..n {
        let kk = k.min(cand.c);
        let s: f64 = cand.rbf[i * cand.c..i * cand.c + kk].iter().sum();
        for slot in 0..kk {
            w.bone[i * k + slot] = cand.bone[i * cand.c + slot];
            w.w[i * k + slot] = cand.rbf[i * cand.c + slot] / s;
        }
    }
    w
}

/// Everything a per-frame solve needs that does not change across frames.
///
/// Every sum a pose solve takes over the elements is a sum over pairs of influence bones of
/// pose-independent moments of the rest shape (w_s w_t d d^T, w_s w_t d, w_s w_t with d the
/// rest position about the rest centroid), moved by the two bones' transforms, plus one
/// frame's moments of the targets against the rest shape per bone. Both are collected once
/// (the pairs per weight solve, the targets per frame), so a block step or a
/// Levenberg-Marquardt system costs a few operations per bone pair, not per element.
pub struct Problem<'a> {
    /// The skeleton.
    pub bones: &'a Bones,
    /// Rest positions of the elements.
    pub rest: &'a [DVec3],
    /// Current weights.
    pub weights: &'a Weights,
    /// Euler-tour entry and exit of each bone: k is below j iff tin[j] <= tin[k] < tout[j].
    tin: Vec<usize>,
    tout: Vec<usize>,
    /// Bones of each subtree.
    sub_bones: Vec<Vec<usize>>,
    /// Distinct ordered pairs of bones that influence one element together (a bone with
    /// itself included).
    pairs: Vec<(u32, u32)>,
    /// Indices into `pairs` of the pairs whose first bone is each bone.
    pairs_from: Vec<Vec<u32>>,
    /// Rest moments of each pair.
    moments: Vec<RestPair>,
    /// Centroid of the rest positions (the moments are taken about it).
    centroid: DVec3,
    /// The sliding bones, in order: their translations follow the root's in a parameter step.
    sliding: Vec<usize>,
}

/// Sums over elements and influence pairs (s on bone a, t on bone b) of one bone pair, in
/// the rest shape about its centroid: w_s w_t d d^T, w_s w_t d and w_s w_t.
#[derive(Clone, Copy)]
struct RestPair {
    dd: DMat3,
    d: DVec3,
    n: f64,
}

impl RestPair {
    const ZERO: RestPair = RestPair {
        dd: DMat3::ZERO,
        d: DVec3::ZERO,
        n: 0.0,
    };
}

/// One target frame against the rest shape, per bone: sums of w_s d y^T and w_s y, with
/// y an element's target less its weight total times `o` (the targets' centroid, which
/// keeps the sums free of the scene's offset from the origin).
pub struct FrameMoments {
    o: DVec3,
    dy: Vec<DMat3>,
    y: Vec<DVec3>,
    /// Sum of |y|^2.
    yy: f64,
}

impl FrameMoments {
    /// Sum of w_s x_s y^T over bone a's influences, x_s its world position with the rest
    /// centroid placed at `t` (rotation `r`).
    fn placed(&self, a: usize, r: DMat3, t: DVec3) -> DMat3 {
        r * self.dy[a] + outer(t, self.y[a])
    }
}

/// A bone pair's moments in the world, relative to a point: sum of w_s w_t x_s x_t^T and the
/// first moments of each side.
struct WorldPair {
    xx: DMat3,
    xa: DVec3,
    xb: DVec3,
}

/// Sum of x cross y over the terms of a moment `m` = sum of x y^T.
fn cross_of(m: DMat3) -> DVec3 {
    let e = |r: usize, c: usize| m.col(c)[r];
    DVec3::new(e(1, 2) - e(2, 1), e(2, 0) - e(0, 2), e(0, 1) - e(1, 0))
}

/// Sum of the products of the entries of two matrices: tr(a b^T).
fn frobenius(a: DMat3, b: DMat3) -> f64 {
    a.x_axis.dot(b.x_axis) + a.y_axis.dot(b.y_axis) + a.z_axis.dot(b.z_axis)
}

impl<'a> Problem<'a> {
    /// Prepares subtree membership and the rest moments of every pair of influence bones.
    pub fn new(bones: &'a Bones, rest: &'a [DVec3], weights: &'a Weights) -> Self {
        let n = bones.len();
        let children = bones.children();
        let (mut tin, mut tout) = (vec![0; n], vec![0; n]);
        let mut clock = 0;
        let mut stack: Vec<(usize, bool)> = (0..n)
            .filter(|&j| bones.parents[j].is_none())
            .map(|j| (j, false))
            .collect();
        while let Some((j, done)) = stack.pop() {
            if done {
                tout[j] = clock;
                continue;
            }
            tin[j] = clock;
            clock += 1;
            stack.push((j, true));
            for &c in children[j].iter().rev() {
                stack.push((c, false));
            }
        }
        let sub_bones: Vec<Vec<usize>> = (0..n)
            .map(|j| {
                (0..n)
                    .filter(|&k| tin[j] <= tin[k] && tin[k] < tout[j])
                    .collect()
            })
            .collect();
        let k = weights.k;
        // Pair indices in order of first appearance, looked up in a dense bone x bone table
        // (a hash map here was half of CesiumMan's single-threaded rig time).
        let span = weights
            .bone
            .iter()
            .map(|&x| x as usize + 1)
            .fold(n, usize::max);
        let mut index = vec![u32::MAX; span * span];
        let mut pairs = Vec::new();
        let mut pair_of = vec![u32::MAX; weights.len() * k * k];
        for i in 0..weights.len() {
            for s in 0..k {
                for t in 0..k {
                    if weights.w[i * k + s] > 0.0 && weights.w[i * k + t] > 0.0 {
                        let key = (weights.bone[i * k + s], weights.bone[i * k + t]);
                        let slot = &mut index[key.0 as usize * span + key.1 as usize];
                        if *slot == u32::MAX {
                            *slot = pairs.len() as u32;
                            pairs.push(key);
                        }
                        pair_of[(i * k + s) * k + t] = *slot;
                    }
                }
            }
        }
        let mut pairs_from = vec![Vec::new(); n];
        for (q, &(a, _)) in pairs.iter().enumerate() {
            pairs_from[a as usize].push(q as u32);
        }
        let m = rest.len().min(weights.len());
        let centroid = if m > 0 {
            rest[..m].iter().sum::<DVec3>() / m as f64
        } else {
            DVec3::ZERO
        };
        // Fixed chunks, each accumulated alone and summed in order: the fit (and the merge
        // decisions that hang on it) is bit-for-bit repeatable whatever the threads do.
        let chunk = (m / 8).max(512);
        let parts: Vec<Vec<RestPair>> = (0..m.div_ceil(chunk))
            .into_par_iter()
            .map(|c| {
                let mut acc = vec![RestPair::ZERO; pairs.len()];
                for i in c * chunk..((c + 1) * chunk).min(m) {
                    let d = rest[i] - centroid;
                    let dd = outer(d, d);
                    for s in 0..k {
                        for t in 0..k {
                            let q = pair_of[(i * k + s) * k + t];
                            if q != u32::MAX {
                                let w = weights.w[i * k + s] * weights.w[i * k + t];
                                let r = &mut acc[q as usize];
                                r.dd += dd * w;
                                r.d += d * w;
                                r.n += w;
                            }
                        }
                    }
                }
                acc
            })
            .collect();
        let mut moments = vec![RestPair::ZERO; pairs.len()];
        for part in parts {
            for (m, p) in moments.iter_mut().zip(part) {
                m.dd += p.dd;
                m.d += p.d;
                m.n += p.n;
            }
        }
        Problem {
            bones,
            rest,
            weights,
            tin,
            tout,
            sub_bones,
            pairs,
            pairs_from,
            moments,
            centroid,
            sliding: (0..n).filter(|&j| bones.slides(j)).collect(),
        }
    }

    /// True when bone k is in bone j's subtree.
    fn below(&self, j: usize, k: usize) -> bool {
        self.tin[j] <= self.tin[k] && self.tin[k] < self.tout[j]
    }

    /// The per-bone moments of one target frame (see [`FrameMoments`]).
    fn frame_moments(&self, target: &[[f32; 3]]) -> FrameMoments {
        let w = self.weights;
        let n = self.rest.len().min(w.len()).min(target.len());
        let o = if n > 0 {
            target[..n].iter().map(|t| v(*t)).sum::<DVec3>() / n as f64
        } else {
            DVec3::ZERO
        };
        let nb = self.bones.len();
        let mut fm = FrameMoments {
            o,
            dy: vec![DMat3::ZERO; nb],
            y: vec![DVec3::ZERO; nb],
            yy: 0.0,
        };
        for i in 0..n {
            let slots = i * w.k..(i + 1) * w.k;
            let total: f64 = w.w[slots.clone()].iter().filter(|x| **x > 0.0).sum();
            let y = v(target[i]) - o * total;
            let d = self.rest[i] - self.centroid;
            fm.yy += y.length_squared();
            for s in slots {
                let wv = w.w[s];
                if wv > 0.0 {
                    let a = w.bone[s] as usize;
                    fm.dy[a] += outer(d * wv, y);
                    fm.y[a] += y * wv;
                }
            }
        }
        fm
    }

    /// Rotation matrices of world transforms and where each takes the rest centroid.
    fn placed(&self, g: &[Rigid]) -> (Vec<DMat3>, Vec<DVec3>) {
        let rot: Vec<DMat3> = g.iter().map(|x| DMat3::from_quat(x.r)).collect();
        let at = g.iter().map(|x| x.apply(self.centroid)).collect();
        (rot, at)
    }

    /// The trace of pair q's world moment (see [`Self::world_pair`]): the sum of w_s w_t
    /// x_s . x_t, without the rest of the matrix.
    fn pair_trace(&self, q: usize, ra: DMat3, rb: DMat3, ta: DVec3, tb: DVec3) -> f64 {
        let m = &self.moments[q];
        frobenius(ra * m.dd, rb) + (ra * m.d).dot(tb) + ta.dot(rb * m.d) + ta.dot(tb) * m.n
    }

    /// Pair q's world moments with the centroid placed at `ta` (bone a) and `tb` (bone b),
    /// relative to the same point.
    fn world_pair(&self, q: usize, ra: DMat3, rb: DMat3, ta: DVec3, tb: DVec3) -> WorldPair {
        let m = &self.moments[q];
        let (am, bm) = (ra * m.d, rb * m.d);
        WorldPair {
            xx: ra * m.dd * rb.transpose() + outer(am, tb) + outer(ta, bm) + outer(ta, tb) * m.n,
            xa: am + ta * m.n,
            xb: bm + tb * m.n,
        }
    }

    /// Fits one frame's pose to `target` starting from `init`, with rotations pulled toward
    /// `prior_local` by `smooth`. Block j moves bone j's whole subtree rigidly about bone
    /// j's pivot (the root also translates), solved in closed form over every element the
    /// subtree influences; parents are visited first. `sweeps` such sweeps (0: none), then
    /// `gn_iters` Levenberg-Marquardt iterations on all rotations together.
    pub fn fit_frame(
        &self,
        target: &[[f32; 3]],
        init: &Pose,
        prior_local: &[DQuat],
        smooth: f64,
        sweeps: usize,
        gn_iters: usize,
    ) -> Pose {
        let b = self.bones;
        let fm = self.frame_moments(target);
        let mut g = globals(b, init);
        let (mut rot, mut at) = self.placed(&g);
        let prior = smooth.max(1e-9);
        for _ in 0..sweeps {
            for j in 0..b.len() {
                let c = g[j].apply(b.pivot(j));
                let want = match b.parents[j] {
                    Some(p) => (g[p].r * prior_local[j]).normalize(),
                    None => prior_local[j],
                };
                let q0 = (want * g[j].r.inverse()).normalize();
                let m = self.block_step(&fm, &rot, &at, j, c, q0, prior);
                for &k in &self.sub_bones[j] {
                    g[k] = m.mul(&g[k]);
                    rot[k] = DMat3::from_quat(g[k].r);
                    at[k] = g[k].apply(self.centroid);
                }
            }
        }
        self.gauss_newton(&fm, &mut g, gn_iters, prior_local, smooth);
        pose_from_globals(b, &g)
    }

    /// One block step of [`Self::fit_frame`] from world transforms `g` (for tests).
    #[cfg(test)]
    pub(super) fn block(&self, target: &[[f32; 3]], g: &[Rigid], j: usize, q0: DQuat) -> Rigid {
        let (rot, at) = self.placed(g);
        let c = g[j].apply(self.bones.pivot(j));
        self.block_step(&self.frame_moments(target), &rot, &at, j, c, q0, 1e-4)
    }

    /// The squared error of [`Self::fit_frame`]'s objective from the moments (for tests).
    #[cfg(test)]
    pub(super) fn moment_sse(&self, target: &[[f32; 3]], g: &[Rigid]) -> f64 {
        self.sse_of(&self.frame_moments(target), g)
    }

    /// The rigid motion of bone j's subtree about its world pivot `c` that best fits the
    /// targets with every other bone held (rotation pulled toward `q0` by `prior`; a root
    /// or a sliding bone also translates). Residual model, per element: v - out =
    /// R (x - s c) + s c (+ s t when it translates), x the subtree's blended part and s its
    /// weight; h below is sum (x - s c) (v - out - s c)^T, summed over bone pairs.
    #[allow(clippy::too_many_arguments)]
    fn block_step(
        &self,
        fm: &FrameMoments,
        rot: &[DMat3],
        at: &[DVec3],
        j: usize,
        c: DVec3,
        q0: DQuat,
        prior: f64,
    ) -> Rigid {
        // A root, or a sliding bone, also translates.
        let free = self.bones.parents[j].is_none() || self.bones.slides(j);
        let co = c - fm.o;
        let (mut h, mut spread) = (DMat3::ZERO, 0.0);
        // For the translation: sum s^2, sum s (x - s c) and sum s (v - out - s c).
        let (mut s2, mut sa, mut sb) = (0.0, DVec3::ZERO, DVec3::ZERO);
        for &a in &self.sub_bones[j] {
            let ta = at[a] - c;
            h += fm.placed(a, rot[a], ta);
            sb += fm.y[a];
            for &q in &self.pairs_from[a] {
                let q = q as usize;
                let bb = self.pairs[q].1 as usize;
                let tb = at[bb] - c;
                let mo = &self.moments[q];
                let xa = rot[a] * mo.d + ta * mo.n;
                h -= outer(xa, co);
                sb -= co * mo.n;
                if self.below(j, bb) {
                    spread += self.pair_trace(q, rot[a], rot[bb], ta, tb);
                    s2 += mo.n;
                    sa += xa;
                } else {
                    let m = self.world_pair(q, rot[a], rot[bb], ta, tb);
                    h -= m.xx;
                    sb -= m.xb;
                }
            }
        }
        if !free {
            let r = rotation_from_covariance(h, q0, prior * spread.max(1e-300));
            return Rigid::about(r, c);
        }
        if !(s2 > 0.0) {
            return Rigid::IDENTITY;
        }
        // The weighted Procrustes fit of (x - s c) / s onto (v - out - s c) / s, weights s^2.
        let (ca, cb) = (sa / s2, sb / s2);
        let hc = h - outer(ca, cb) * s2;
        let spread = spread - s2 * ca.length_squared();
        let r = rotation_from_covariance(hc, q0, prior * spread.max(1e-300));
        // x -> R (x - c) + c + t
        Rigid {
            r,
            t: c - r * c + cb - r * ca,
        }
    }

    /// The moments of every target frame, for [`Self::merged_rmse`].
    pub fn frames_moments(&self, targets: &[&[[f32; 3]]]) -> Vec<FrameMoments> {
        targets.par_iter().map(|t| self.frame_moments(t)).collect()
    }

    /// RMSE over the frames of `fms` of the elements skinned on a merged skeleton `nb` in
    /// `poses`, bone a's weights moved to bone `map[a]` (as [`super::merge::remap_weights`]
    /// does): blending is linear in the weights, so the moments of the unmerged weights
    /// serve, each old bone placed where its new bone is.
    pub fn merged_rmse(
        &self,
        fms: &[FrameMoments],
        nb: &Bones,
        poses: &[Pose],
        map: &[usize],
    ) -> f64 {
        let n = self.rest.len();
        if n == 0 || fms.is_empty() {
            return 0.0;
        }
        let sum: f64 = fms
            .iter()
            .zip(poses)
            .map(|(fm, p)| {
                let g = globals(nb, p);
                let placed: Vec<Rigid> = map.iter().map(|&m| g[m]).collect();
                self.sse_of(fm, &placed)
            })
            .sum();
        (sum / (n * fms.len()) as f64).sqrt()
    }

    /// Squared error of the skinned elements under world transforms `g` against the frame
    /// of `fm`, from the moments.
    fn sse_of(&self, fm: &FrameMoments, g: &[Rigid]) -> f64 {
        let (rot, at) = self.placed(g);
        let at: Vec<DVec3> = at.iter().map(|x| *x - fm.o).collect();
        let pairs: f64 = self
            .pairs
            .iter()
            .enumerate()
            .map(|(q, &(a, b))| {
                let (a, b) = (a as usize, b as usize);
                self.pair_trace(q, rot[a], rot[b], at[a], at[b])
            })
            .sum();
        let cross: f64 = (0..rot.len())
            .map(|a| {
                let m = fm.placed(a, rot[a], at[a]);
                m.x_axis.x + m.y_axis.y + m.z_axis.z
            })
            .sum();
        (pairs - 2.0 * cross + fm.yy).max(0.0)
    }

    /// Squared error of predictions against a target.
    fn sse(pred: &[DVec3], target: &[[f32; 3]]) -> f64 {
        pred.iter()
            .zip(target)
            .map(|(p, t)| (*p - v(*t)).length_squared())
            .sum()
    }

    /// Predictions of every element under world transforms g.
    fn predict(&self, g: &[Rigid]) -> Vec<DVec3> {
        let m = affines(g);
        (0..self.rest.len())
            .map(|i| self.weights.skin(i, self.rest[i], &m))
            .collect()
    }

    /// Normal equations of the joint problem at g: unknowns are a world-frame rotation
    /// vector per bone (applied about its current pivot to its whole subtree), the root
    /// translation, and a world-frame translation of each sliding bone's subtree. Returns
    /// (J^T J, J^T e) with e = prediction - target.
    pub fn normal_equations(&self, target: &[[f32; 3]], g: &[Rigid]) -> (Vec<f64>, Vec<f64>) {
        self.normal_equations_of(&self.frame_moments(target), g)
    }

    /// [`Self::normal_equations`] from a frame's moments.
    ///
    /// With y_a = sum of w_s (x_s - p_a) over an element's influences s below bone a (p_a
    /// its pivot), J_a^T J_b = (y_a . y_b) I - y_b y_a^T. Summed over elements, that is a
    /// sum over pairs of influence bones (u, v) of moments of w_s w_t x_s, x_t (the rest
    /// pairs moved by the two bones), summed over subtrees in both indices, and only then
    /// combined with the pivots.
    fn normal_equations_of(&self, fm: &FrameMoments, g: &[Rigid]) -> (Vec<f64>, Vec<f64>) {
        let b = self.bones;
        let nb = b.len();
        let slid = &self.sliding;
        let np = 3 * nb + 3 + 3 * slid.len();
        let ot = 3 * nb;
        let pivots: Vec<DVec3> = (0..nb).map(|j| g[j].apply(b.pivot(j))).collect();
        // Moments are taken about the targets' centroid, so that x x^T does not swamp the
        // lever arms when the object sits far from the origin.
        let o = fm.o;
        let (rot, at) = self.placed(g);
        let at: Vec<DVec3> = at.iter().map(|x| *x - o).collect();
        let mut full = vec![PairMoments::default(); nb * nb];
        let mut bones_m = vec![BoneMoments::default(); nb];
        // Sums over elements of the weight total times the residual, and of the total squared.
        let (mut esum, mut wsum) = (DVec3::ZERO, 0.0);
        for (q, &(u, vv)) in self.pairs.iter().enumerate() {
            let (u, vv) = (u as usize, vv as usize);
            let m = self.world_pair(q, rot[u], rot[vv], at[u], at[vv]);
            let n = self.moments[q].n;
            full[u * nb + vv] = PairMoments {
                ts: m.xx.transpose(),
                t: m.xb,
                s: m.xa,
                w: n,
            };
            let bm = &mut bones_m[u];
            bm.x += m.xa;
            bm.w += n;
            bm.xe += cross_of(m.xx);
            bm.we += m.xb;
            esum += m.xa;
            wsum += n;
        }
        for (a, bm) in bones_m.iter_mut().enumerate() {
            bm.xe -= cross_of(fm.placed(a, rot[a], at[a]));
            bm.we -= fm.y[a];
            esum -= fm.y[a];
        }
        // Children follow their parents, so reverse order sees every subtree complete.
        for j in (0..nb).rev() {
            if let Some(p) = b.parents[j] {
                for u in 0..nb {
                    let m = full[u * nb + j];
                    full[u * nb + p].merge(&m);
                }
                let m = bones_m[j];
                bones_m[p].merge(&m);
            }
        }
        for j in (0..nb).rev() {
            if let Some(p) = b.parents[j] {
                for vv in 0..nb {
                    let m = full[j * nb + vv];
                    full[p * nb + vv].merge(&m);
                }
            }
        }
        let mut jtj = vec![0.0; np * np];
        let mut jte = vec![0.0; np];
        // d pred / d t = (the element's weight total) I.
        for r in 0..3 {
            jte[ot + r] = esum[r];
            jtj[(ot + r) * np + ot + r] = wsum;
        }
        for a in 0..nb {
            let pa = pivots[a] - o;
            let bmom = &bones_m[a];
            let ga = bmom.xe - pa.cross(bmom.we);
            for r in 0..3 {
                jte[3 * a + r] = ga[r];
            }
            add_translation_block(&mut jtj, np, a, ot, bmom.x - pa * bmom.w);
            for bb in a..nb {
                let pb = pivots[bb] - o;
                let m = &full[a * nb + bb];
                // sum y_b y_a^T = sum w_s w_t (x_t - p_b)(x_s - p_a)^T
                let y = m.ts - outer(m.t, pa) - outer(pb, m.s) + outer(pb, pa) * m.w;
                let d = y.x_axis.x + y.y_axis.y + y.z_axis.z;
                for r in 0..3 {
                    let row = &mut jtj[(3 * a + r) * np + 3 * bb..(3 * a + r) * np + 3 * bb + 3];
                    for (cc, x) in row.iter_mut().enumerate() {
                        *x += if r == cc { d } else { 0.0 } - y.col(cc)[r];
                    }
                }
            }
        }
        // Bone blocks filled their upper triangle only (and the translation blocks both).
        for r in 0..3 * nb {
            for c in 0..r {
                if r / 3 != c / 3 {
                    jtj[r * np + c] = jtj[c * np + r];
                }
            }
        }
        // A slide t of bone j moves each element by s t, s its weight on j's subtree: with
        // the root translation sum s (its weight total), with slide k sum s s_k, with bone
        // a's rotation skew(sum s y_a); J^T e is sum s (prediction - target), the subtree's
        // `we`.
        for (k, &j) in slid.iter().enumerate() {
            let os = ot + 3 + 3 * k;
            let e = bones_m[j].we;
            for r in 0..3 {
                jte[os + r] = e[r];
                jtj[(os + r) * np + ot + r] = bones_m[j].w;
                jtj[(ot + r) * np + os + r] = bones_m[j].w;
            }
            for (k2, &j2) in slid.iter().enumerate() {
                let w = full[j * nb + j2].w;
                for r in 0..3 {
                    jtj[(os + r) * np + ot + 3 + 3 * k2 + r] = w;
                }
            }
            for a in 0..nb {
                let m = &full[a * nb + j];
                add_translation_block(&mut jtj, np, a, os, m.s - (pivots[a] - o) * m.w);
            }
        }
        (jtj, jte)
    }

    /// Applies a parameter step (rotation vectors per bone about their pivots, leaves first so
    /// every pivot is taken before it moves; then the root translation, then a translation
    /// of each sliding bone's subtree, in [`Self::normal_equations`]' order).
    pub fn apply_step(&self, g: &mut [Rigid], step: &[f64]) {
        let b = self.bones;
        let nb = b.len();
        for a in (0..nb).rev() {
            let om = DVec3::new(step[3 * a], step[3 * a + 1], step[3 * a + 2]);
            if om == DVec3::ZERO {
                continue;
            }
            let c = g[a].apply(b.pivot(a));
            let m = Rigid::about(DQuat::from_scaled_axis(om), c);
            for &k in &self.sub_bones[a] {
                g[k] = m.mul(&g[k]);
            }
        }
        for (k, &j) in self.sliding.iter().enumerate() {
            let o = 3 * nb + 3 + 3 * k;
            let t = DVec3::new(step[o], step[o + 1], step[o + 2]);
            for &s in &self.sub_bones[j] {
                g[s].t += t;
            }
        }
        let t = DVec3::new(step[3 * nb], step[3 * nb + 1], step[3 * nb + 2]);
        for x in g.iter_mut() {
            x.t += t;
        }
    }

    /// World-frame rotation vectors from each bone's wanted rotation (its parent's world
    /// rotation times its prior local rotation; the prior itself at a root) to its current one.
    fn prior_residuals(&self, g: &[Rigid], prior_local: &[DQuat]) -> Vec<DVec3> {
        let b = self.bones;
        (0..b.len())
            .map(|j| {
                let want = match b.parents[j] {
                    Some(p) => g[p].r * prior_local[j],
                    None => prior_local[j],
                };
                let mut e = (g[j].r * want.inverse()).normalize();
                if e.w < 0.0 {
                    e = -e;
                }
                e.to_scaled_axis()
            })
            .collect()
    }

    /// Levenberg-Marquardt iterations on all rotations of the frame together, minimising
    /// the squared error plus `mu_j |rotation vector from bone j's prior|^2`, with mu_j
    /// `smooth` times the bone's data spread (the weight the sweeps give the prior: both
    /// minimise one objective). Without the prior the steps wander along directions the
    /// data barely sees (the twist of a thin limb), and the keys spun between frames.
    fn gauss_newton(
        &self,
        fm: &FrameMoments,
        g: &mut Vec<Rigid>,
        iters: usize,
        prior_local: &[DQuat],
        smooth: f64,
    ) {
        if iters == 0 {
            return;
        }
        let nb = self.bones.len();
        let np = 3 * nb + 3 + 3 * self.sliding.len();
        let use_prior = smooth > 0.0 && prior_local.len() == nb;
        let mut mu = vec![0.0; nb];
        let prior_cost = |g: &[Rigid], mu: &[f64]| -> f64 {
            if !use_prior {
                return 0.0;
            }
            self.prior_residuals(g, prior_local)
                .iter()
                .zip(mu)
                .map(|(r, m)| m * r.length_squared())
                .sum()
        };
        let mut err = self.sse_of(fm, g);
        let mut lambda = 1e-6;
        for it in 0..iters {
            let (mut jtj, mut jte) = self.normal_equations_of(fm, g);
            if use_prior {
                if it == 0 {
                    // Fixed over the iterations, so that the objective does not change.
                    for (j, m) in mu.iter_mut().enumerate() {
                        let tr: f64 = (0..3).map(|r| jtj[(3 * j + r) * np + 3 * j + r]).sum();
                        *m = smooth * 0.5 * tr;
                    }
                    err += prior_cost(g, &mu);
                }
                for (j, r) in self.prior_residuals(g, prior_local).iter().enumerate() {
                    for a in 0..3 {
                        jtj[(3 * j + a) * np + 3 * j + a] += mu[j];
                        jte[3 * j + a] += mu[j] * r[a];
                    }
                }
            }
            let mut accepted = false;
            for _ in 0..6 {
                let mut a = jtj.clone();
                let diag_max = (0..np)
                    .map(|d| jtj[d * np + d])
                    .fold(0.0f64, f64::max)
                    .max(1e-300);
                for d in 0..np {
                    a[d * np + d] += lambda * jtj[d * np + d] + 1e-12 * diag_max;
                }
                let rhs: Vec<f64> = jte.iter().map(|x| -x).collect();
                let Some(step) = solve_spd(&mut a, &rhs, np) else {
                    lambda *= 10.0;
                    continue;
                };
                let mut g2 = g.clone();
                self.apply_step(&mut g2, &step);
                let e2 = self.sse_of(fm, &g2) + prior_cost(&g2, &mu);
                if e2 < err {
                    let gain = err - e2;
                    *g = g2;
                    err = e2;
                    lambda = (lambda * 0.3).max(1e-9);
                    accepted = true;
                    // Converged: a further iteration would not change the fit measurably.
                    if gain < 1e-7 * err {
                        return;
                    }
                    break;
                }
                lambda *= 10.0;
            }
            if !accepted {
                break;
            }
        }
    }
}

/// Sums over elements and influence pairs (s on bone u, t on bone v) of one bone pair.
#[derive(Clone, Copy)]
struct PairMoments {
    /// Sum of w_s w_t x_t x_s^T.
    ts: DMat3,
    /// Sum of w_s w_t x_t.
    t: DVec3,
    /// Sum of w_s w_t x_s.
    s: DVec3,
    /// Sum of w_s w_t.
    w: f64,
}

impl Default for PairMoments {
    // Not derived: glam's matrices default to the identity.
    fn default() -> Self {
        PairMoments {
            ts: DMat3::ZERO,
            t: DVec3::ZERO,
            s: DVec3::ZERO,
            w: 0.0,
        }
    }
}

impl PairMoments {
    fn merge(&mut self, o: &PairMoments) {
        self.ts += o.ts;
        self.t += o.t;
        self.s += o.s;
        self.w += o.w;
    }
}

/// Sums over elements of one bone's influences: w_s x_s, w_s, w_s x_s x e and w_s e.
#[derive(Clone, Copy, Default)]
struct BoneMoments {
    x: DVec3,
    w: f64,
    xe: DVec3,
    we: DVec3,
}

impl BoneMoments {
    fn merge(&mut self, o: &BoneMoments) {
        self.x += o.x;
        self.w += o.w;
        self.xe += o.xe;
        self.we += o.we;
    }
}

/// Adds J_a^T J_t = [y_a]x and its transpose (the block column and row of a translation
/// whose parameters start at `ot`).
fn add_translation_block(jtj: &mut [f64], np: usize, a: usize, ot: usize, ya: DVec3) {
    let sk = skew(ya);
    for r in 0..3 {
        for cc in 0..3 {
            let m = sk.col(cc)[r];
            jtj[(3 * a + r) * np + ot + cc] += m;
            jtj[(ot + cc) * np + 3 * a + r] += m;
        }
    }
}

/// Cross-product matrix: skew(y) x = y x x.
pub fn skew(y: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, y.z, -y.y),
        DVec3::new(-y.z, 0.0, y.x),
        DVec3::new(y.y, -y.x, 0.0),
    )
}

/// Rotation priors per frame: the normalised mean of the two neighbouring frames'
/// rotations (hemisphere-aligned), or the frame's own rotation at the ends of the clip (a
/// one-sided mean would pull the end keys back toward their neighbours).
fn smoothing_priors(poses: &[Pose]) -> Vec<Vec<DQuat>> {
    let t = poses.len();
    (0..t)
        .map(|f| {
            let j = poses[f].local.len();
            (0..j)
                .map(|b| {
                    let own = poses[f].local[b];
                    if f == 0 || f + 1 >= t {
                        return own;
                    }
                    chordal_mean([poses[f - 1].local[b], poses[f + 1].local[b]], own).unwrap_or(own)
                })
                .collect()
        })
        .collect()
}

/// Support below which a bone's rotation is treated as left free by the data: this fraction
/// of the mean weight per bone.
const WEAK_SUPPORT: f64 = 0.02;

/// Fixes the rotations that the data leaves (almost) free, frame by frame, without moving
/// any joint: a bone with almost no weight of its own and children of its own may turn
/// about its segment (about its pivot, if it has zero length) without moving its children's
/// pivots, so per-frame fits leave that turn arbitrary, and the keys spin between frames
/// while the world transforms stay put, which breaks interpolation. Such a bone takes the
/// turn that brings it closest to the mean world rotation of its children; the children's
/// world transforms are kept, so only the bone's own (weak) elements can move.
pub fn canonical_gauge(b: &Bones, w: &Weights, poses: &mut [Pose]) {
    let nb = b.len();
    if nb < 2 || w.is_empty() {
        return;
    }
    let support = w.support(nb);
    let floor = WEAK_SUPPORT * w.len() as f64 / nb as f64;
    let children = b.children();
    let weak: Vec<usize> = (0..nb)
        .rev()
        .filter(|&j| support[j] < floor && !children[j].is_empty())
        .collect();
    if weak.is_empty() {
        return;
    }
    let scale = b
        .joints
        .iter()
        .map(|x| (*x - b.joints[0]).length())
        .fold(0.0, f64::max)
        .max(1e-300);
    poses.par_iter_mut().for_each(|pose| {
        let mut g = globals(b, pose);
        // Children first: a weak bone then follows its already canonical children.
        for &j in &weak {
            let gj = g[j];
            let rel = children[j]
                .iter()
                .map(|&c| (g[c].r * gj.r.inverse()).normalize());
            let Some(r) = chordal_mean(rel, DQuat::IDENTITY) else {
                continue;
            };
            let (p0, p1) = (gj.apply(b.pivot(j)), gj.apply(b.joints[j]));
            let axis = p1 - p0;
            let q = if axis.length() > 1e-9 * scale {
                // Only the twist about the segment keeps the children's pivot in place:
                // the angle maximising <Q, r> for Q = (cos h, sin h axis).
                let ax = axis.normalize();
                let h = ax.dot(DVec3::new(r.x, r.y, r.z)).atan2(r.w);
                DQuat::from_axis_angle(ax, 2.0 * h)
            } else {
                r
            };
            g[j] = Rigid::about(q, p0).mul(&gj);
        }
        *pose = pose_from_globals(b, &g);
    });
}

/// Keeps consecutive quaternions of each bone in the same hemisphere.
pub fn hemisphere_continuity(poses: &mut [Pose]) {
    for f in 1..poses.len() {
        let (a, b) = poses.split_at_mut(f);
        let prev = &a[f - 1];
        for (q, p) in b[0].local.iter_mut().zip(&prev.local) {
            if q.dot(*p) < 0.0 {
                *q = -*q;
            }
        }
    }
}

/// Fits poses for every frame in `targets` with fixed weights (parallel over frames).
pub fn fit_poses(
    pb: &Problem,
    targets: &[&[[f32; 3]]],
    init: &[Pose],
    o: &FitOptions,
) -> Vec<Pose> {
    let priors = smoothing_priors(init);
    let mut poses: Vec<Pose> = targets
        .par_iter()
        .zip(init.par_iter())
        .zip(priors.par_iter())
        .map(|((tgt, p0), pr)| pb.fit_frame(tgt, p0, pr, o.smooth, o.sweeps, o.gn_iters))
        .collect();
    hemisphere_continuity(&mut poses);
    poses
}

/// Key step (radians) of any bone between neighbouring frames above which a frame is
/// suspected of sitting at another point of a gauge freedom than its predecessor.
const SPIN_JUMP: f64 = 1.5;

/// Re-fits, in frame order, each frame whose keys jump by more than `SPIN_JUMP` (1.5 rad)
/// from its predecessor: Levenberg-Marquardt only (the block sweeps are data-determined and would
/// land on the same point), started from the predecessor's pose, kept when its error is
/// within `tol` (relative) of the frame's own fit. Among the near-equal solutions the data
/// allows (a weak bone's turn and its children's counter-turn) this picks the one
/// continuous with the previous frame, so keys interpolate; ordinary fast motion that the
/// data does determine keeps its own fit.
pub fn continuity_pass(pb: &Problem, targets: &[&[[f32; 3]]], poses: &mut [Pose], tol: f64) {
    let sse = |p: &Pose, t: &[[f32; 3]]| Problem::sse(&pb.predict(&globals(pb.bones, p)), t);
    for f in 1..poses.len().min(targets.len()) {
        let jump = poses[f]
            .local
            .iter()
            .zip(&poses[f - 1].local)
            .map(|(a, b)| a.angle_between(*b))
            .fold(0.0, f64::max);
        if jump < SPIN_JUMP {
            continue;
        }
        let own = sse(&poses[f], targets[f]);
        let prev = poses[f - 1].clone();
        let p = pb.fit_frame(targets[f], &prev, &prev.local, 0.0, 0, CONTINUITY_ITERS);
        if sse(&p, targets[f]) <= own * (1.0 + tol) {
            poses[f] = p;
        }
    }
    hemisphere_continuity(poses);
}

/// Levenberg-Marquardt iterations of a continuity re-fit.
const CONTINUITY_ITERS: usize = 8;

/// Sums over the frames that make an element's weight normal matrix cost per pair of its
/// candidate bones, not per pair and frame. With d the rest position about the rest
/// centroid and each frame's positions y about its targets' centroid (bone a moves d to
/// R_a d + t_a), the residuals of candidates a and b give
/// `Q_ab = sum_f (R_a d + t_a - y).(R_b d + t_b - y)
///       = d.C_ab d + d.(E_ab - r_a) + d.(E_ba - r_b) + T_ab - s_a - s_b + sum_f |y|^2`
/// with per bone pair `C_ab = sum R_a^T R_b`, `E_ab = sum R_a^T t_b`, `T_ab = sum t_a.t_b`, and
/// per element `r_a = sum R_a^T y`, `s_a = sum t_a.y`.
struct FrameSums {
    bones: usize,
    centroid: DVec3,
    /// Per frame: R_a^T and t_a of every bone, and the targets' centroid.
    frames: Vec<(Vec<DMat3>, Vec<DVec3>, DVec3)>,
    /// Per bone pair (a, b), row-major: C_ab, E_ab and T_ab.
    c: Vec<DMat3>,
    e: Vec<DVec3>,
    t: Vec<f64>,
}

impl FrameSums {
    fn new(b: &Bones, rest: &[DVec3], targets: &[&[[f32; 3]]], poses: &[Pose]) -> FrameSums {
        let nb = b.len();
        let centroid = rest.iter().sum::<DVec3>() / rest.len().max(1) as f64;
        let frames: Vec<(Vec<DMat3>, Vec<DVec3>, DVec3)> = targets
            .par_iter()
            .zip(poses)
            .map(|(tgt, p)| {
                let o = tgt.iter().map(|x| v(*x)).sum::<DVec3>() / tgt.len().max(1) as f64;
                let g = globals(b, p);
                let rt = g
                    .iter()
                    .map(|x| DMat3::from_quat(x.r).transpose())
                    .collect();
                let t = g.iter().map(|x| x.apply(centroid) - o).collect();
                (rt, t, o)
            })
            .collect();
        // Rows of bone pairs in parallel, each summed over the frames in order.
        let rows: Vec<(Vec<DMat3>, Vec<DVec3>, Vec<f64>)> = (0..nb)
            .into_par_iter()
            .map(|a| {
                let (mut c, mut e, mut tt) =
                    (vec![DMat3::ZERO; nb], vec![DVec3::ZERO; nb], vec![0.0; nb]);
                for (rt, t, _) in &frames {
                    for bb in 0..nb {
                        c[bb] += rt[a] * rt[bb].transpose();
                        e[bb] += rt[a] * t[bb];
                        tt[bb] += t[a].dot(t[bb]);
                    }
                }
                (c, e, tt)
            })
            .collect();
        let mut out = FrameSums {
            bones: nb,
            centroid,
            c: Vec::with_capacity(nb * nb),
            e: Vec::with_capacity(nb * nb),
            t: Vec::with_capacity(nb * nb),
            frames,
        };
        for (c, e, tt) in rows {
            out.c.extend(c);
            out.e.extend(e);
            out.t.extend(tt);
        }
        out
    }

    /// Row-major c x c matrix `Q_ab` of element i at rest position `x` over candidates
    /// `bones`.
    fn normal_matrix(
        &self,
        i: usize,
        x: DVec3,
        bones: &[u32],
        targets: &[&[[f32; 3]]],
        sc: &mut WeightScratch,
    ) {
        let c = bones.len();
        let d = x - self.centroid;
        let WeightScratch { r, s, q, .. } = sc;
        r.clear();
        r.resize(c, DVec3::ZERO);
        s.clear();
        s.resize(c, 0.0);
        let mut yy = 0.0;
        for ((rt, t, o), tgt) in self.frames.iter().zip(targets) {
            let y = v(tgt[i]) - *o;
            yy += y.length_squared();
            for (a, &bj) in bones.iter().enumerate() {
                r[a] += rt[bj as usize] * y;
                s[a] += t[bj as usize].dot(y);
            }
        }
        q.clear();
        q.resize(c * c, 0.0);
        for a in 0..c {
            let ba = bones[a] as usize;
            for bb in a..c {
                let bbb = bones[bb] as usize;
                let (x, xt) = (ba * self.bones + bbb, bbb * self.bones + ba);
                let val = d.dot(self.c[x] * d)
                    + d.dot(self.e[x] - r[a])
                    + d.dot(self.e[xt] - r[bb])
                    + self.t[x]
                    - s[a]
                    - s[bb]
                    + yy;
                q[a * c + bb] = val;
                q[bb * c + a] = val;
            }
        }
    }
}

/// Per-thread buffers of [`fit_weights`] (an element's solve is small enough that
/// allocating its vectors showed in the profile).
#[derive(Default)]
struct WeightScratch {
    r: Vec<DVec3>,
    s: Vec<f64>,
    /// The element's normal matrix over all its candidates.
    q: Vec<f64>,
    qq: Vec<f64>,
    rhs: Vec<f64>,
    qp: QpScratch,
}

/// Element i's weight normal matrix over candidate `bones` (for tests).
#[cfg(test)]
pub(super) fn weight_normal_matrix(
    b: &Bones,
    rest: &[DVec3],
    targets: &[&[[f32; 3]]],
    poses: &[Pose],
    i: usize,
    bones: &[u32],
) -> Vec<f64> {
    let mut sc = WeightScratch::default();
    FrameSums::new(b, rest, targets, poses).normal_matrix(i, rest[i], bones, targets, &mut sc);
    sc.q
}

/// Solves the weights of every element over its candidate bones given the poses; `prev`
/// (weights of the same elements from an earlier solve) only speeds the solve up.
#[allow(clippy::too_many_arguments)]
pub fn fit_weights(
    b: &Bones,
    rest: &[DVec3],
    cand: &Candidates,
    targets: &[&[[f32; 3]]],
    poses: &[Pose],
    o: &FitOptions,
    diag: f64,
    prev: Option<&Weights>,
) -> Weights {
    let c = cand.c;
    let k = o.k.max(1);
    let lam = (o.ridge * diag).powi(2) * targets.len().max(1) as f64;
    let sums = FrameSums::new(b, rest, targets, poses);
    let mut out = Weights {
        k,
        bone: vec![0; rest.len() * k],
        w: vec![0.0; rest.len() * k],
    };
    out.bone
        .par_chunks_mut(k)
        .zip(out.w.par_chunks_mut(k))
        .enumerate()
        .for_each_init(WeightScratch::default, |sc, (i, (bo, wo))| {
            let bones = &cand.bone[i * c..(i + 1) * c];
            let prior = &cand.rbf[i * c..(i + 1) * c];
            sums.normal_matrix(i, rest[i], bones, targets, sc);
            let solve = |sc: &mut WeightScratch, idx: &[usize], start: &[usize]| -> Vec<f64> {
                let m = idx.len();
                let WeightScratch { q, qq, rhs, qp, .. } = sc;
                qq.clear();
                qq.resize(m * m, 0.0);
                rhs.clear();
                rhs.resize(m, 0.0);
                for (x, &a) in idx.iter().enumerate() {
                    for (y, &bb) in idx.iter().enumerate() {
                        qq[x * m + y] = q[a * c + bb];
                    }
                    qq[x * m + x] += lam;
                    rhs[x] = lam * prior[a];
                }
                simplex_qp(qq, rhs, m, start, qp).to_vec()
            };
            let all: Vec<usize> = (0..c).collect();
            // The candidates the earlier solve used: the optimum is usually near them.
            let start: Vec<usize> = prev
                .filter(|p| p.len() == rest.len())
                .map(|p| {
                    (0..c)
                        .filter(|&a| {
                            (0..p.k)
                                .any(|s| p.w[i * p.k + s] > 0.0 && p.bone[i * p.k + s] == bones[a])
                        })
                        .collect()
                })
                .unwrap_or_default();
            let w = solve(sc, &all, &start);
            let mut order: Vec<usize> = (0..c).filter(|&a| w[a] > 0.0).collect();
            order.sort_by(|&a, &bb| w[bb].total_cmp(&w[a]));
            let ws = if order.len() > k {
                order.truncate(k);
                solve(sc, &order, &all[..k])
            } else {
                order.iter().map(|&a| w[a]).collect()
            };
            for (s, (&a, &wa)) in order.iter().zip(&ws).enumerate() {
                bo[s] = bones[a];
                wo[s] = wa;
            }
        });
    out
}

/// Rest positions that the skinned motion reproduces best, per element, given weights and
/// poses: `argmin_x sum_t |A_t x + c_t - y_t|^2 + lam |x - x0|^2` with `A_t = sum_j w_j R_j(t)`
/// and `c_t = sum_j w_j t_j(t)`. Blending is not linear in the rest frame, so a rest shape
/// taken from one posed frame cannot be reproduced exactly by LBS from there (CesiumMan:
/// 0.19 % of the diagonal even with the true skeleton and weights); solving the rest shape
/// recovers the bind pose. The ridge toward `x0` (the sampled frame) keeps elements whose
/// blends are near-singular in place.
pub fn fit_rest(
    b: &Bones,
    x0: &[DVec3],
    w: &Weights,
    targets: &[&[[f32; 3]]],
    poses: &[Pose],
) -> Vec<DVec3> {
    let gs: Vec<Vec<Rigid>> = poses.iter().map(|p| globals(b, p)).collect();
    let mats: Vec<Vec<DMat3>> = gs
        .iter()
        .map(|g| g.iter().map(|x| DMat3::from_quat(x.r)).collect())
        .collect();
    let lam = 1e-3 * targets.len().max(1) as f64;
    (0..x0.len())
        .into_par_iter()
        .map(|i| {
            let mut m = DMat3::from_diagonal(DVec3::splat(lam));
            let mut r = x0[i] * lam;
            for ((tgt, g), rm) in targets.iter().zip(&gs).zip(&mats) {
                let mut a = DMat3::ZERO;
                let mut c = DVec3::ZERO;
                for s in 0..w.k {
                    let wv = w.w[i * w.k + s];
                    if wv > 0.0 {
                        let j = w.bone[i * w.k + s] as usize;
                        a += rm[j] * wv;
                        c += g[j].t * wv;
                    }
                }
                m += a.transpose() * a;
                r += a.transpose() * (v(tgt[i]) - c);
            }
            let x = m.inverse() * r;
            if x.is_finite() {
                x
            } else {
                x0[i]
            }
        })
        .collect()
}

/// The same weights with `k` slots per element.
fn widen(w: &Weights, k: usize) -> Weights {
    let mut out = Weights {
        k,
        bone: vec![0; w.len() * k],
        w: vec![0.0; w.len() * k],
    };
    for i in 0..w.len() {
        for s in 0..w.k.min(k) {
            out.bone[i * k + s] = w.bone[i * w.k + s];
            out.w[i * k + s] = w.w[i * w.k + s];
        }
    }
    out
}

/// The state of an alternating fit: weights, per-frame poses and the rest shape they skin.
#[derive(Clone, Debug)]
pub struct Fit {
    /// Skinning weights.
    pub w: Weights,
    /// One pose per target frame.
    pub poses: Vec<Pose>,
    /// Rest positions of the elements (the sampled rest frame, or solved).
    pub rest: Vec<DVec3>,
}

impl Fit {
    /// RMSE of this fit against the targets.
    pub fn rmse(&self, b: &Bones, targets: &[&[[f32; 3]]]) -> f64 {
        rmse(b, &self.rest, &self.w, targets, &self.poses)
    }
}

/// The full alternating fit from RBF weights, rest poses and the sampled rest shape `x0`.
pub fn fit(b: &Bones, x0: &[DVec3], targets: &[&[[f32; 3]]], o: &FitOptions, diag: f64) -> Fit {
    let cand = candidates(b, x0, o.k + o.extra_candidates);
    // Start from hard assignments (the largest RBF): the first pose fit is then a set of
    // clean rigid problems; the weight solves soften the boundaries afterwards.
    let mut w = rbf_weights(&cand, if o.hard_init { 1 } else { o.k });
    if w.k != o.k {
        w = widen(&w, o.k);
    }
    let start = Fit {
        w,
        poses: vec![Pose::identity(b.len()); targets.len()],
        rest: x0.to_vec(),
    };
    alternate(b, x0, targets, o, diag, start, o.iters, &cand)
}

/// Continues an alternating fit (for example after the skeleton's pivots moved or bones
/// merged): `iters` rounds of poses, weights and (when enabled) the rest shape, then final
/// poses. `x0` is the sampled rest frame the rest shape is anchored to.
pub fn fit_warm(
    b: &Bones,
    x0: &[DVec3],
    targets: &[&[[f32; 3]]],
    o: &FitOptions,
    diag: f64,
    st: Fit,
    iters: usize,
) -> Fit {
    let cand = candidates(b, x0, o.k + o.extra_candidates);
    alternate(b, x0, targets, o, diag, st, iters, &cand)
}

/// The alternation of [`fit_warm`] over precomputed candidate bones.
#[allow(clippy::too_many_arguments)]
fn alternate(
    b: &Bones,
    x0: &[DVec3],
    targets: &[&[[f32; 3]]],
    o: &FitOptions,
    diag: f64,
    mut st: Fit,
    iters: usize,
    cand: &Candidates,
) -> Fit {
    if st.w.k != o.k {
        st.w = widen(&st.w, o.k);
    }
    for _ in 0..iters.max(1) {
        let pb = Problem::new(b, &st.rest, &st.w);
        st.poses = fit_poses(&pb, targets, &st.poses, o);
        st.w = fit_weights(b, &st.rest, cand, targets, &st.poses, o, diag, Some(&st.w));
        if o.solve_rest {
            st.rest = fit_rest(b, x0, &st.w, targets, &st.poses);
        }
    }
    let pb = Problem::new(b, &st.rest, &st.w);
    st.poses = fit_poses(&pb, targets, &st.poses, o);
    st
}

/// Root-mean-square distance between skinned elements and targets over the frames.
pub fn rmse(
    b: &Bones,
    rest: &[DVec3],
    w: &Weights,
    targets: &[&[[f32; 3]]],
    poses: &[Pose],
) -> f64 {
    let n = rest.len();
    if n == 0 || targets.is_empty() {
        return 0.0;
    }
    let sum: f64 = targets
        .par_iter()
        .zip(poses.par_iter())
        .map(|(tgt, p)| {
            let m = affines(&globals(b, p));
            (0..n)
                .map(|i| (w.skin(i, rest[i], &m) - v(tgt[i])).length_squared())
                .sum::<f64>()
        })
        .collect::<Vec<f64>>()
        .iter()
        .sum(); // summed in frame order: the same bits whatever the thread count
    (sum / (n * targets.len()) as f64).sqrt()
}

/// Per-element squared error summed over frames (for per-bone diagnostics).
pub fn element_errors(
    b: &Bones,
    rest: &[DVec3],
    w: &Weights,
    targets: &[&[[f32; 3]]],
    poses: &[Pose],
) -> Vec<f64> {
    let gs: Vec<Vec<Rigid>> = poses.iter().map(|p| globals(b, p)).collect();
    (0..rest.len())
        .into_par_iter()
        .map(|i| {
            targets
                .iter()
                .zip(&gs)
                .map(|(t, g)| (w.skin(i, rest[i], g) - v(t[i])).length_squared())
                .sum()
        })
        .collect()
}

/// Interpolates a pose at time `t` between two fitted poses at `t0 < t1` (slerp, lerp).
pub fn interpolate(a: &Pose, b: &Pose, t0: f64, t1: f64, t: f64) -> Pose {
    let s = if t1 > t0 {
        ((t - t0) / (t1 - t0)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    Pose {
        local: a
            .local
            .iter()
            .zip(&b.local)
            .map(|(x, y)| x.slerp(*y, s).normalize())
            .collect(),
        tau: a.tau.lerp(b.tau, s),
        slide: a
            .slide
            .iter()
            .zip(&b.slide)
            .map(|(x, y)| x.lerp(*y, s))
            .collect(),
    }
}

/// Mean relative rotation (radians) below which two bones do not locate their joint.
const MIN_JOINT_ANGLE: f64 = 0.035;

/// Moves each pivot joint to the point that the bones meeting there agree on best over the
/// motion (Le & Deng 2014 style): per frame, rigid fits F of each bone's dominant elements;
/// joint p goes to argmin_x sum_t sum_(a, b) |F_a x - F_b x|^2 over the bones meeting at p
/// (bone p and its children), moving only along the directions the motion determines and
/// at most half the shortest bone near it, so hinges (whose axis leaves a line of solutions)
/// and nearly rigid neighbours keep the medial estimate.
pub fn refine_joints(b: &Bones, rest: &[DVec3], w: &Weights, targets: &[&[[f32; 3]]]) -> Bones {
    let nb = b.len();
    let own = own_elements(b, w);
    let flat: Vec<Vec<Option<Rigid>>> = targets
        .par_iter()
        .map(|tgt| {
            (0..nb)
                .map(|j| {
                    (own[j].len() >= 4).then(|| {
                        let src: Vec<DVec3> = own[j].iter().map(|&i| rest[i as usize]).collect();
                        let dst: Vec<DVec3> = own[j].iter().map(|&i| v(tgt[i as usize])).collect();
                        fit_rigid(&src, &dst, &vec![1.0; src.len()], DQuat::IDENTITY, 1e-9)
                    })
                })
                .collect()
        })
        .collect();
    let mut out = b.clone();
    let children = b.children();
    for p in 0..nb {
        // A sliding child meets its parent at no fixed point.
        let mut meet: Vec<usize> = children[p]
            .iter()
            .copied()
            .filter(|&c| !b.slides(c))
            .collect();
        if meet.is_empty() {
            continue;
        }
        meet.insert(0, p);
        let mut ata = DMat3::ZERO;
        let mut atb = DVec3::ZERO;
        let mut pairs = 0usize;
        for fr in &flat {
            let valid: Vec<Rigid> = meet.iter().filter_map(|&j| fr[j]).collect();
            for x in 0..valid.len() {
                for y in x + 1..valid.len() {
                    pairs += 1;
                    let a = DMat3::from_quat(valid[x].r) - DMat3::from_quat(valid[y].r);
                    let d = valid[x].t - valid[y].t;
                    ata += a.transpose() * a;
                    atb -= a.transpose() * d;
                }
            }
        }
        // Each pair-frame adds |R_a - R_b|_F^2 ~ 2 theta^2 to the trace: below a mean
        // relative rotation of about 2 degrees the bones meeting here do not locate a joint.
        let tr = ata.x_axis.x + ata.y_axis.y + ata.z_axis.z;
        if !(tr > 2.0 * MIN_JOINT_ANGLE.powi(2) * pairs.max(1) as f64) {
            continue;
        }
        // Step from the current joint along the directions the motion determines only (a
        // hinge leaves its axis free, a nearly planar swing a third direction): a truncated
        // pseudo-inverse, so ill-determined directions keep the medial estimate.
        let (vals, vecs) = sym_eigen3(ata);
        let r = atb - ata * b.joints[p];
        let mut step = DVec3::ZERO;
        for (l, e) in vals.iter().zip(vecs) {
            if *l > 0.1 * vals[0] {
                step += e * (e.dot(r) / l);
            }
        }
        // A joint stays within half the shortest bone near it (bone p, its children's and
        // its grandchildren's bones) of where the skeleton put it: noisy fits of small parts
        // must not fling it out of the body, and a short bone just below marks a small part.
        let reach = meet
            .iter()
            .flat_map(|&j| {
                let (a, c) = b.segment(j);
                let below = children[j]
                    .iter()
                    .map(move |&k| (b.joints[k] - b.joints[j]).length());
                std::iter::once((c - a).length()).chain(below)
            })
            .filter(|l| *l > 0.0)
            .fold(f64::INFINITY, f64::min)
            * 0.5;
        let len = step.length();
        if reach.is_finite() && len > reach {
            step *= reach / len;
        }
        let x = b.joints[p] + step;
        if x.is_finite() {
            out.joints[p] = x;
        }
    }
    out
}

/// Elements per bone by dominant weight.
fn own_elements(b: &Bones, w: &Weights) -> Vec<Vec<u32>> {
    let mut own = vec![Vec::new(); b.len()];
    for i in 0..w.len() {
        own[w.dominant(i)].push(i as u32);
    }
    own
}
