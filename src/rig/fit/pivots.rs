//! Pivot refinement: each joint moved to where the bones meeting there agree it is.

use super::{Bones, Weights};
use crate::rig::math::{fit_rigid, sym_eigen3, v, Rigid};
use glam::{DMat3, DQuat, DVec3};
use rayon::prelude::*;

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
