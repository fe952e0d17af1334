//! The weight solve: candidate bones per element with their RBF prior, and the
//! least-squares weights over them given the poses (w >= 0, sum w = 1, top-k).

use super::{globals, Bones, FitOptions, Pose, Weights};
use crate::rig::math::{segment_distance, simplex_qp, v, QpScratch};
use glam::{DMat3, DVec3};
use rayon::prelude::*;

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
pub(in crate::rig) fn weight_normal_matrix(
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
