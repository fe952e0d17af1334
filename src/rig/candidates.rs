//! Skeleton candidates for dense surface input: nodes near the medial axis, each with a
//! trajectory over the frames.
//!
//! Method (local-centroid contraction): the template frame is first reduced to a uniform
//! farthest-point sample of the surface (2000 points); seeds are a farthest-point sample of
//! that; each seed is moved `iters` times to the centroid of its `K` nearest surface points
//! (K = max(12, M / 40) of the M uniform points by default). For a tube, the centroid of a neighbourhood that spans
//! the cross-section lies on the axis, so seeds slide inward and settle near the medial
//! axis. A node's trajectory is the mean trajectory of its final neighbourhood (at most 48
//! members, evenly spread), shifted so it passes through the node at the template frame: the
//! contraction is a fixed convex combination of elements, so it carries over to every frame.
//! RigGS instead pulls its reconstruction nodes onto 2D silhouette skeletons; that signal
//! needs rendered views, this one needs only the points.

use super::math::v;
use super::skeleton::Tracks;
use crate::scene::Sequence;
use glam::DVec3;
use rayon::prelude::*;

/// Farthest-point sample of `pts` down to `m` indices, starting from the point nearest the centroid.
pub fn farthest_point_sample(pts: &[DVec3], m: usize) -> Vec<usize> {
    let n = pts.len();
    if n == 0 || m == 0 {
        return Vec::new();
    }
    if m >= n {
        return (0..n).collect();
    }
    let c = pts.iter().copied().sum::<DVec3>() / n as f64;
    let first = (0..n)
        .min_by(|&a, &b| {
            (pts[a] - c)
                .length_squared()
                .total_cmp(&(pts[b] - c).length_squared())
        })
        .unwrap_or(0);
    let mut d: Vec<f64> = vec![f64::INFINITY; n];
    let mut out = vec![first];
    let mut pn = pts[first];
    while out.len() < m {
        // One pass lowers the distances to the newest sample and finds the farthest point.
        let (next, dist) = if n >= PARALLEL_FPS {
            d.par_chunks_mut(FPS_CHUNK)
                .zip(pts.par_chunks(FPS_CHUNK))
                .enumerate()
                .map(|(c, (dc, pc))| {
                    let (i, x) = lower_and_farthest(dc, pc, pn);
                    (c * FPS_CHUNK + i, x)
                })
                .reduce(|| (0, f64::NEG_INFINITY), later_max)
        } else {
            lower_and_farthest(&mut d, pts, pn)
        };
        if dist <= 0.0 {
            break; // the rest are duplicates of chosen points
        }
        out.push(next);
        pn = pts[next];
    }
    out
}

/// Points from which [`farthest_point_sample`] spreads each pass over the threads: below
/// it, a fork and join per sample cost more than the pass (CesiumMan's 3273 points).
const PARALLEL_FPS: usize = 1 << 15;

/// Points per parallel chunk of a pass.
const FPS_CHUNK: usize = 1 << 13;

/// Lowers each `d` to the squared distance of its point to `pn` and returns the last index
/// of the largest (as `Iterator::max_by` does, so ties go to the later point).
fn lower_and_farthest(d: &mut [f64], pts: &[DVec3], pn: DVec3) -> (usize, f64) {
    let mut best = (0, f64::NEG_INFINITY);
    for (i, (di, p)) in d.iter_mut().zip(pts).enumerate() {
        *di = di.min((*p - pn).length_squared());
        best = later_max(best, (i, *di));
    }
    best
}

/// The larger of two (index, value) pairs, the second on a tie.
fn later_max(a: (usize, f64), b: (usize, f64)) -> (usize, f64) {
    if b.1.total_cmp(&a.1).is_ge() {
        b
    } else {
        a
    }
}

/// Indices of the `k` points of `pts` nearest to `q` (brute force; callers query few seeds).
fn knn(pts: &[DVec3], q: DVec3, k: usize) -> Vec<usize> {
    let mut d: Vec<(f64, usize)> = pts
        .iter()
        .enumerate()
        .map(|(i, p)| ((*p - q).length_squared(), i))
        .collect();
    let k = k.min(d.len());
    if k == 0 {
        return Vec::new();
    }
    d.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
    d.truncate(k);
    d.into_iter().map(|(_, i)| i).collect()
}

/// Options for the contraction.
#[derive(Clone, Debug, PartialEq)]
pub struct ContractOptions {
    /// Size of the uniform surface sample the contraction runs on.
    pub surface: usize,
    /// Number of seeds (farthest-point sample of the template frame).
    pub seeds: usize,
    /// Neighbourhood size; 0 picks max(12, N / 40).
    pub k: usize,
    /// Centroid iterations.
    pub iters: usize,
}

impl Default for ContractOptions {
    fn default() -> Self {
        ContractOptions {
            surface: 2000,
            seeds: 600,
            k: 0,
            iters: 4,
        }
    }
}

/// Medial nodes with trajectories over all frames of `seq`, contracted in frame `template`.
pub fn contract(seq: &Sequence, template: usize, o: &ContractOptions) -> Tracks {
    let n = seq.n;
    let t = seq.frames();
    // A uniform surface sample first, so the neighbourhood size means the same extent in
    // dense and sparse regions of the input.
    let all: Vec<DVec3> = seq.frame(template).iter().map(|p| v(*p)).collect();
    let uniform = farthest_point_sample(&all, o.surface.min(n));
    let rest: Vec<DVec3> = uniform.iter().map(|&i| all[i]).collect();
    let m = rest.len();
    let seeds = farthest_point_sample(&rest, o.seeds.min(m));
    let k = if o.k == 0 { (m / 40).max(12) } else { o.k }.min(m);
    let per: Vec<Vec<DVec3>> = seeds
        .par_iter()
        .map(|&s| {
            let mut x = rest[s];
            let mut nb = vec![s];
            for _ in 0..o.iters.max(1) {
                nb = knn(&rest, x, k);
                x = nb.iter().map(|&i| rest[i]).sum::<DVec3>() / nb.len().max(1) as f64;
            }
            let step = nb.len().div_ceil(48).max(1);
            let members: Vec<usize> = nb.iter().copied().step_by(step).collect();
            let m = members.len().max(1) as f64;
            let mean_at = |f: usize| {
                members
                    .iter()
                    .map(|&i| v(seq.positions[f * n + uniform[i]]))
                    .sum::<DVec3>()
                    / m
            };
            let shift = x - mean_at(template);
            (0..t).map(|f| mean_at(f) + shift).collect()
        })
        .collect();
    Tracks::from_nested(per, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn farthest_point_sample_is_the_plain_scan_on_both_paths_ties_included() {
        // The plain algorithm: a full argmax (ties to the later point) after each update.
        fn plain(pts: &[DVec3], m: usize, first: usize) -> Vec<usize> {
            let mut d: Vec<f64> = pts
                .iter()
                .map(|p| (*p - pts[first]).length_squared())
                .collect();
            let mut out = vec![first];
            while out.len() < m {
                let (next, dist) = d
                    .iter()
                    .enumerate()
                    .max_by(|a, b| a.1.total_cmp(b.1))
                    .map(|(i, x)| (i, *x))
                    .unwrap_or((0, 0.0));
                if dist <= 0.0 {
                    break;
                }
                out.push(next);
                for (di, p) in d.iter_mut().zip(pts) {
                    *di = di.min((*p - pts[next]).length_squared());
                }
            }
            out
        }
        // Integer grids (many equal distances), one below and one above the parallel size,
        // with every point of the small one doubled.
        let grid = |side: usize| -> Vec<DVec3> {
            (0..side * side * side)
                .map(|i| {
                    let (x, y, z) = (i % side, i / side % side, i / (side * side));
                    DVec3::new(x as f64, y as f64, z as f64)
                })
                .collect()
        };
        let small: Vec<DVec3> = grid(9).into_iter().flat_map(|p| [p, p]).collect();
        let large = grid(34);
        assert!(small.len() < PARALLEL_FPS && large.len() >= PARALLEL_FPS);
        // All but one of the small set's points: more than it has distinct ones.
        let most = small.len() - 1;
        for (pts, m) in [(&small, 40), (&small, most), (&large, 60)] {
            let got = farthest_point_sample(pts, m);
            assert_eq!(
                got,
                plain(pts, m, got[0]),
                "{} points, {m} samples",
                pts.len()
            );
        }
        // Duplicates end the sample once every distinct point is in.
        assert_eq!(farthest_point_sample(&small, most).len(), small.len() / 2);
    }
}
