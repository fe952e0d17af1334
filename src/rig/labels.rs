//! Part labels derived from motion, for symmetry enhancement when the input has none.
//!
//! RigGS's symmetry step pairs paths whose label sets overlap, so mirrored limbs must get the
//! same labels. Motion clusters do that when the features ignore phase: a left and a right
//! leg in a walk move alike, half a cycle apart. Per candidate node the features are its
//! speed statistics over time (mean, spread, peak) and its distance from the moving centroid
//! of all nodes (mean, spread), each scaled to unit spread over the nodes, clustered by
//! k-means with a deterministic farthest-point start.

use super::skeleton::Tracks;
use glam::DVec3;
use rayon::prelude::*;

/// Number of motion clusters.
pub const MOTION_CLUSTERS: usize = 6;

/// Phase-free motion features of every node (5 per node, unit spread across nodes).
fn features(tracks: &Tracks) -> Vec<[f64; 5]> {
    let (n, t) = (tracks.len(), tracks.frames);
    let centroid: Vec<DVec3> = (0..t)
        .map(|f| (0..n).map(|i| tracks.at(i, f)).sum::<DVec3>() / n.max(1) as f64)
        .collect();
    let stats = |xs: &[f64]| {
        let m = xs.iter().sum::<f64>() / xs.len().max(1) as f64;
        let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len().max(1) as f64;
        (m, var.sqrt(), xs.iter().copied().fold(0.0, f64::max))
    };
    let mut feats: Vec<[f64; 5]> = (0..n)
        .into_par_iter()
        .map(|i| {
            let tr = tracks.track(i);
            let speed: Vec<f64> = tr.windows(2).map(|w| (w[1] - w[0]).length()).collect();
            let dist: Vec<f64> = tr
                .iter()
                .zip(&centroid)
                .map(|(p, c)| (*p - *c).length())
                .collect();
            let (sm, ss, sx) = stats(&speed);
            let (dm, ds, _) = stats(&dist);
            [sm, ss, sx, dm, ds]
        })
        .collect();
    for d in 0..5 {
        let m = feats.iter().map(|f| f[d]).sum::<f64>() / n.max(1) as f64;
        let s = (feats.iter().map(|f| (f[d] - m).powi(2)).sum::<f64>() / n.max(1) as f64).sqrt();
        for f in feats.iter_mut() {
            f[d] = if s > 1e-12 { (f[d] - m) / s } else { 0.0 };
        }
    }
    feats
}

fn dist2(a: &[f64; 5], b: &[f64; 5]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum()
}

/// One label per node (0..k) from k-means on the motion features; nodes that all move
/// alike (or a single node) get label 0.
pub fn motion_labels(tracks: &Tracks, k: usize) -> Vec<u32> {
    let n = tracks.len();
    if n == 0 {
        return Vec::new();
    }
    let f = features(tracks);
    // Farthest-point start from the fastest node: deterministic, spread over the clusters.
    let first = (0..n)
        .max_by(|&a, &b| f[a][0].total_cmp(&f[b][0]))
        .unwrap_or(0);
    let mut centers = vec![f[first]];
    let mut near: Vec<f64> = f.iter().map(|x| dist2(x, &f[first])).collect();
    while centers.len() < k.max(1) {
        let (far, d) = near
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, d)| (i, *d))
            .unwrap_or((0, 0.0));
        if d < 1e-12 {
            break; // fewer distinct motions than clusters
        }
        centers.push(f[far]);
        for (x, nd) in f.iter().zip(near.iter_mut()) {
            *nd = nd.min(dist2(x, &f[far]));
        }
    }
    let mut labels = vec![0u32; n];
    for _ in 0..30 {
        let next: Vec<u32> = f
            .par_iter()
            .map(|x| {
                (0..centers.len())
                    .min_by(|&a, &b| dist2(x, &centers[a]).total_cmp(&dist2(x, &centers[b])))
                    .unwrap_or(0) as u32
            })
            .collect();
        let changed = next != labels;
        labels = next;
        for (c, center) in centers.iter_mut().enumerate() {
            let members: Vec<&[f64; 5]> = f
                .iter()
                .zip(&labels)
                .filter(|(_, l)| **l as usize == c)
                .map(|(x, _)| x)
                .collect();
            if !members.is_empty() {
                for d in 0..5 {
                    center[d] = members.iter().map(|m| m[d]).sum::<f64>() / members.len() as f64;
                }
            }
        }
        if !changed {
            break;
        }
    }
    labels
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two mirrored legs swinging in opposite phase and a still body.
    fn legs(frames: usize) -> Tracks {
        let mut per = Vec::new();
        for i in 0..10 {
            per.push(
                (0..frames)
                    .map(|_| DVec3::new(0.05 + i as f64 * 0.1, 1.0, 0.0))
                    .collect(),
            );
        }
        for side in [-1.0f64, 1.0] {
            for k in 1..=8 {
                let r = k as f64 * 0.1;
                per.push(
                    (0..frames)
                        .map(|f| {
                            let a = 0.6
                                * (f as f64 * 0.5
                                    + if side > 0.0 {
                                        std::f64::consts::PI
                                    } else {
                                        0.0
                                    })
                                .sin();
                            DVec3::new(0.5 + side * 0.2 + r * a.sin(), 1.0 - r * a.cos(), 0.0)
                        })
                        .collect(),
                );
            }
        }
        Tracks::from_nested(per, frames)
    }

    #[test]
    fn mirrored_limbs_in_opposite_phase_share_labels_and_differ_from_the_body() {
        let tr = legs(40);
        let l = motion_labels(&tr, MOTION_CLUSTERS);
        assert_eq!(l.len(), 26);
        // The two legs move alike, half a cycle apart: their label sets overlap by more
        // than the 60 % the symmetry step asks for.
        let set = |r: std::ops::Range<usize>| {
            let mut s: Vec<u32> = l[r].to_vec();
            s.sort_unstable();
            s.dedup();
            s
        };
        let (a, b) = (set(10..18), set(18..26));
        let inter = a.iter().filter(|x| b.contains(x)).count();
        let union = a.len() + b.len() - inter;
        assert!(inter as f64 > 0.6 * union as f64, "{l:?}");
        // The still body and the leg tips are in different clusters.
        assert_ne!(l[0], l[17], "{l:?}");
    }

    #[test]
    fn one_node_or_one_cluster_gives_label_zero() {
        let one = Tracks::from_nested(vec![vec![DVec3::ZERO, DVec3::X]], 2);
        assert_eq!(motion_labels(&one, MOTION_CLUSTERS), vec![0]);
        assert!(motion_labels(&legs(20), 1).iter().all(|&x| x == 0));
    }
}
