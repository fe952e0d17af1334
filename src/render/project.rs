//! Per-Gaussian projection (EWA splatting) and its exact backward pass.

use super::real::Real;
use super::sh;
use super::{LogScales, Params, ALPHA_MIN, DILATION, NEAR};
use crate::scene::Camera;
use rayon::prelude::*;

/// A camera in the form the kernels use: world-to-camera rows with the camera
/// looking down +Z and image y pointing down (so `v = cy + fy * y / z`).
#[derive(Clone, Debug)]
pub(crate) struct View<R> {
    pub w: [[R; 3]; 3],
    pub t: [R; 3],
    pub campos: [R; 3],
    pub fx: R,
    pub fy: R,
    pub cx: R,
    pub cy: R,
    pub width: u32,
    pub height: u32,
    /// Limits of |x/z| and |y/z| in the Jacobian (1.3 half-fields of view), which
    /// keeps off-screen Gaussians from producing huge footprints.
    pub lim: [R; 2],
}

impl<R: Real> View<R> {
    /// Converts the D-NeRF/OpenGL camera (computed in f64, then cast).
    pub fn new(cam: &Camera) -> Self {
        let c2w = cam.cam_to_world.as_dmat4();
        let w2c = c2w.inverse();
        let flip = [1.0, -1.0, -1.0];
        let c = R::c;
        let w = std::array::from_fn(|r| std::array::from_fn(|k| c(w2c.col(k)[r] * flip[r])));
        let t = std::array::from_fn(|r| c(w2c.w_axis[r] * flip[r]));
        let fx = cam.fx as f64;
        let fy = cam.fy as f64;
        View {
            w,
            t,
            campos: [c(c2w.w_axis.x), c(c2w.w_axis.y), c(c2w.w_axis.z)],
            fx: c(fx),
            fy: c(fy),
            cx: c(cam.cx as f64),
            cy: c(cam.cy as f64),
            width: cam.width,
            height: cam.height,
            lim: [
                c(1.3 * 0.5 * cam.width as f64 / fx.abs().max(1e-12)),
                c(1.3 * 0.5 * cam.height as f64 / fy.abs().max(1e-12)),
            ],
        }
    }
}

/// A projected Gaussian: what the blend loop reads.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Splat<R> {
    /// Centre in pixels.
    pub xy: [R; 2],
    /// Inverse 2D covariance (a, b, c) with `power = a dx^2 / 2 + b dx dy + c dy^2 / 2`.
    pub conic: [R; 3],
    /// Opacity after the sigmoid.
    pub opacity: R,
    /// Colour after the SH evaluation and the clamp at 0.
    pub color: [R; 3],
    /// Depth along the view axis.
    pub depth: R,
    /// Pixel box `[x0, y0, x1, y1)` outside which alpha is below 1/255; empty when culled.
    pub rect: [u32; 4],
}

impl<R> Splat<R> {
    /// True when the Gaussian reaches at least one pixel.
    pub fn visible(&self) -> bool {
        self.rect[0] < self.rect[2] && self.rect[1] < self.rect[3]
    }
}

/// Gradient of the loss with respect to one projected Gaussian:
/// `[du, dv, da, db, dc, dopacity, dr, dg, db]`.
pub(crate) type Grad2D<R> = [R; 9];

fn sigmoid<R: Real>(l: R) -> R {
    R::c(1.0) / (R::c(1.0) + (-l).exp())
}

/// Rotation matrix of a unit quaternion (w, x, y, z).
fn rotation<R: Real>(q: [R; 4]) -> [[R; 3]; 3] {
    let [w, x, y, z] = q;
    let (one, two) = (R::c(1.0), R::c(2.0));
    [
        [
            one - two * (y * y + z * z),
            two * (x * y - w * z),
            two * (x * z + w * y),
        ],
        [
            two * (x * y + w * z),
            one - two * (x * x + z * z),
            two * (y * z - w * x),
        ],
        [
            two * (x * z - w * y),
            two * (y * z + w * x),
            one - two * (x * x + y * y),
        ],
    ]
}

/// Normalised quaternion and its norm; identity (norm 0) when degenerate.
fn normalise<R: Real>(q: [R; 4]) -> ([R; 4], R) {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if !(n > R::c(1e-12)) || !n.is_finite() {
        return ([R::c(1.0), R::c(0.0), R::c(0.0), R::c(0.0)], R::c(0.0));
    }
    (q.map(|v| v / n), n)
}

/// Everything the forward pass computes for one Gaussian, kept for the backward pass.
struct Local<R> {
    tcam: [R; 3],
    /// Clamp factors of x/z and y/z: `None` when inside the limit, else the limit used.
    clamped: [Option<R>; 2],
    j: [[R; 3]; 2],
    cov2: [R; 3],
    conic: [R; 3],
    xy: [R; 2],
    opacity: R,
    /// Isotropic variance, or the rotation and per-axis variances.
    cov3: Cov3<R>,
    dir: [R; 3],
    dir_len: R,
    basis: [R; 16],
    raw_color: [R; 3],
}

enum Cov3<R> {
    Iso(R),
    Aniso {
        rot: [[R; 3]; 3],
        q: [R; 4],
        qn: R,
        var: [R; 3],
        sigma: [[R; 3]; 3],
    },
}

fn local<R: Real>(p: &Params<R>, i: usize, v: &View<R>) -> Option<Local<R>> {
    let m = p.means[i];
    let tcam: [R; 3] =
        std::array::from_fn(|r| v.w[r][0] * m[0] + v.w[r][1] * m[1] + v.w[r][2] * m[2] + v.t[r]);
    let z = tcam[2];
    if !(z >= R::c(NEAR)) || !z.is_finite() {
        return None;
    }
    let opacity = sigmoid(p.opacity_logits[i]);
    if !(opacity > R::c(ALPHA_MIN)) {
        return None;
    }
    let mut clamped = [None, None];
    let mut tc = [tcam[0], tcam[1]];
    for a in 0..2 {
        let r = tcam[a] / z;
        if r > v.lim[a] {
            clamped[a] = Some(v.lim[a]);
            tc[a] = v.lim[a] * z;
        } else if r < -v.lim[a] {
            clamped[a] = Some(-v.lim[a]);
            tc[a] = -v.lim[a] * z;
        }
    }
    let zero = R::c(0.0);
    let j = [
        [v.fx / z, zero, -v.fx * tc[0] / (z * z)],
        [zero, v.fy / z, -v.fy * tc[1] / (z * z)],
    ];
    let (cov3, mut cov2) = match &p.log_scales {
        LogScales::Isotropic(s) => {
            let var = (R::c(2.0) * s[i]).exp();
            let jj = [
                j[0][0] * j[0][0] + j[0][2] * j[0][2],
                j[0][2] * j[1][2],
                j[1][1] * j[1][1] + j[1][2] * j[1][2],
            ];
            (Cov3::Iso(var), jj.map(|e| e * var))
        }
        LogScales::Anisotropic(s) => {
            let (q, qn) = normalise(p.rotations[i]);
            let rot = rotation(q);
            let var = s[i].map(|e| (R::c(2.0) * e).exp());
            let sigma: [[R; 3]; 3] = std::array::from_fn(|a| {
                std::array::from_fn(|b| {
                    rot[a][0] * var[0] * rot[b][0]
                        + rot[a][1] * var[1] * rot[b][1]
                        + rot[a][2] * var[2] * rot[b][2]
                })
            });
            let t = jw(&j, &v.w);
            let ts = mul23_33(&t, &sigma);
            let cov = [
                dot3(&ts[0], &t[0]),
                dot3(&ts[0], &t[1]),
                dot3(&ts[1], &t[1]),
            ];
            (
                Cov3::Aniso {
                    rot,
                    q,
                    qn,
                    var,
                    sigma,
                },
                cov,
            )
        }
    };
    cov2[0] += R::c(DILATION);
    cov2[2] += R::c(DILATION);
    let det = cov2[0] * cov2[2] - cov2[1] * cov2[1];
    if !(det > zero) || !det.is_finite() {
        return None;
    }
    let conic = [cov2[2] / det, -cov2[1] / det, cov2[0] / det];
    let xy = [v.cx + v.fx * tcam[0] / z, v.cy + v.fy * tcam[1] / z];
    if !xy[0].is_finite() || !xy[1].is_finite() || !conic.iter().all(|c| c.is_finite()) {
        return None;
    }
    let d: [R; 3] = std::array::from_fn(|a| m[a] - v.campos[a]);
    let dir_len = dot3(&d, &d).sqrt().max(R::c(1e-30));
    let dir = d.map(|e| e / dir_len);
    let nc = p.coeffs();
    let mut basis = [zero; 16];
    sh::basis(dir, nc, &mut basis);
    let coeffs = &p.sh[i * nc..(i + 1) * nc];
    let mut raw_color = [R::c(0.5); 3];
    for (k, c) in coeffs.iter().enumerate() {
        for ch in 0..3 {
            raw_color[ch] += basis[k] * c[ch];
        }
    }
    Some(Local {
        tcam,
        clamped,
        j,
        cov2,
        conic,
        xy,
        opacity,
        cov3,
        dir,
        dir_len,
        basis,
        raw_color,
    })
}

fn dot3<R: Real>(a: &[R; 3], b: &[R; 3]) -> R {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn jw<R: Real>(j: &[[R; 3]; 2], w: &[[R; 3]; 3]) -> [[R; 3]; 2] {
    std::array::from_fn(|r| {
        std::array::from_fn(|c| j[r][0] * w[0][c] + j[r][1] * w[1][c] + j[r][2] * w[2][c])
    })
}

fn mul23_33<R: Real>(a: &[[R; 3]; 2], b: &[[R; 3]; 3]) -> [[R; 3]; 2] {
    std::array::from_fn(|r| {
        std::array::from_fn(|c| a[r][0] * b[0][c] + a[r][1] * b[1][c] + a[r][2] * b[2][c])
    })
}

/// The pixel box where alpha can reach 1/255.
fn footprint<R: Real>(l: &Local<R>, v: &View<R>) -> [u32; 4] {
    let mid = R::c(0.5) * (l.cov2[0] + l.cov2[2]);
    let det = l.cov2[0] * l.cov2[2] - l.cov2[1] * l.cov2[1];
    let lmax = mid + (mid * mid - det).max(R::c(0.0)).sqrt();
    let k = (R::c(2.0) * (l.opacity / R::c(ALPHA_MIN)).ln()).sqrt();
    let r = (k * lmax.sqrt()).to_f64();
    let span = |c: f64, n: u32| {
        let lo = (c - r - 0.5).floor().clamp(0.0, n as f64) as u32;
        let hi = ((c + r - 0.5).ceil() + 1.0).clamp(0.0, n as f64) as u32;
        (lo, hi)
    };
    if !r.is_finite() {
        return [0, 0, v.width, v.height];
    }
    let (x0, x1) = span(l.xy[0].to_f64(), v.width);
    let (y0, y1) = span(l.xy[1].to_f64(), v.height);
    [x0, y0, x1, y1]
}

/// Projects every Gaussian (in parallel); culled ones get an empty box.
pub(crate) fn project_all<R: Real>(p: &Params<R>, v: &View<R>) -> Vec<Splat<R>> {
    (0..p.len())
        .into_par_iter()
        .with_min_len(1024)
        .map(|i| match local(p, i, v) {
            None => Splat::default(),
            Some(l) => Splat {
                xy: l.xy,
                conic: l.conic,
                opacity: l.opacity,
                color: l.raw_color.map(|c| c.max(R::c(0.0))),
                depth: l.tcam[2],
                rect: footprint(&l, v),
            },
        })
        .collect()
}

/// Chains the per-Gaussian 2D gradients `d2` back to the parameters.
pub(crate) fn backward_all<R: Real>(p: &Params<R>, v: &View<R>, d2: &[Grad2D<R>]) -> Params<R> {
    let mut g = p.zeros_like();
    let nc = p.coeffs();
    let zero = R::c(0.0);
    let per: Vec<Option<OneGrad<R>>> = (0..p.len())
        .into_par_iter()
        .with_min_len(1024)
        .map(|i| {
            if d2[i].iter().all(|&e| e == zero) {
                return None;
            }
            local(p, i, v).map(|l| backward_one(p, i, v, &l, &d2[i]))
        })
        .collect();
    for (i, o) in per.into_iter().enumerate() {
        let Some(o) = o else { continue };
        g.means[i] = o.mean;
        match &mut g.log_scales {
            LogScales::Isotropic(s) => s[i] = o.scale[0],
            LogScales::Anisotropic(s) => s[i] = o.scale,
        }
        g.rotations[i] = o.rot;
        g.opacity_logits[i] = o.logit;
        g.sh[i * nc..(i + 1) * nc].copy_from_slice(&o.sh[..nc]);
    }
    g
}

struct OneGrad<R> {
    mean: [R; 3],
    scale: [R; 3],
    rot: [R; 4],
    logit: R,
    sh: [[R; 3]; 16],
}

fn backward_one<R: Real>(
    p: &Params<R>,
    i: usize,
    v: &View<R>,
    l: &Local<R>,
    d: &Grad2D<R>,
) -> OneGrad<R> {
    let zero = R::c(0.0);
    let two = R::c(2.0);
    let nc = p.coeffs();
    let mut out = OneGrad {
        mean: [zero; 3],
        scale: [zero; 3],
        rot: [zero; 4],
        logit: d[5] * l.opacity * (R::c(1.0) - l.opacity),
        sh: [[zero; 3]; 16],
    };
    // Colour: the clamp at 0 stops the gradient of a clamped channel.
    let dcol: [R; 3] = std::array::from_fn(|c| {
        if l.raw_color[c] >= zero {
            d[6 + c]
        } else {
            zero
        }
    });
    let coeffs = &p.sh[i * nc..(i + 1) * nc];
    let mut w = [zero; 16];
    for k in 0..nc {
        out.sh[k] = dcol.map(|dc| dc * l.basis[k]);
        w[k] = coeffs[k][0] * dcol[0] + coeffs[k][1] * dcol[1] + coeffs[k][2] * dcol[2];
    }
    let mut gdir = [zero; 3];
    sh::basis_grad(l.dir, nc, &w, &mut gdir);
    let dd = dot3(&l.dir, &gdir);
    for a in 0..3 {
        out.mean[a] += (gdir[a] - l.dir[a] * dd) / l.dir_len;
    }
    // Conic -> 2D covariance: dS = -Q dQ Q with dQ symmetric (b appears twice in Q).
    let q = [[l.conic[0], l.conic[1]], [l.conic[1], l.conic[2]]];
    let gq = [[d[2], d[3] * R::c(0.5)], [d[3] * R::c(0.5), d[4]]];
    let m1: [[R; 2]; 2] =
        std::array::from_fn(|r| std::array::from_fn(|c| gq[r][0] * q[0][c] + gq[r][1] * q[1][c]));
    let gs: [[R; 2]; 2] = std::array::from_fn(|r| {
        std::array::from_fn(|c| -(q[r][0] * m1[0][c] + q[r][1] * m1[1][c]))
    });
    // 2D covariance -> Jacobian (and 3D covariance).
    let j = &l.j;
    let mut dj = [[zero; 3]; 2];
    match &l.cov3 {
        Cov3::Iso(var) => {
            let jj = [
                j[0][0] * j[0][0] + j[0][2] * j[0][2],
                j[0][2] * j[1][2],
                j[1][1] * j[1][1] + j[1][2] * j[1][2],
            ];
            let dvar = gs[0][0] * jj[0] + two * gs[0][1] * jj[1] + gs[1][1] * jj[2];
            out.scale = [dvar * two * *var; 3];
            for r in 0..2 {
                for c in 0..3 {
                    dj[r][c] = two * *var * (gs[r][0] * j[0][c] + gs[r][1] * j[1][c]);
                }
            }
        }
        Cov3::Aniso {
            rot,
            q: qu,
            qn,
            var,
            sigma,
        } => {
            let t = jw(j, &v.w);
            // dSigma = T^T G T; dT = 2 G T Sigma; dJ = dT W^T.
            let gt: [[R; 3]; 2] = std::array::from_fn(|r| {
                std::array::from_fn(|c| gs[r][0] * t[0][c] + gs[r][1] * t[1][c])
            });
            let dsig: [[R; 3]; 3] = std::array::from_fn(|a| {
                std::array::from_fn(|b| t[0][a] * gt[0][b] + t[1][a] * gt[1][b])
            });
            let gts = mul23_33(&gt, sigma);
            for r in 0..2 {
                for c in 0..3 {
                    dj[r][c] = two
                        * (gts[r][0] * v.w[c][0] + gts[r][1] * v.w[c][1] + gts[r][2] * v.w[c][2]);
                }
            }
            // Sigma = R D R^T: dD_jj = (R^T dS R)_jj, dR = 2 dS R D.
            for k in 0..3 {
                let mut s = zero;
                for a in 0..3 {
                    for b in 0..3 {
                        s += rot[a][k] * dsig[a][b] * rot[b][k];
                    }
                }
                out.scale[k] = s * two * var[k];
            }
            let dr: [[R; 3]; 3] = std::array::from_fn(|a| {
                std::array::from_fn(|k| {
                    two * (dsig[a][0] * rot[0][k] + dsig[a][1] * rot[1][k] + dsig[a][2] * rot[2][k])
                        * var[k]
                })
            });
            if *qn > zero {
                let [w, x, y, z] = *qu;
                let t2 = two;
                let f = R::c(4.0);
                let dw = [
                    [zero, -t2 * z, t2 * y],
                    [t2 * z, zero, -t2 * x],
                    [-t2 * y, t2 * x, zero],
                ];
                let dx = [
                    [zero, t2 * y, t2 * z],
                    [t2 * y, -f * x, -t2 * w],
                    [t2 * z, t2 * w, -f * x],
                ];
                let dy = [
                    [-f * y, t2 * x, t2 * w],
                    [t2 * x, zero, t2 * z],
                    [-t2 * w, t2 * z, -f * y],
                ];
                let dz = [
                    [-f * z, -t2 * w, t2 * x],
                    [t2 * w, -f * z, t2 * y],
                    [t2 * x, t2 * y, zero],
                ];
                let contract = |m: &[[R; 3]; 3]| {
                    let mut s = zero;
                    for a in 0..3 {
                        for b in 0..3 {
                            s += dr[a][b] * m[a][b];
                        }
                    }
                    s
                };
                let gq = [contract(&dw), contract(&dx), contract(&dy), contract(&dz)];
                let qd = gq[0] * w + gq[1] * x + gq[2] * y + gq[3] * z;
                for k in 0..4 {
                    out.rot[k] = (gq[k] - qu[k] * qd) / *qn;
                }
            }
        }
    }
    // Jacobian and centre -> camera-space point.
    let [x, y, z] = l.tcam;
    let mut dt = [zero; 3];
    dt[0] += d[0] * v.fx / z;
    dt[1] += d[1] * v.fy / z;
    dt[2] -= d[0] * v.fx * x / (z * z) + d[1] * v.fy * y / (z * z);
    dt[2] -= dj[0][0] * v.fx / (z * z) + dj[1][1] * v.fy / (z * z);
    let f = [v.fx, v.fy];
    for a in 0..2 {
        let tc = -j[a][2] * z * z / f[a];
        let dj2 = dj[a][2];
        let dtc = -dj2 * f[a] / (z * z);
        dt[2] += dj2 * two * f[a] * tc / (z * z * z);
        match l.clamped[a] {
            None => dt[a] += dtc,
            Some(lim) => dt[2] += dtc * lim,
        }
    }
    for a in 0..3 {
        out.mean[a] += v.w[0][a] * dt[0] + v.w[1][a] * dt[1] + v.w[2][a] * dt[2];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_of_unit_quaternion_is_orthonormal() {
        let (q, _) = normalise([0.3f64, -0.2, 0.9, 0.1]);
        let r = rotation(q);
        for a in 0..3 {
            for b in 0..3 {
                let d: f64 = (0..3).map(|k| r[a][k] * r[b][k]).sum();
                let want = if a == b { 1.0 } else { 0.0 };
                assert!((d - want).abs() < 1e-12);
            }
        }
    }
}
