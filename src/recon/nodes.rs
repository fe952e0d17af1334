//! Control nodes: positions p_k, log-radius rho_k and weight logit omega_k; each Gaussian
//! follows its K nearest nodes with normalised RBF weights
//! `w_ik ∝ exp(-|x_i - p_k|^2 / (2 r_k^2)) sigmoid(omega_k)`, warped by
//! `x' = sum_k w_ik [R_k (x_i - p_k) + p_k + T_k]`. Also ARAP between two times and
//! farthest-point sampling. Gaussians are isotropic, so the warp moves only their centres.

use rayon::prelude::*;

/// Nodes per Gaussian.
pub const K: usize = 3;

/// 3x3 matrix, rows.
pub type Mat3 = [[f32; 3]; 3];

/// The learnable node parameters.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Nodes {
    /// Canonical positions.
    pub positions: Vec<[f32; 3]>,
    /// Log radius per node.
    pub rho: Vec<f32>,
    /// Weight logit per node.
    pub omega: Vec<f32>,
}

impl Nodes {
    /// Nodes at `positions` with radius `radius` and weight sigmoid(0) = 0.5.
    pub fn new(positions: Vec<[f32; 3]>, radius: f32) -> Self {
        let n = positions.len();
        Nodes {
            positions,
            rho: vec![radius.max(1e-6).ln(); n],
            omega: vec![0.0; n],
        }
    }
    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.positions.len()
    }
    /// True without nodes.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
}

/// Per-node motion at one time: translation T_k and rotation R_k.
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    /// Translations.
    pub translation: Vec<[f32; 3]>,
    /// Rotations (rows).
    pub rotation: Vec<Mat3>,
}

/// Which nodes drive each Gaussian: `k` node indices per Gaussian.
#[derive(Clone, Debug, PartialEq)]
pub struct Binding {
    /// Nodes per Gaussian (min(K, nodes)).
    pub k: usize,
    /// idx[i * k + s]: slot s of Gaussian i.
    pub idx: Vec<u32>,
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn mul(m: &Mat3, v: [f32; 3]) -> [f32; 3] {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}
fn mul_t(m: &Mat3, v: [f32; 3]) -> [f32; 3] {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}
fn dist2(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = sub(a, b);
    dot(d, d)
}

/// The `k` nearest of `targets` for every point (brute force, parallel), nearest first.
pub fn knn(points: &[[f32; 3]], targets: &[[f32; 3]], k: usize) -> Binding {
    let k = k.min(targets.len());
    let idx = points
        .par_iter()
        .flat_map_iter(|p| {
            let mut best: Vec<(f32, u32)> = Vec::with_capacity(k + 1);
            for (j, t) in targets.iter().enumerate() {
                let d = dist2(*p, *t);
                if best.len() < k || d < best[best.len() - 1].0 {
                    let at = best.partition_point(|b| b.0 <= d);
                    best.insert(at, (d, j as u32));
                    best.truncate(k);
                }
            }
            best.into_iter().map(|b| b.1)
        })
        .collect();
    Binding { k, idx }
}

/// RBF weights of each Gaussian's slots (softmax of log-weights, so far nodes never give 0/0).
pub fn weights(x: &[[f32; 3]], nodes: &Nodes, bind: &Binding) -> Vec<f32> {
    let k = bind.k;
    let mut w = vec![0.0; x.len() * k];
    w.par_chunks_mut(k.max(1))
        .zip(x.par_iter())
        .enumerate()
        .for_each(|(i, (wi, xi))| {
            let mut l = [0.0f32; K];
            let mut mx = f32::NEG_INFINITY;
            for s in 0..k {
                let n = bind.idx[i * k + s] as usize;
                let r2 = (2.0 * nodes.rho[n]).exp();
                let ls = -nodes.omega[n].clamp(-30.0, 30.0);
                l[s] = -dist2(*xi, nodes.positions[n]) / (2.0 * r2) - (1.0 + ls.exp()).ln();
                mx = mx.max(l[s]);
            }
            let mut sum = 0.0;
            for s in 0..k {
                wi[s] = (l[s] - mx).exp();
                sum += wi[s];
            }
            for v in wi.iter_mut() {
                *v /= sum;
            }
        });
    w
}

/// Deformed Gaussian centres; `w` from [`weights`].
pub fn warp(
    x: &[[f32; 3]],
    nodes: &Nodes,
    bind: &Binding,
    w: &[f32],
    motion: &Motion,
) -> Vec<[f32; 3]> {
    let k = bind.k;
    x.par_iter()
        .enumerate()
        .map(|(i, xi)| {
            let mut out = [0.0f32; 3];
            for s in 0..k {
                let n = bind.idx[i * k + s] as usize;
                let y = node_map(*xi, nodes.positions[n], motion, n);
                for a in 0..3 {
                    out[a] += w[i * k + s] * y[a];
                }
            }
            out
        })
        .collect()
}

fn node_map(x: [f32; 3], p: [f32; 3], m: &Motion, n: usize) -> [f32; 3] {
    let r = mul(&m.rotation[n], sub(x, p));
    let t = m.translation[n];
    [r[0] + p[0] + t[0], r[1] + p[1] + t[1], r[2] + p[2] + t[2]]
}

/// Gradients of the warp.
#[derive(Clone, Debug, PartialEq)]
pub struct WarpGrads {
    /// d/d canonical Gaussian centres.
    pub x: Vec<[f32; 3]>,
    /// d/d node positions.
    pub p: Vec<[f32; 3]>,
    /// d/d log radii.
    pub rho: Vec<f32>,
    /// d/d weight logits.
    pub omega: Vec<f32>,
    /// d/d translations.
    pub t: Vec<[f32; 3]>,
    /// d/d rotation matrices (rows).
    pub r: Vec<Mat3>,
}

impl WarpGrads {
    fn zeros(gaussians: usize, nodes: usize) -> Self {
        WarpGrads {
            x: vec![[0.0; 3]; gaussians],
            p: vec![[0.0; 3]; nodes],
            rho: vec![0.0; nodes],
            omega: vec![0.0; nodes],
            t: vec![[0.0; 3]; nodes],
            r: vec![[[0.0; 3]; 3]; nodes],
        }
    }
    fn add_nodes(mut self, o: &WarpGrads) -> Self {
        for n in 0..self.p.len() {
            for a in 0..3 {
                self.p[n][a] += o.p[n][a];
                self.t[n][a] += o.t[n][a];
                for b in 0..3 {
                    self.r[n][a][b] += o.r[n][a][b];
                }
            }
            self.rho[n] += o.rho[n];
            self.omega[n] += o.omega[n];
        }
        self
    }
}

/// Backward of [`warp`] given `g` = dL/d(deformed centres).
pub fn warp_backward(
    x: &[[f32; 3]],
    nodes: &Nodes,
    bind: &Binding,
    w: &[f32],
    motion: &Motion,
    g: &[[f32; 3]],
) -> WarpGrads {
    let k = bind.k;
    let m = nodes.len();
    const CHUNK: usize = 2048;
    let mut gx = vec![[0.0f32; 3]; x.len()];
    let node_grads = gx
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(c, gxc)| {
            let mut acc = WarpGrads::zeros(0, m);
            for (o, gxi) in gxc.iter_mut().enumerate() {
                let i = c * CHUNK + o;
                let xi = x[i];
                let gi = g[i];
                let mut y = [[0.0f32; 3]; K];
                let mut gy = [0.0f32; K];
                let mut mean = 0.0;
                for s in 0..k {
                    let n = bind.idx[i * k + s] as usize;
                    y[s] = node_map(xi, nodes.positions[n], motion, n);
                    gy[s] = dot(gi, y[s]);
                    mean += w[i * k + s] * gy[s];
                }
                for s in 0..k {
                    let n = bind.idx[i * k + s] as usize;
                    let ws = w[i * k + s];
                    let p = nodes.positions[n];
                    let d = sub(xi, p);
                    let rt = &motion.rotation[n];
                    // Through y_k: dy/dx = R, dy/dp = I - R, dy/dT = I, dy/dR = g (x - p)^T.
                    let rg = mul_t(rt, gi);
                    for a in 0..3 {
                        gxi[a] += ws * rg[a];
                        acc.p[n][a] += ws * (gi[a] - rg[a]);
                        acc.t[n][a] += ws * gi[a];
                        for b in 0..3 {
                            acc.r[n][a][b] += ws * gi[a] * d[b];
                        }
                    }
                    // Through the softmax weights: dL/dl_k = w_k (g.y_k - sum_j w_j g.y_j).
                    let gl = ws * (gy[s] - mean);
                    let inv_r2 = (-2.0 * nodes.rho[n]).exp();
                    for a in 0..3 {
                        gxi[a] -= gl * d[a] * inv_r2;
                        acc.p[n][a] += gl * d[a] * inv_r2;
                    }
                    acc.rho[n] += gl * dot(d, d) * inv_r2;
                    let sig = 1.0 / (1.0 + (-nodes.omega[n]).exp());
                    acc.omega[n] += gl * (1.0 - sig);
                }
            }
            acc
        })
        .reduce(|| WarpGrads::zeros(0, m), |a, b| a.add_nodes(&b));
    WarpGrads {
        x: gx,
        ..node_grads
    }
}

/// Rotation matrix (rows) of the normalised quaternion (w, x, y, z); identity for a zero one.
pub fn quat_to_mat(q: [f32; 4]) -> Mat3 {
    let n = (q.iter().map(|v| v * v).sum::<f32>()).sqrt();
    if !(n > 1e-12) {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let [w, x, y, z] = q.map(|v| v / n);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// Gradient with respect to the raw (unnormalised) quaternion of L(quat_to_mat(q)), given dL/dR.
pub fn quat_to_mat_backward(q: [f32; 4], dr: &Mat3) -> [f32; 4] {
    let n = (q.iter().map(|v| v * v).sum::<f32>()).sqrt();
    if !(n > 1e-12) {
        return [0.0; 4];
    }
    let u = q.map(|v| v / n);
    let [w, x, y, z] = u;
    let g = dr;
    // dR/du for each component of the unit quaternion, contracted with g.
    let gw =
        2.0 * (-z * g[0][1] + y * g[0][2] + z * g[1][0] - x * g[1][2] - y * g[2][0] + x * g[2][1]);
    let gx = 2.0
        * (y * g[0][1] + z * g[0][2] + y * g[1][0] - 2.0 * x * g[1][1] - w * g[1][2]
            + z * g[2][0]
            + w * g[2][1]
            - 2.0 * x * g[2][2]);
    let gy = 2.0
        * (-2.0 * y * g[0][0] + x * g[0][1] + w * g[0][2] + x * g[1][0] + z * g[1][2]
            - w * g[2][0]
            + z * g[2][1]
            - 2.0 * y * g[2][2]);
    let gz = 2.0
        * (-2.0 * z * g[0][0] - w * g[0][1] + x * g[0][2] + w * g[1][0] - 2.0 * z * g[1][1]
            + y * g[1][2]
            + x * g[2][0]
            + y * g[2][1]);
    let gu = [gw, gx, gy, gz];
    // Through the normalisation: (I - u u^T) / n.
    let d: f32 = (0..4).map(|a| gu[a] * u[a]).sum();
    [0, 1, 2, 3].map(|a| (gu[a] - d * u[a]) / n)
}

/// Rotation (rows, f64) that best maps the rows of `a` onto those of `b` in least squares:
/// the rigging stage's Horn solver (always a proper rotation, the Kabsch optimum).
pub fn best_rotation(a: &[[f64; 3]], b: &[[f64; 3]]) -> [[f64; 3]; 3] {
    use crate::rig::math::{outer, rotation_from_covariance};
    use glam::{DMat3, DQuat, DVec3};
    let h = a.iter().zip(b).fold(DMat3::ZERO, |h, (p, q)| {
        h + outer(DVec3::from(*p), DVec3::from(*q))
    });
    let m = DMat3::from_quat(rotation_from_covariance(h, DQuat::IDENTITY, 0.0));
    [0, 1, 2].map(|r| m.row(r).to_array())
}

/// Neighbour lists for ARAP: the `k` nearest other nodes of each node.
pub fn node_neighbours(positions: &[[f32; 3]], k: usize) -> Vec<Vec<u32>> {
    let b = knn(positions, positions, k + 1);
    (0..positions.len())
        .map(|i| {
            b.idx[i * b.k..(i + 1) * b.k]
                .iter()
                .copied()
                .filter(|&j| j as usize != i)
                .take(k)
                .collect()
        })
        .collect()
}

/// ARAP between the deformed nodes at two times: for each node the rotation R_k that best
/// maps its edges at time a onto those at time b (held fixed), then the mean of
/// |e_b - R_k e_a|^2. Returns the loss and its gradients with respect to both position sets.
pub fn arap(
    pa: &[[f32; 3]],
    pb: &[[f32; 3]],
    neighbours: &[Vec<u32>],
) -> (f32, Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let m = pa.len();
    let mut ga = vec![[0.0f32; 3]; m];
    let mut gb = vec![[0.0f32; 3]; m];
    let edges: usize = neighbours.iter().map(|n| n.len()).sum();
    if edges == 0 {
        return (0.0, ga, gb);
    }
    let scale = 1.0 / edges as f64;
    let edge = |p: &[[f32; 3]], i: usize, j: usize| -> [f64; 3] {
        [0, 1, 2].map(|a| p[i][a] as f64 - p[j][a] as f64)
    };
    let mut loss = 0.0f64;
    for (i, nb) in neighbours.iter().enumerate() {
        let ea: Vec<[f64; 3]> = nb.iter().map(|&j| edge(pa, i, j as usize)).collect();
        let eb: Vec<[f64; 3]> = nb.iter().map(|&j| edge(pb, i, j as usize)).collect();
        let r = best_rotation(&ea, &eb);
        for (s, &j) in nb.iter().enumerate() {
            let j = j as usize;
            let re =
                [0, 1, 2].map(|a| r[a][0] * ea[s][0] + r[a][1] * ea[s][1] + r[a][2] * ea[s][2]);
            let d = [0, 1, 2].map(|a| eb[s][a] - re[a]);
            loss += scale * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            // dL/d e_b = 2 d; dL/d e_a = -2 R^T d; e = p_i - p_j.
            let rtd = [0, 1, 2].map(|a| r[0][a] * d[0] + r[1][a] * d[1] + r[2][a] * d[2]);
            for a in 0..3 {
                let db = (2.0 * scale * d[a]) as f32;
                let da = (-2.0 * scale * rtd[a]) as f32;
                gb[i][a] += db;
                gb[j][a] -= db;
                ga[i][a] += da;
                ga[j][a] -= da;
            }
        }
    }
    (loss as f32, ga, gb)
}

/// Farthest-point sampling of `count` rows of `features` (`dim` values per row), starting
/// from the row farthest from the mean; returns row indices (all rows when count >= rows).
pub fn farthest_point_sampling(features: &[f32], dim: usize, count: usize) -> Vec<usize> {
    let n = features.len().checked_div(dim).unwrap_or(0);
    if count >= n {
        return (0..n).collect();
    }
    if count == 0 {
        return Vec::new();
    }
    let row = |i: usize| &features[i * dim..(i + 1) * dim];
    let d2 =
        |a: &[f32], b: &[f32]| -> f32 { a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum() };
    let mut mean = vec![0.0f32; dim];
    for i in 0..n {
        for (m, v) in mean.iter_mut().zip(row(i)) {
            *m += v / n as f32;
        }
    }
    let first = (0..n)
        .max_by(|&a, &b| d2(row(a), &mean).total_cmp(&d2(row(b), &mean)))
        .unwrap_or(0);
    let mut chosen = vec![first];
    let mut near: Vec<f32> = (0..n)
        .into_par_iter()
        .map(|i| d2(row(i), row(first)))
        .collect();
    while chosen.len() < count {
        let next = (0..n)
            .max_by(|&a, &b| near[a].total_cmp(&near[b]))
            .unwrap_or(0);
        chosen.push(next);
        let c = row(next).to_vec();
        near.par_iter_mut().enumerate().for_each(|(i, v)| {
            *v = v.min(d2(row(i), &c));
        });
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recon::rng::Rng;

    fn setup() -> (Vec<[f32; 3]>, Nodes, Motion, Vec<[f32; 3]>) {
        let mut rng = Rng::new(4);
        let mut r3 = || [rng.normal(), rng.normal(), rng.normal()];
        let x: Vec<[f32; 3]> = (0..7).map(|_| r3()).collect();
        let mut nodes = Nodes::new((0..5).map(|_| r3()).collect(), 0.8);
        for (k, (r, o)) in nodes.rho.iter_mut().zip(&mut nodes.omega).enumerate() {
            *r += 0.1 * k as f32;
            *o = 0.3 * k as f32 - 0.5;
        }
        let translation = (0..5).map(|_| r3()).collect();
        let rotation = (0..5)
            .map(|_| {
                let q = r3();
                quat_to_mat([1.0, q[0] * 0.3, q[1] * 0.3, q[2] * 0.3])
            })
            .collect();
        let g = (0..7).map(|_| r3()).collect();
        (
            x,
            nodes,
            Motion {
                translation,
                rotation,
            },
            g,
        )
    }

    fn loss(x: &[[f32; 3]], nodes: &Nodes, m: &Motion, g: &[[f32; 3]], bind: &Binding) -> f64 {
        let w = weights(x, nodes, bind);
        warp(x, nodes, bind, &w, m)
            .iter()
            .zip(g)
            .map(|(a, b)| (0..3).map(|i| a[i] as f64 * b[i] as f64).sum::<f64>())
            .sum()
    }

    #[test]
    fn weights_are_normalised_and_favour_near_nodes() {
        let nodes = Nodes::new(vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 0.0, 0.0]], 0.5);
        let x = vec![[0.1, 0.0, 0.0], [100.0, 0.0, 0.0]];
        let b = knn(&x, &nodes.positions, 3);
        assert_eq!(&b.idx[..3], &[0, 1, 2]);
        let w = weights(&x, &nodes, &b);
        assert!((w[0] + w[1] + w[2] - 1.0).abs() < 1e-6);
        assert!(w[0] > w[1] && w[1] > w[2]);
        // Far away every exp underflows; the softmax still gives finite weights.
        assert!(w[3..].iter().all(|v| v.is_finite()));
        assert!((w[3] + w[4] + w[5] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn identity_motion_leaves_points_in_place() {
        let (x, nodes, _, _) = setup();
        let b = knn(&x, &nodes.positions, K);
        let w = weights(&x, &nodes, &b);
        let id = Motion {
            translation: vec![[0.0; 3]; 5],
            rotation: vec![quat_to_mat([1.0, 0.0, 0.0, 0.0]); 5],
        };
        for (a, b) in warp(&x, &nodes, &b, &w, &id).iter().zip(&x) {
            assert!(dist2(*a, *b) < 1e-10);
        }
    }

    #[test]
    fn warp_backward_matches_finite_differences() {
        let (x, nodes, motion, g) = setup();
        let bind = knn(&x, &nodes.positions, K);
        let w = weights(&x, &nodes, &bind);
        let gr = warp_backward(&x, &nodes, &bind, &w, &motion, &g);
        let eps = 1e-3f32;
        let check = |fd: f64, an: f32, what: &str| {
            assert!(
                (fd - an as f64).abs() < 2e-2 * (1.0 + fd.abs()),
                "{what}: fd {fd} vs {an}"
            );
        };
        let fd = |f: &dyn Fn(f32) -> f64| (f(eps) - f(-eps)) / (2.0 * eps as f64);
        for i in 0..x.len() {
            for a in 0..3 {
                let v = fd(&|e| {
                    let mut y = x.clone();
                    y[i][a] += e;
                    loss(&y, &nodes, &motion, &g, &bind)
                });
                check(v, gr.x[i][a], "x");
            }
        }
        for n in 0..nodes.len() {
            for a in 0..3 {
                let v = fd(&|e| {
                    let mut nd = nodes.clone();
                    nd.positions[n][a] += e;
                    loss(&x, &nd, &motion, &g, &bind)
                });
                check(v, gr.p[n][a], "p");
                let v = fd(&|e| {
                    let mut m = motion.clone();
                    m.translation[n][a] += e;
                    loss(&x, &nodes, &m, &g, &bind)
                });
                check(v, gr.t[n][a], "T");
                for b in 0..3 {
                    let v = fd(&|e| {
                        let mut m = motion.clone();
                        m.rotation[n][a][b] += e;
                        loss(&x, &nodes, &m, &g, &bind)
                    });
                    check(v, gr.r[n][a][b], "R");
                }
            }
            let v = fd(&|e| {
                let mut nd = nodes.clone();
                nd.rho[n] += e;
                loss(&x, &nd, &motion, &g, &bind)
            });
            check(v, gr.rho[n], "rho");
            let v = fd(&|e| {
                let mut nd = nodes.clone();
                nd.omega[n] += e;
                loss(&x, &nd, &motion, &g, &bind)
            });
            check(v, gr.omega[n], "omega");
        }
        assert!(
            gr.rho.iter().any(|v| v.abs() > 1e-4),
            "test does not exercise the weights"
        );
    }

    #[test]
    fn quaternion_backward_matches_finite_differences() {
        let q = [0.9f32, 0.2, -0.4, 0.3];
        let dr = [[0.3f32, -1.0, 0.5], [0.7, 0.2, -0.6], [-0.1, 0.4, 0.9]];
        let f = |q: [f32; 4]| -> f64 {
            let r = quat_to_mat(q);
            (0..3)
                .flat_map(|a| (0..3).map(move |b| (a, b)))
                .map(|(a, b)| r[a][b] as f64 * dr[a][b] as f64)
                .sum()
        };
        let g = quat_to_mat_backward(q, &dr);
        for a in 0..4 {
            let mut p = q;
            let mut m = q;
            p[a] += 1e-3;
            m[a] -= 1e-3;
            let fd = (f(p) - f(m)) / 2e-3;
            assert!(
                (fd - g[a] as f64).abs() < 1e-2,
                "component {a}: {fd} vs {}",
                g[a]
            );
        }
        assert_eq!(quat_to_mat_backward([0.0; 4], &dr), [0.0; 4]);
    }

    #[test]
    fn best_rotation_recovers_a_known_rotation() {
        let r = quat_to_mat([0.8, 0.3, -0.5, 0.1]);
        let mut rng = Rng::new(7);
        let a: Vec<[f64; 3]> = (0..10)
            .map(|_| {
                [
                    rng.normal() as f64,
                    rng.normal() as f64,
                    rng.normal() as f64,
                ]
            })
            .collect();
        let b: Vec<[f64; 3]> = a
            .iter()
            .map(|p| [0, 1, 2].map(|i| (0..3).map(|j| r[i][j] as f64 * p[j]).sum()))
            .collect();
        let got = best_rotation(&a, &b);
        for i in 0..3 {
            for j in 0..3 {
                assert!(
                    (got[i][j] - r[i][j] as f64).abs() < 1e-5,
                    "{got:?} vs {r:?}"
                );
            }
        }
        // Planar (rank-2) edges still give a proper rotation.
        let flat: Vec<[f64; 3]> = vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]];
        let g = best_rotation(&flat, &flat);
        for i in 0..3 {
            assert!((g[i][i] - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn arap_is_zero_for_rigid_motion_and_its_gradient_matches() {
        let mut rng = Rng::new(8);
        let pa: Vec<[f32; 3]> = (0..12)
            .map(|_| [rng.normal(), rng.normal(), rng.normal()])
            .collect();
        let r = quat_to_mat([0.7, 0.1, 0.6, -0.2]);
        let rigid: Vec<[f32; 3]> = pa
            .iter()
            .map(|p| {
                let q = mul(&r, *p);
                [q[0] + 1.0, q[1] - 2.0, q[2] + 0.5]
            })
            .collect();
        let nb = node_neighbours(&pa, 4);
        assert!(nb.iter().all(|n| n.len() == 4 && !n.is_empty()));
        let (l, _, _) = arap(&pa, &rigid, &nb);
        assert!(l < 1e-8, "rigid motion has ARAP {l}");
        let pb: Vec<[f32; 3]> = rigid
            .iter()
            .map(|p| [p[0] * 1.3, p[1], p[2] + 0.2 * p[0]])
            .collect();
        let (l, ga, gb) = arap(&pa, &pb, &nb);
        assert!(l > 1e-3);
        // Gradient with the per-node rotations held fixed equals the total derivative at the
        // optimum (envelope theorem), so plain finite differences apply.
        let eps = 1e-3;
        for i in [0usize, 5, 11] {
            for a in 0..3 {
                let mut p = pb.clone();
                let mut m = pb.clone();
                p[i][a] += eps;
                m[i][a] -= eps;
                let fd = (arap(&pa, &p, &nb).0 as f64 - arap(&pa, &m, &nb).0 as f64)
                    / (2.0 * eps as f64);
                assert!(
                    (fd - gb[i][a] as f64).abs() < 1e-2 * (1.0 + fd.abs()),
                    "b {fd} vs {}",
                    gb[i][a]
                );
                let mut p = pa.clone();
                let mut m = pa.clone();
                p[i][a] += eps;
                m[i][a] -= eps;
                let fd = (arap(&p, &pb, &nb).0 as f64 - arap(&m, &pb, &nb).0 as f64)
                    / (2.0 * eps as f64);
                assert!(
                    (fd - ga[i][a] as f64).abs() < 1e-2 * (1.0 + fd.abs()),
                    "a {fd} vs {}",
                    ga[i][a]
                );
            }
        }
        assert_eq!(arap(&pa, &pb, &vec![Vec::new(); 12]).0, 0.0);
    }

    #[test]
    fn fps_spreads_out_and_handles_edge_cases() {
        // Two tight clusters of 50 and one outlier: 3 samples must hit all three.
        let mut f = Vec::new();
        for i in 0..50 {
            f.extend([0.0, i as f32 * 1e-3]);
            f.extend([10.0, i as f32 * 1e-3]);
        }
        f.extend([5.0, 20.0]);
        let s = farthest_point_sampling(&f, 2, 3);
        let xs: Vec<f32> = s.iter().map(|&i| f[2 * i]).collect();
        assert!(
            xs.contains(&0.0) && xs.contains(&10.0) && xs.contains(&5.0),
            "{xs:?}"
        );
        assert_eq!(farthest_point_sampling(&f, 2, 500).len(), 101);
        assert!(farthest_point_sampling(&f, 2, 0).is_empty());
        assert!(farthest_point_sampling(&[], 0, 3).is_empty());
    }
}
