//! A proxy triangle mesh for Gaussian-only rigs: the outer iso-surface of the Gaussians'
//! opacity field at rest (surface nets on a voxel grid sized from the Gaussians' scales),
//! resampled on a coarser grid until it fits a triangle budget, with skin weights
//! transferred from the nearest Gaussians.
//!
//! The field is `f(x) = sum_i a_i exp(-0.5 d^T S_i^-1 d)` with each covariance widened by
//! `(h/2)^2` (a prefilter, so a grid of spacing h cannot miss thin Gaussians) and the
//! amplitude scaled to keep each Gaussian's mass. The iso-level is half the median field
//! value at the Gaussian centres: a solid body's surface passes where its density halves,
//! a shell of splats gets a surface just outside the splats. Empty space enclosed by the
//! surface is filled (flood fill from the grid border) so only the outer surface is kept,
//! and checkerboard faces are resolved towards "inside" so every edge of the result is
//! shared by exactly two triangles.

use crate::scene::{Gaussians, SparseWeights};
use glam::{Quat, Vec3};
use rayon::prelude::*;
use std::collections::VecDeque;

/// Settings of the proxy mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProxyOptions {
    /// Most triangles the proxy may have.
    pub budget: usize,
    /// Finest grid: most samples along the longest axis.
    pub max_resolution: usize,
    /// Gaussians whose weights are blended at each proxy vertex.
    pub neighbours: usize,
}

impl Default for ProxyOptions {
    fn default() -> Self {
        ProxyOptions {
            budget: 20_000,
            max_resolution: 160,
            neighbours: 8,
        }
    }
}

/// Why no proxy mesh could be made.
#[derive(Debug, thiserror::Error)]
pub enum ProxyError {
    /// There are no Gaussians, or none with a finite position.
    #[error("no Gaussians to build a proxy mesh from")]
    NoGaussians,
    /// The weights do not have one row per Gaussian.
    #[error("{rows} weight rows for {gaussians} Gaussians")]
    Rows {
        /// Weight rows.
        rows: usize,
        /// Gaussians.
        gaussians: usize,
    },
    /// Every Gaussian is transparent: the field has no surface.
    #[error("the Gaussians' opacity field is zero everywhere: no surface to extract")]
    EmptyField,
    /// The budget cannot hold even a coarse surface.
    #[error("triangle budget {0} is too small for a closed surface (need at least 8)")]
    Budget(usize),
}

/// The extracted surface with weights over the rig's joints.
#[derive(Clone, Debug, PartialEq)]
pub struct Proxy {
    /// Vertex positions at rest.
    pub positions: Vec<[f32; 3]>,
    /// Triangles, outward facing.
    pub faces: Vec<[u32; 3]>,
    /// Skin weights per vertex (same slot count as the Gaussians').
    pub weights: SparseWeights,
    /// Grid spacing the surface was extracted at.
    pub voxel: f32,
    /// Field value of the surface.
    pub iso: f32,
}

/// Builds the proxy mesh of `g`, transferring `weights` (one row per Gaussian).
pub fn build(
    g: &Gaussians,
    weights: &SparseWeights,
    opt: &ProxyOptions,
) -> Result<Proxy, ProxyError> {
    if g.is_empty() {
        return Err(ProxyError::NoGaussians);
    }
    if weights.len() != g.len() {
        return Err(ProxyError::Rows {
            rows: weights.len(),
            gaussians: g.len(),
        });
    }
    if opt.budget < 8 {
        return Err(ProxyError::Budget(opt.budget));
    }
    let kernels: Vec<Kernel> = (0..g.len()).map(|i| Kernel::of(g, i)).collect();
    let (lo, hi) = crate::scene::bbox(&g.positions);
    let extent = Vec3::from(hi) - Vec3::from(lo);
    let longest = extent.max_element().max(1e-6);
    let mut sig: Vec<f32> = kernels.iter().map(|k| k.sigma_max).collect();
    sig.sort_by(f32::total_cmp);
    let median_sigma = sig[sig.len() / 2];
    let res = opt.max_resolution.max(8) as f32;
    // Start at the Gaussians' own scale, within [longest/res, longest/8].
    let mut h = median_sigma.clamp(longest / res, longest / 8.0);
    for _ in 0..8 {
        let (positions, faces, iso) = extract(&kernels, Vec3::from(lo), Vec3::from(hi), h)?;
        if faces.len() <= opt.budget {
            let weights = transfer(&positions, g, weights, opt.neighbours.max(1));
            return Ok(Proxy {
                positions,
                faces,
                weights,
                voxel: h,
                iso,
            });
        }
        // Triangle count scales with area / h^2.
        h *= (faces.len() as f32 / opt.budget as f32).sqrt() * 1.1;
    }
    Err(ProxyError::Budget(opt.budget))
}

/// One Gaussian's contribution to the field.
struct Kernel {
    centre: Vec3,
    /// World-to-local rotation.
    inv_rot: Quat,
    /// Per-axis standard deviations.
    sigma: Vec3,
    sigma_max: f32,
    amplitude: f32,
}

impl Kernel {
    fn of(g: &Gaussians, i: usize) -> Kernel {
        let [w, x, y, z] = g.rotations[i];
        let q = Quat::from_xyzw(x, y, z, w);
        let q = if q.length_squared() > 1e-12 {
            q.normalize()
        } else {
            Quat::IDENTITY
        };
        let s = Vec3::from(g.linear_scale(i)).max(Vec3::splat(1e-9));
        let a = g.opacity(i);
        Kernel {
            centre: Vec3::from(g.positions[i]),
            inv_rot: q.inverse(),
            sigma: s,
            sigma_max: s.max_element(),
            amplitude: if a.is_finite() { a } else { 0.0 },
        }
    }
}

/// Samples farthest a Gaussian reaches (3 sigma, capped so huge Gaussians stay cheap).
const MAX_REACH: usize = 12;

/// A scalar field on `n` samples from `origin` with spacing `h`.
pub(super) struct Grid {
    pub(super) origin: Vec3,
    pub(super) h: f32,
    pub(super) n: [usize; 3],
    pub(super) v: Vec<f32>,
}

impl Grid {
    pub(super) fn idx(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.n[1] + j) * self.n[0] + i
    }
    pub(super) fn point(&self, i: usize, j: usize, k: usize) -> Vec3 {
        self.origin + self.h * Vec3::new(i as f32, j as f32, k as f32)
    }
    /// Trilinear value at `p` (0 outside).
    fn at(&self, p: Vec3) -> f32 {
        let u = (p - self.origin) / self.h;
        if u.min_element() < 0.0 {
            return 0.0;
        }
        let b = [u.x as usize, u.y as usize, u.z as usize];
        if (0..3).any(|a| b[a] + 1 >= self.n[a]) {
            return 0.0;
        }
        let f = u - Vec3::new(b[0] as f32, b[1] as f32, b[2] as f32);
        let mut acc = 0.0;
        for c in 0..8 {
            let (di, dj, dk) = (c & 1, (c >> 1) & 1, c >> 2);
            let w = (if di == 1 { f.x } else { 1.0 - f.x })
                * (if dj == 1 { f.y } else { 1.0 - f.y })
                * (if dk == 1 { f.z } else { 1.0 - f.z });
            acc += w * self.v[self.idx(b[0] + di, b[1] + dj, b[2] + dk)];
        }
        acc
    }
}

/// The opacity field on a grid of spacing `h` covering the centres with a margin.
fn field(kernels: &[Kernel], lo: Vec3, hi: Vec3, h: f32) -> Grid {
    let pre = 0.25 * h * h;
    let reach = |k: &Kernel| (3.0 * (k.sigma_max * k.sigma_max + pre).sqrt() / h).ceil() as usize;
    let margin = kernels.iter().map(reach).max().unwrap_or(1).min(MAX_REACH) + 2;
    let origin = lo - Vec3::splat(margin as f32 * h);
    let n = [0, 1, 2].map(|a| ((hi[a] - lo[a]) / h).ceil() as usize + 2 * margin + 1);
    // Bucket kernels by the z-slices they reach, then fill slices in parallel.
    let mut slices: Vec<Vec<u32>> = vec![Vec::new(); n[2]];
    for (i, k) in kernels.iter().enumerate() {
        if k.amplitude <= 0.0 || !k.centre.is_finite() {
            continue;
        }
        let r = reach(k).min(MAX_REACH) as isize;
        let c = ((k.centre.z - origin.z) / h).round() as isize;
        for z in (c - r).max(0)..=(c + r).min(n[2] as isize - 1) {
            slices[z as usize].push(i as u32);
        }
    }
    let mut v = vec![0.0f32; n[0] * n[1] * n[2]];
    v.par_chunks_mut(n[0] * n[1])
        .zip(slices.par_iter())
        .enumerate()
        .for_each(|(z, (slice, list))| {
            for &i in list {
                let k = &kernels[i as usize];
                let s2 = k.sigma * k.sigma + Vec3::splat(pre);
                let inv = Vec3::ONE / s2;
                // Mass-preserving amplitude of the widened Gaussian.
                let amp = k.amplitude * (k.sigma * k.sigma / s2).element_product().sqrt();
                let r = reach(k).min(MAX_REACH) as isize;
                let c = (k.centre - origin) / h;
                let (ci, cj) = (c.x.round() as isize, c.y.round() as isize);
                let pz = origin.z + z as f32 * h;
                for j in (cj - r).max(0)..=(cj + r).min(n[1] as isize - 1) {
                    let py = origin.y + j as f32 * h;
                    for i in (ci - r).max(0)..=(ci + r).min(n[0] as isize - 1) {
                        let p = Vec3::new(origin.x + i as f32 * h, py, pz);
                        let d = k.inv_rot * (p - k.centre);
                        let m2 = (d * d * inv).element_sum();
                        if m2 < 9.0 {
                            slice[j as usize * n[0] + i as usize] += amp * (-0.5 * m2).exp();
                        }
                    }
                }
            }
        });
    Grid { origin, h, n, v }
}

/// Extracts the closed outer surface at spacing `h`: (positions, faces, iso).
fn extract(
    kernels: &[Kernel],
    lo: Vec3,
    hi: Vec3,
    h: f32,
) -> Result<(Vec<[f32; 3]>, Vec<[u32; 3]>, f32), ProxyError> {
    let mut g = field(kernels, lo, hi, h);
    let mut at_centres: Vec<f32> = kernels
        .iter()
        .filter(|k| k.amplitude > 0.0)
        .map(|k| g.at(k.centre))
        .collect();
    if at_centres.is_empty() {
        return Err(ProxyError::EmptyField);
    }
    at_centres.sort_by(f32::total_cmp);
    let iso = 0.5 * at_centres[at_centres.len() / 2];
    if !(iso > 0.0) {
        return Err(ProxyError::EmptyField);
    }
    let inside = solidify(&mut g, iso);
    Ok(surface_nets(&g, &inside, iso))
}

/// Marks samples inside the outer surface: not reachable from the border through samples
/// below `iso`. Enclosed empty samples and checkerboard faces are raised to just above
/// `iso`, so `inside[s] == (g.v[s] >= iso)` afterwards and the surface is edge-manifold.
pub(super) fn solidify(g: &mut Grid, iso: f32) -> Vec<bool> {
    let [nx, ny, nz] = g.n;
    let raised = iso * (1.0 + 1e-4);
    loop {
        // Border samples are forced outside so the surface closes inside the grid.
        let mut outside = vec![false; g.v.len()];
        let mut queue = VecDeque::new();
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    if i == 0 || j == 0 || k == 0 || i == nx - 1 || j == ny - 1 || k == nz - 1 {
                        let s = g.idx(i, j, k);
                        g.v[s] = 0.0;
                        outside[s] = true;
                        queue.push_back((i, j, k));
                    }
                }
            }
        }
        while let Some((i, j, k)) = queue.pop_front() {
            let mut visit = |a: usize, b: usize, c: usize| {
                let s = g.idx(a, b, c);
                if !outside[s] && g.v[s] < iso {
                    outside[s] = true;
                    queue.push_back((a, b, c));
                }
            };
            if i > 0 {
                visit(i - 1, j, k);
            }
            if i + 1 < nx {
                visit(i + 1, j, k);
            }
            if j > 0 {
                visit(i, j - 1, k);
            }
            if j + 1 < ny {
                visit(i, j + 1, k);
            }
            if k > 0 {
                visit(i, j, k - 1);
            }
            if k + 1 < nz {
                visit(i, j, k + 1);
            }
        }
        for (s, o) in outside.iter().enumerate() {
            if !o && g.v[s] < iso {
                g.v[s] = raised;
            }
        }
        let inside: Vec<bool> = outside.iter().map(|o| !o).collect();
        // A face whose corners alternate in/out/in/out would give an edge of four quads:
        // raise its higher outside corner.
        let mut fixed = false;
        let steps = [1, nx, nx * ny];
        for k in 1..nz - 1 {
            for j in 1..ny - 1 {
                for i in 1..nx - 1 {
                    let s = g.idx(i, j, k);
                    for (a, b) in [(0, 1), (1, 2), (0, 2)] {
                        let c = [s, s + steps[a], s + steps[a] + steps[b], s + steps[b]];
                        let m = c.map(|x| inside[x]);
                        if m[0] == m[2] && m[1] == m[3] && m[0] != m[1] {
                            let (p, q) = if m[0] { (c[1], c[3]) } else { (c[0], c[2]) };
                            let pick = if g.v[p] >= g.v[q] { p } else { q };
                            if g.v[pick] < iso {
                                g.v[pick] = raised;
                                fixed = true;
                            }
                        }
                    }
                }
            }
        }
        if !fixed {
            return inside;
        }
    }
}

/// Surface nets: one vertex per cell the surface crosses (the mean of its edge crossings),
/// one quad (two triangles) per sample edge the surface crosses, facing outwards.
pub(super) fn surface_nets(
    g: &Grid,
    inside: &[bool],
    iso: f32,
) -> (Vec<[f32; 3]>, Vec<[u32; 3]>, f32) {
    let [nx, ny, nz] = g.n;
    let cells = [nx - 1, ny - 1, nz - 1];
    let cell = |i: usize, j: usize, k: usize| (k * cells[1] + j) * cells[0] + i;
    let mut vid = vec![u32::MAX; cells[0] * cells[1] * cells[2]];
    let mut positions = Vec::new();
    const EDGES: [(usize, usize); 12] = [
        (0, 1),
        (2, 3),
        (4, 5),
        (6, 7),
        (0, 2),
        (1, 3),
        (4, 6),
        (5, 7),
        (0, 4),
        (1, 5),
        (2, 6),
        (3, 7),
    ];
    for k in 0..cells[2] {
        for j in 0..cells[1] {
            for i in 0..cells[0] {
                let corner = |c: usize| g.idx(i + (c & 1), j + ((c >> 1) & 1), k + (c >> 2));
                let ins = (0..8).map(|c| inside[corner(c)]).collect::<Vec<_>>();
                if ins.iter().all(|&b| b) || ins.iter().all(|&b| !b) {
                    continue;
                }
                let mut acc = Vec3::ZERO;
                let mut n = 0.0;
                for (a, b) in EDGES {
                    if ins[a] != ins[b] {
                        let (va, vb) = (g.v[corner(a)], g.v[corner(b)]);
                        let t = ((iso - va) / (vb - va)).clamp(0.0, 1.0);
                        let pa = g.point(i + (a & 1), j + ((a >> 1) & 1), k + (a >> 2));
                        let pb = g.point(i + (b & 1), j + ((b >> 1) & 1), k + (b >> 2));
                        acc += pa + t * (pb - pa);
                        n += 1.0;
                    }
                }
                vid[cell(i, j, k)] = positions.len() as u32;
                positions.push((acc / n).to_array());
            }
        }
    }
    let mut faces = Vec::new();
    let mut quad = |q: [usize; 4], flip: bool| {
        let mut v = q.map(|c| vid[c]);
        if flip {
            v.reverse();
        }
        let p = v.map(|x| Vec3::from(positions[x as usize]));
        // Split along the shorter diagonal.
        if p[0].distance_squared(p[2]) <= p[1].distance_squared(p[3]) {
            faces.push([v[0], v[1], v[2]]);
            faces.push([v[0], v[2], v[3]]);
        } else {
            faces.push([v[0], v[1], v[3]]);
            faces.push([v[1], v[2], v[3]]);
        }
    };
    // Border samples are outside, so every crossing edge has its four cells.
    for k in 1..nz - 1 {
        for j in 1..ny - 1 {
            for i in 1..nx - 1 {
                let s = inside[g.idx(i, j, k)];
                if s != inside[g.idx(i + 1, j, k)] {
                    let q = [
                        cell(i, j - 1, k - 1),
                        cell(i, j, k - 1),
                        cell(i, j, k),
                        cell(i, j - 1, k),
                    ];
                    quad(q, !s);
                }
                if s != inside[g.idx(i, j + 1, k)] {
                    let q = [
                        cell(i - 1, j, k - 1),
                        cell(i - 1, j, k),
                        cell(i, j, k),
                        cell(i, j, k - 1),
                    ];
                    quad(q, !s);
                }
                if s != inside[g.idx(i, j, k + 1)] {
                    let q = [
                        cell(i - 1, j - 1, k),
                        cell(i, j - 1, k),
                        cell(i, j, k),
                        cell(i - 1, j, k),
                    ];
                    quad(q, !s);
                }
            }
        }
    }
    (positions, faces, iso)
}

/// Weights of each vertex: the inverse-distance blend of its `k` nearest Gaussians' rows,
/// cut to the Gaussians' slot count and renormalised.
pub(super) fn transfer(
    vertices: &[[f32; 3]],
    g: &Gaussians,
    w: &SparseWeights,
    k: usize,
) -> SparseWeights {
    let index = PointGrid::new(&g.positions);
    let slots = w.k;
    let rows: Vec<Vec<(u32, f32)>> = vertices
        .par_iter()
        .map(|v| {
            let near = index.nearest(Vec3::from(*v), k);
            let mut acc: Vec<(u32, f32)> = Vec::new();
            let scale = near.last().map_or(1.0, |n| n.1).max(1e-12);
            for (i, d2) in near {
                let wi = 1.0 / (d2 + 1e-4 * scale);
                for (j, wj) in w.slots(i) {
                    if wj > 0.0 {
                        match acc.iter_mut().find(|e| e.0 == j as u32) {
                            Some(e) => e.1 += wi * wj,
                            None => acc.push((j as u32, wi * wj)),
                        }
                    }
                }
            }
            acc.sort_by(|a, b| b.1.total_cmp(&a.1));
            acc.truncate(slots);
            let sum: f32 = acc.iter().map(|e| e.1).sum();
            if !(sum > 0.0) {
                return vec![(0, 1.0)];
            }
            acc.iter().map(|&(j, x)| (j, x / sum)).collect()
        })
        .collect();
    let mut out = SparseWeights {
        k: slots,
        joints: vec![0; vertices.len() * slots],
        weights: vec![0.0; vertices.len() * slots],
    };
    for (i, r) in rows.iter().enumerate() {
        for (s, &(j, x)) in r.iter().enumerate() {
            out.joints[i * slots + s] = j;
            out.weights[i * slots + s] = x;
        }
    }
    out
}

/// A uniform grid over points for k-nearest queries (about two points per cell).
pub(super) struct PointGrid<'a> {
    points: &'a [[f32; 3]],
    lo: Vec3,
    cell: f32,
    n: [usize; 3],
    /// Point indices sorted by cell; `start[c]..start[c + 1]` are cell c's.
    order: Vec<u32>,
    start: Vec<u32>,
}

impl<'a> PointGrid<'a> {
    pub(super) fn new(points: &'a [[f32; 3]]) -> Self {
        let (lo, hi) = crate::scene::bbox(points);
        let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
        let ext = (hi - lo).max(Vec3::splat(1e-6));
        let cells_wanted = (points.len() as f32 / 2.0).max(1.0);
        let cell = (ext.element_product() / cells_wanted)
            .cbrt()
            .max(ext.max_element() / 256.0);
        let n = [0, 1, 2].map(|a| ((ext[a] / cell) as usize + 1).min(1024));
        let mut grid = PointGrid {
            points,
            lo,
            cell,
            n,
            order: Vec::new(),
            start: vec![0; n[0] * n[1] * n[2] + 1],
        };
        let ids: Vec<usize> = points
            .iter()
            .map(|p| grid.cell_of(Vec3::from(*p)))
            .collect();
        for &c in &ids {
            grid.start[c + 1] += 1;
        }
        for c in 0..grid.start.len() - 1 {
            grid.start[c + 1] += grid.start[c];
        }
        let mut fill = grid.start.clone();
        grid.order = vec![0; points.len()];
        for (i, &c) in ids.iter().enumerate() {
            grid.order[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        grid
    }
    fn coord(&self, p: Vec3) -> [usize; 3] {
        let u = (p - self.lo) / self.cell;
        [0, 1, 2].map(|a| (u[a].max(0.0) as usize).min(self.n[a] - 1))
    }
    fn cell_of(&self, p: Vec3) -> usize {
        let c = self.coord(p);
        (c[2] * self.n[1] + c[1]) * self.n[0] + c[0]
    }
    /// The `k` nearest points as (index, squared distance), nearest first.
    pub(super) fn nearest(&self, q: Vec3, k: usize) -> Vec<(usize, f32)> {
        let c = self.coord(q);
        let mut best: Vec<(usize, f32)> = Vec::with_capacity(k + 1);
        let rings = *self.n.iter().max().unwrap_or(&1);
        for r in 0..=rings {
            let r_i = r as isize;
            for dz in -r_i..=r_i {
                for dy in -r_i..=r_i {
                    for dx in -r_i..=r_i {
                        if dx.abs().max(dy.abs()).max(dz.abs()) != r_i {
                            continue;
                        }
                        let cc = [c[0] as isize + dx, c[1] as isize + dy, c[2] as isize + dz];
                        if (0..3).any(|a| cc[a] < 0 || cc[a] >= self.n[a] as isize) {
                            continue;
                        }
                        let id = (cc[2] as usize * self.n[1] + cc[1] as usize) * self.n[0]
                            + cc[0] as usize;
                        for &p in &self.order[self.start[id] as usize..self.start[id + 1] as usize]
                        {
                            let d2 = q.distance_squared(Vec3::from(self.points[p as usize]));
                            if best.len() < k || d2 < best[best.len() - 1].1 {
                                let at = best.partition_point(|b| b.1 <= d2);
                                best.insert(at, (p as usize, d2));
                                best.truncate(k);
                            }
                        }
                    }
                }
            }
            // Points in ring r + 1 and beyond are at least r cells away (q may lie outside
            // the grid, where the clamped cell only makes them farther).
            let reach = r as f32 * self.cell;
            if best.len() == k.min(self.points.len()) && best[best.len() - 1].1 <= reach * reach {
                break;
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scales;
    use std::collections::HashMap;

    /// Gaussians on a jittered lattice of spacing `h` filling a ball of radius `r`
    /// (solid) or a shell at radius `r` (surface splats), weighted to joint 0 below z = 0
    /// and joint 1 above, blended near z = 0.
    fn ball(r: f32, h: f32, sigma: f32, shell: bool) -> (Gaussians, SparseWeights) {
        let mut pos = Vec::new();
        let m = (r / h).ceil() as i32 + 1;
        let mut seed = 12345u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        for i in -m..=m {
            for j in -m..=m {
                for k in -m..=m {
                    let p = Vec3::new(i as f32, j as f32, k as f32) * h
                        + 0.2 * h * Vec3::new(rnd(), rnd(), rnd());
                    let keep = if shell {
                        (p.length() - r).abs() < 0.5 * h
                    } else {
                        p.length() <= r
                    };
                    if keep {
                        pos.push(if shell { p.normalize() * r } else { p }.to_array());
                    }
                }
            }
        }
        let n = pos.len();
        let mut dense = Vec::with_capacity(2 * n);
        for p in &pos {
            let a = (0.5 + p[2] / r).clamp(0.0, 1.0);
            dense.extend([1.0 - a, a]);
        }
        let g = Gaussians {
            positions: pos,
            scales: Scales::Isotropic(vec![sigma.ln(); n]),
            rotations: vec![[1.0, 0.0, 0.0, 0.0]; n],
            opacity_logits: vec![3.0; n],
            sh_degree: 0,
            sh: vec![[0.5; 3]; n],
        };
        (g, SparseWeights::from_dense(&dense, 2, 2))
    }

    fn assert_watertight(p: &Proxy) {
        let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
        for f in &p.faces {
            assert!(
                f[0] != f[1] && f[1] != f[2] && f[0] != f[2],
                "degenerate face {f:?}"
            );
            for e in 0..3 {
                *directed.entry((f[e], f[(e + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &directed {
            assert_eq!(n, 1, "directed edge {a}->{b} used {n} times");
            assert_eq!(
                directed.get(&(b, a)),
                Some(&1),
                "edge {a}-{b} is not shared by exactly two consistently oriented triangles"
            );
        }
    }

    fn assert_weights(p: &Proxy) {
        p.weights.validate(2).unwrap();
        assert_eq!(p.weights.len(), p.positions.len());
    }

    #[test]
    fn solid_ball_surface_sits_on_the_sphere_and_is_closed() {
        let (g, w) = ball(1.0, 0.1, 0.1, false);
        let p = build(&g, &w, &ProxyOptions::default()).unwrap();
        assert_watertight(&p);
        assert_weights(&p);
        let worst = p
            .positions
            .iter()
            .map(|v| (Vec3::from(*v).length() - 1.0).abs())
            .fold(0.0f32, f32::max);
        assert!(
            worst < 0.5 * p.voxel,
            "surface off the sphere by {worst} (voxel {})",
            p.voxel
        );
        // Outward facing: the signed volume is positive and close to the ball's.
        let vol: f32 = p
            .faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| Vec3::from(p.positions[i as usize]));
                a.dot(b.cross(c)) / 6.0
            })
            .sum();
        let want = 4.0 / 3.0 * std::f32::consts::PI;
        assert!((vol - want).abs() < 0.05 * want, "volume {vol} vs {want}");
    }

    #[test]
    fn shell_of_splats_gets_one_outer_surface_just_outside_them() {
        let (g, w) = ball(1.0, 0.05, 0.05, true);
        let p = build(&g, &w, &ProxyOptions::default()).unwrap();
        assert_watertight(&p);
        assert_weights(&p);
        // No inner shell: every vertex is outside the splats, within about 1.2 sigma
        // (the half-peak offset of the shell's radial profile) plus a fraction of a voxel.
        let radii: Vec<f32> = p
            .positions
            .iter()
            .map(|v| Vec3::from(*v).length())
            .collect();
        let min = radii.iter().copied().fold(f32::INFINITY, f32::min);
        let max = radii.iter().copied().fold(0.0f32, f32::max);
        assert!(min > 1.0, "inner surface present: vertex at radius {min}");
        let want = 1.0 + 1.18 * (0.05f32.powi(2) + 0.25 * p.voxel * p.voxel).sqrt();
        assert!(
            (max - want).abs() < 0.5 * p.voxel && (min - want).abs() < 0.5 * p.voxel,
            "radii in [{min}, {max}], expected {want} (voxel {})",
            p.voxel
        );
    }

    #[test]
    fn budget_coarsens_the_surface() {
        let (g, w) = ball(1.0, 0.1, 0.1, false);
        let fine = build(&g, &w, &ProxyOptions::default()).unwrap();
        let opt = ProxyOptions {
            budget: fine.faces.len() / 4,
            ..ProxyOptions::default()
        };
        let coarse = build(&g, &w, &opt).unwrap();
        assert!(coarse.faces.len() <= opt.budget && coarse.voxel > fine.voxel);
        assert_watertight(&coarse);
    }

    #[test]
    fn weights_come_from_the_nearest_gaussians() {
        let (g, w) = ball(1.0, 0.1, 0.1, false);
        let p = build(&g, &w, &ProxyOptions::default()).unwrap();
        for (i, v) in p.positions.iter().enumerate() {
            let top: f32 = p.weights.slots(i).filter(|s| s.0 == 1).map(|s| s.1).sum();
            if v[2] > 0.8 {
                assert!(top > 0.95, "vertex {v:?} has joint-1 weight {top}");
            }
            if v[2] < -0.8 {
                assert!(top < 0.05, "vertex {v:?} has joint-1 weight {top}");
            }
        }
    }

    #[test]
    fn nearest_matches_brute_force() {
        let (g, _) = ball(1.0, 0.2, 0.1, false);
        let index = PointGrid::new(&g.positions);
        for q in [
            Vec3::ZERO,
            Vec3::new(0.3, -0.7, 0.2),
            Vec3::new(3.0, 0.0, -2.0),
        ] {
            let got = index.nearest(q, 5);
            let mut all: Vec<f32> = g
                .positions
                .iter()
                .map(|p| q.distance_squared(Vec3::from(*p)))
                .collect();
            all.sort_by(f32::total_cmp);
            let got: Vec<f32> = got.iter().map(|x| x.1).collect();
            assert_eq!(got, all[..5].to_vec());
        }
    }

    #[test]
    fn degenerate_inputs_are_refused() {
        let (mut g, w) = ball(1.0, 0.2, 0.1, false);
        assert!(matches!(
            build(
                &g,
                &SparseWeights {
                    k: 2,
                    joints: vec![],
                    weights: vec![]
                },
                &ProxyOptions::default()
            ),
            Err(ProxyError::Rows { .. })
        ));
        let tiny = ProxyOptions {
            budget: 4,
            ..ProxyOptions::default()
        };
        assert!(matches!(build(&g, &w, &tiny), Err(ProxyError::Budget(4))));
        g.opacity_logits
            .iter_mut()
            .for_each(|o| *o = f32::NEG_INFINITY);
        assert!(matches!(
            build(&g, &w, &ProxyOptions::default()),
            Err(ProxyError::EmptyField)
        ));
    }
}
