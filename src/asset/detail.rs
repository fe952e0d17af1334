//! Pose-dependent detail that skinning cannot express (RigGS' delta), baked as morph
//! targets: per frame, the captured positions are mapped back through each element's
//! blended skinning matrix to rest space (glTF applies morphs before skinning), and the
//! rest-space residuals over all frames (a T x 3N matrix D) are reduced to their top N
//! principal directions through the T x T Gram matrix D D^T in f64. Each target is a
//! direction scaled so its animated weight stays in [-1, 1].

use super::report::{errors, Errors};
use crate::io::Motion;
use crate::rig::Rig;
use glam::{DMat4, DVec3};
use rayon::prelude::*;
use riggs_exporters::{MorphWeights, SkinnedAsset};

/// Why morph detail cannot be computed.
#[derive(Debug, thiserror::Error)]
pub enum DetailError {
    /// Detail needs the rig the asset came from (a rig folder input).
    #[error("morph detail needs a rig folder as input (a glTF input has no fitted motion)")]
    NotARig,
    /// The capture and the rig do not have the same elements.
    #[error("the captured motion has {input} elements, the rig {rig}")]
    Elements {
        /// Rig elements.
        rig: usize,
        /// Captured elements.
        input: usize,
    },
    /// The capture and the rig do not have the same frames.
    #[error("the captured motion has {input} frames, the rig {rig}")]
    Frames {
        /// Rig frames.
        rig: usize,
        /// Captured frames.
        input: usize,
    },
    /// The skinned mesh is not the rig's elements (a proxy mesh of Gaussians).
    #[error(
        "the asset's mesh has {mesh} vertices, not the rig's {elements} elements: morph detail needs a mesh rig"
    )]
    NotElements {
        /// Mesh vertices.
        mesh: usize,
        /// Rig elements.
        elements: usize,
    },
    /// The target count is out of range.
    #[error("{0} morph targets asked for: give 1 to 64")]
    Targets(usize),
}

/// The fitted morph basis and its animation.
#[derive(Clone, Debug, PartialEq)]
pub struct Basis {
    /// Rest-space displacement of every vertex, one list per target.
    pub targets: Vec<Vec<[f32; 3]>>,
    /// Frame times (the rig's).
    pub times: Vec<f32>,
    /// weights[frame * targets + target].
    pub weights: Vec<f32>,
    /// Singular values of the residual matrix, largest first (all of them).
    pub singular_values: Vec<f64>,
}

/// Morph detail figures: the error of the asset as written against the capture.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DetailReport {
    /// Targets written.
    pub targets: usize,
    /// Share of the residual energy the targets carry, in [0, 1].
    pub energy_kept: f64,
    /// Largest singular values of the residuals (up to 8).
    pub singular_values: Vec<f64>,
    /// Bounding-box diagonal of the capture.
    pub diagonal: f64,
    /// As written, morphs off, against the capture.
    pub without: Errors,
    /// As written, morphs on, against the capture.
    pub with: Errors,
}

/// Fits `targets` morph targets to what `asset` (made from `rig`) misses of `motion`.
pub fn fit(
    rig: &Rig,
    asset: &SkinnedAsset,
    motion: &Motion,
    targets: usize,
) -> Result<Basis, DetailError> {
    if !(1..=64).contains(&targets) {
        return Err(DetailError::Targets(targets));
    }
    let n = rig.rest_points.len();
    let seq = &motion.sequence;
    if seq.n != n {
        return Err(DetailError::Elements {
            rig: n,
            input: seq.n,
        });
    }
    let frames = rig.animation.frames();
    if seq.frames() != frames {
        return Err(DetailError::Frames {
            rig: frames,
            input: seq.frames(),
        });
    }
    let mesh = match &asset.mesh {
        Some(m) if m.positions.len() == n => m,
        m => {
            return Err(DetailError::NotElements {
                mesh: m.as_ref().map_or(0, |m| m.positions.len()),
                elements: n,
            })
        }
    };
    let clip = asset.clips.first().cloned().unwrap_or_default();
    let times = rig.animation.times.clone();
    let cols = 3 * n;
    // D[t * cols + 3i + a]: rest-space residual of element i at frame t.
    let d: Vec<f64> = (0..frames)
        .into_par_iter()
        .flat_map_iter(|t| {
            let skin = asset.skin_matrices(&clip, times[t]);
            let inf = &mesh.influences;
            let frame = seq.frame(t);
            (0..n).flat_map(move |i| {
                let mut b = DMat4::ZERO;
                for s in 0..inf.k {
                    let w = inf.weights[i * inf.k + s] as f64;
                    if w != 0.0 {
                        b += skin[inf.joints[i * inf.k + s] as usize] * w;
                    }
                }
                let x = DVec3::from_array(mesh.positions[i].map(f64::from));
                let y = DVec3::from_array(frame[i].map(f64::from));
                // A blend of opposing rotations can be singular: no detail there.
                let r = if b.determinant().abs() > 1e-9 {
                    b.inverse().transform_point3(y) - x
                } else {
                    DVec3::ZERO
                };
                r.to_array()
            })
        })
        .collect();
    let mut gram = vec![0.0f64; frames * frames];
    // SAFETY: the slices hold frames x cols and frames x frames values with the strides given.
    unsafe {
        matrixmultiply::dgemm(
            frames,
            cols,
            frames,
            1.0,
            d.as_ptr(),
            cols as isize,
            1,
            d.as_ptr(),
            1,
            cols as isize,
            0.0,
            gram.as_mut_ptr(),
            frames as isize,
            1,
        );
    }
    let (values, vectors) = sym_eigen(gram, frames);
    let mut order: Vec<usize> = (0..frames).collect();
    order.sort_by(|&a, &b| values[b].total_cmp(&values[a]));
    let top = values[order[0]].max(0.0);
    let kept: Vec<usize> = order
        .iter()
        .copied()
        .take(targets)
        .filter(|&k| values[k] > 1e-12 * top && values[k] > 0.0)
        .collect();
    let mut out_targets = Vec::with_capacity(kept.len());
    let mut weights = vec![0.0f32; frames * kept.len()];
    for (slot, &k) in kept.iter().enumerate() {
        let v: Vec<f64> = (0..frames).map(|t| vectors[t * frames + k]).collect();
        let m = v.iter().fold(0.0f64, |a, x| a.max(x.abs())).max(1e-300);
        // D^T v, scaled by max|v| so the weights v / max|v| lie in [-1, 1].
        let target: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                let mut acc = [0.0f64; 3];
                for (t, vt) in v.iter().enumerate() {
                    for (a, x) in acc.iter_mut().enumerate() {
                        *x += d[t * cols + 3 * i + a] * vt;
                    }
                }
                acc.map(|x| (x * m) as f32)
            })
            .collect();
        out_targets.push(target);
        for (t, vt) in v.iter().enumerate() {
            weights[t * kept.len() + slot] = (vt / m) as f32;
        }
    }
    Ok(Basis {
        targets: out_targets,
        times,
        weights,
        singular_values: order.iter().map(|&k| values[k].max(0.0).sqrt()).collect(),
    })
}

/// Puts the basis on the asset's mesh and first clip.
pub fn attach(asset: &mut SkinnedAsset, basis: &Basis) {
    if basis.targets.is_empty() {
        return;
    }
    if let (Some(m), Some(c)) = (asset.mesh.as_mut(), asset.clips.first_mut()) {
        m.morph_targets = basis.targets.clone();
        c.morph_weights = Some(MorphWeights {
            times: basis.times.clone(),
            weights: basis.weights.clone(),
        });
    }
}

/// The error of `written` against the capture, with and without its morphs.
pub fn measure(written: &SkinnedAsset, motion: &Motion, basis: Basis) -> DetailReport {
    let clip = written.clips.first().cloned().unwrap_or_default();
    let mut plain = written.clone();
    if let Some(m) = plain.mesh.as_mut() {
        m.morph_targets.clear();
    }
    let seq = &motion.sequence;
    let frames: Vec<Vec<[f32; 3]>> = (0..seq.frames()).map(|t| seq.frame(t).to_vec()).collect();
    let skin = |a: &SkinnedAsset| -> Vec<Vec<[f32; 3]>> {
        basis
            .times
            .iter()
            .map(|&t| a.skinned_mesh(&clip, t))
            .collect()
    };
    let total: f64 = basis.singular_values.iter().map(|s| s * s).sum();
    let kept: f64 = basis
        .singular_values
        .iter()
        .take(basis.targets.len())
        .map(|s| s * s)
        .sum();
    DetailReport {
        targets: basis.targets.len(),
        energy_kept: if total > 0.0 { kept / total } else { 1.0 },
        singular_values: basis.singular_values.iter().take(8).copied().collect(),
        diagonal: crate::scene::bbox_diagonal(&seq.positions) as f64,
        without: errors(&frames, &skin(&plain)),
        with: errors(&frames, &skin(written)),
    }
}

/// Eigen-decomposition of a symmetric n x n matrix (row-major) by cyclic Jacobi rotations:
/// (eigenvalues, eigenvectors with vectors[row * n + k] the row-th entry of vector k).
fn sym_eigen(mut a: Vec<f64>, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut v = vec![0.0f64; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    let scale: f64 = a.iter().map(|x| x * x).sum::<f64>().max(1e-300);
    for _sweep in 0..60 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * n + j].powi(2))
            .sum();
        if off <= 1e-30 * scale {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq.abs() <= 1e-300 {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (kp, kq) = (a[k * n + p], a[k * n + q]);
                    a[k * n + p] = c * kp - s * kq;
                    a[k * n + q] = s * kp + c * kq;
                }
                for k in 0..n {
                    let (pk, qk) = (a[p * n + k], a[q * n + k]);
                    a[p * n + k] = c * pk - s * qk;
                    a[q * n + k] = s * pk + c * qk;
                }
                for k in 0..n {
                    let (kp, kq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * kp - s * kq;
                    v[k * n + q] = s * kp + c * kq;
                }
            }
        }
    }
    ((0..n).map(|i| a[i * n + i]).collect(), v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Animation, Sequence, Skeleton, SparseWeights};
    use glam::DQuat;

    /// A two-bone chain bending over 7 frames with a strip of 30 points along it.
    fn chain() -> Rig {
        let n = 30;
        let pts: Vec<[f32; 3]> = (0..n)
            .map(|i| [0.05 * (i % 2) as f32, 2.0 * i as f32 / (n - 1) as f32, 0.0])
            .collect();
        let dense: Vec<f32> = pts
            .iter()
            .flat_map(|p| {
                let a = ((p[1] - 0.7) / 0.6).clamp(0.0, 1.0);
                [1.0 - a, a]
            })
            .collect();
        let frames = 7;
        let mut rotations = Vec::new();
        for t in 0..frames {
            for j in 0..2 {
                let q = DQuat::from_rotation_z(0.2 * t as f64 * j as f64 + 0.05 * t as f64);
                rotations.push([q.x as f32, q.y as f32, q.z as f32, q.w as f32]);
            }
        }
        Rig {
            skeleton: Skeleton {
                names: vec!["a".into(), "b".into()],
                parents: vec![None, Some(0)],
                rest: vec![[0.0; 3], [0.0, 1.0, 0.0]],
            },
            weights: SparseWeights::from_dense(&dense, 2, 2),
            animation: Animation {
                times: (0..frames).map(|t| t as f32 / 6.0).collect(),
                joints: 2,
                rotations,
                root_translation: (0..frames).map(|t| [0.02 * t as f32, 0.0, 0.0]).collect(),
                slides: Vec::new(),
            },
            rest_points: pts,
            faces: (0..n as u32 - 2).map(|i| [i, i + 1, i + 2]).collect(),
            gaussians: None,
            rest_frame: 0,
            surface: None,
            metres_per_unit: None,
        }
    }

    /// The rig's motion plus a rank-2 rest-space residual, skinned.
    fn capture(rig: &Rig) -> (SkinnedAsset, Motion) {
        let asset = crate::asset::from_rig(rig, "c").unwrap();
        let n = rig.rest_points.len();
        let b1: Vec<[f32; 3]> = (0..n)
            .map(|i| [0.0, 0.0, 0.03 * (i as f32).sin()])
            .collect();
        let b2: Vec<[f32; 3]> = (0..n)
            .map(|i| [0.02 * (0.3 * i as f32).cos(), 0.01, 0.0])
            .collect();
        let mut truth = asset.clone();
        truth.mesh.as_mut().unwrap().morph_targets = vec![b1, b2];
        let times = rig.animation.times.clone();
        truth.clips[0].morph_weights = Some(MorphWeights {
            times: times.clone(),
            weights: (0..times.len())
                .flat_map(|t| [(t as f32 * 0.9).sin(), 0.5 - 0.2 * t as f32])
                .collect(),
        });
        let frames = times
            .iter()
            .map(|&t| truth.skinned_mesh(&truth.clips[0], t))
            .collect();
        let seq = Sequence::from_frames(times, frames, rig.faces.clone()).unwrap();
        let motion = Motion {
            sequence: seq,
            gaussians: None,
            ground_truth: None,
            source: "test".into(),
            world: crate::scene::up::WorldUp::unchanged(),
        };
        (asset, motion)
    }

    #[test]
    fn rank_two_residual_is_recovered_exactly_with_two_targets() {
        let rig = chain();
        let (mut asset, motion) = capture(&rig);
        let basis = fit(&rig, &asset, &motion, 2).unwrap();
        assert_eq!(basis.targets.len(), 2);
        assert!(basis.weights.iter().all(|w| w.abs() <= 1.0 + 1e-6));
        // Rank 2: the third singular value vanishes next to the second.
        assert!(basis.singular_values[2] < 1e-5 * basis.singular_values[1]);
        attach(&mut asset, &basis);
        riggs_exporters::check(&asset).unwrap();
        let r = measure(&asset, &motion, basis);
        assert!(
            r.without.max > 1e-3 * r.diagonal,
            "the residual must matter: {r:?}"
        );
        assert!(r.with.max < 1e-5 * r.diagonal, "not recovered: {r:?}");
        assert!((r.energy_kept - 1.0).abs() < 1e-9);
    }

    #[test]
    fn one_target_keeps_the_larger_part() {
        let rig = chain();
        let (mut asset, motion) = capture(&rig);
        let basis = fit(&rig, &asset, &motion, 1).unwrap();
        attach(&mut asset, &basis);
        let r = measure(&asset, &motion, basis);
        assert!(r.with.rmse < r.without.rmse && r.with.rmse > 1e-7 * r.diagonal);
        assert!(r.energy_kept > 0.5 && r.energy_kept < 1.0);
    }

    #[test]
    fn mismatched_capture_is_refused() {
        let rig = chain();
        let (asset, mut motion) = capture(&rig);
        assert!(matches!(
            fit(&rig, &asset, &motion, 0),
            Err(DetailError::Targets(0))
        ));
        motion.sequence.times.pop();
        let n = motion.sequence.n;
        motion
            .sequence
            .positions
            .truncate(motion.sequence.positions.len() - n);
        assert!(matches!(
            fit(&rig, &asset, &motion, 2),
            Err(DetailError::Frames { rig: 7, input: 6 })
        ));
    }

    #[test]
    fn jacobi_diagonalises() {
        let a = vec![4.0, 1.0, 2.0, 1.0, 3.0, 0.5, 2.0, 0.5, 1.0];
        let (w, v) = sym_eigen(a.clone(), 3);
        for k in 0..3 {
            for i in 0..3 {
                let av: f64 = (0..3).map(|j| a[i * 3 + j] * v[j * 3 + k]).sum();
                assert!((av - w[k] * v[i * 3 + k]).abs() < 1e-10);
            }
        }
    }
}
