//! The rest-shape solve: the rest positions that the skinned motion reproduces best.

use super::{globals, Bones, Pose, Weights};
use crate::rig::math::{v, Rigid};
use glam::{DMat3, DVec3};
use rayon::prelude::*;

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
