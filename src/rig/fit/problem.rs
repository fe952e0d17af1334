//! The per-frame pose solver: rest moments per pair of influence bones, closed-form block
//! steps per bone, and Levenberg-Marquardt on all of a frame's rotations together.

use super::{affines, globals, pose_from_globals, Bones, Pose, Weights};
use crate::rig::math::{outer, rotation_from_covariance, solve_spd, v, Rigid};
use glam::{DMat3, DQuat, DVec3};
use rayon::prelude::*;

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
    pub(in crate::rig) fn block(
        &self,
        target: &[[f32; 3]],
        g: &[Rigid],
        j: usize,
        q0: DQuat,
    ) -> Rigid {
        let (rot, at) = self.placed(g);
        let c = g[j].apply(self.bones.pivot(j));
        self.block_step(&self.frame_moments(target), &rot, &at, j, c, q0, 1e-4)
    }

    /// The squared error of [`Self::fit_frame`]'s objective from the moments (for tests).
    #[cfg(test)]
    pub(in crate::rig) fn moment_sse(&self, target: &[[f32; 3]], g: &[Rigid]) -> f64 {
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
    /// `poses`, bone a's weights moved to bone `map[a]` (as [`crate::rig::merge::remap_weights`]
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
    pub(super) fn sse(pred: &[DVec3], target: &[[f32; 3]]) -> f64 {
        pred.iter()
            .zip(target)
            .map(|(p, t)| (*p - v(*t)).length_squared())
            .sum()
    }

    /// Predictions of every element under world transforms g.
    pub(super) fn predict(&self, g: &[Rigid]) -> Vec<DVec3> {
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
