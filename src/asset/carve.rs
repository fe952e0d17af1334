//! A proxy mesh carved from the training silhouettes through the rig: a voxel of the rest
//! pose is kept when the rig's skinning carries it inside the object's mask in nearly every
//! training view. It is a visual hull that moves with the motion, so a thin limb that the
//! masks show is kept however few Gaussians it has, where the iso-surface of the opacity
//! field (`proxy::build`) drops sparse parts. Voxels far from every Gaussian are left out, so
//! the hull's phantom volume in concavities no view sees into cannot grow away from the
//! splats, and fragments smaller than a small share of the surface are dropped.

use super::proxy::{solidify, surface_nets, transfer, Grid, PointGrid, Proxy, ProxyError};
use crate::rig::fit::globals;
use crate::rig::Rig;
use crate::scene::Camera;
use glam::{Mat3, Vec3};
use rayon::prelude::*;

/// One training view's silhouette and the rig frame it shows.
#[derive(Clone, Copy, Debug)]
pub struct Silhouette<'a> {
    /// The camera.
    pub camera: &'a Camera,
    /// Coverage per pixel, row-major; the object is alpha > 0.5.
    pub alpha: &'a [f32],
    /// The rig's animation frame at the view's time.
    pub frame: usize,
}

/// Settings of the carved proxy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CarveOptions {
    /// Most triangles.
    pub budget: usize,
    /// Finest grid: most samples along the longest axis.
    pub max_resolution: usize,
    /// Share of the views that must see a voxel inside the mask.
    pub agreement: f32,
    /// Pixels a voxel's projection may miss the mask by (0.5: only pixels in the mask; 1:
    /// their neighbours too).
    pub slack_px: f32,
    /// Most views carved with (an even spread).
    pub max_views: usize,
    /// Fragments with less than this share of the surface's triangles are dropped.
    pub min_part: f32,
}

impl Default for CarveOptions {
    fn default() -> Self {
        CarveOptions {
            budget: 20_000,
            max_resolution: 128,
            agreement: 0.9,
            slack_px: 0.5,
            max_views: 64,
            min_part: 0.01,
        }
    }
}

/// Distance in pixels from each pixel to the nearest object pixel (0 inside), by two
/// chamfer passes (3-4 weights, within 8 % of Euclidean).
fn distance_to_mask(alpha: &[f32], w: usize, h: usize) -> Vec<f32> {
    let big = 1e9f32;
    let mut d: Vec<f32> = alpha
        .iter()
        .map(|&a| if a > 0.5 { 0.0 } else { big })
        .collect();
    let (a, b) = (1.0f32, 4.0 / 3.0);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let mut v = d[i];
            if x > 0 {
                v = v.min(d[i - 1] + a);
            }
            if y > 0 {
                v = v.min(d[i - w] + a);
                if x > 0 {
                    v = v.min(d[i - w - 1] + b);
                }
                if x + 1 < w {
                    v = v.min(d[i - w + 1] + b);
                }
            }
            d[i] = v;
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            let i = y * w + x;
            let mut v = d[i];
            if x + 1 < w {
                v = v.min(d[i + 1] + a);
            }
            if y + 1 < h {
                v = v.min(d[i + w] + a);
                if x + 1 < w {
                    v = v.min(d[i + w + 1] + b);
                }
                if x > 0 {
                    v = v.min(d[i + w - 1] + b);
                }
            }
            d[i] = v;
        }
    }
    d
}

/// A view ready for carving: world-to-camera, intrinsics, the distance field.
struct Prepared {
    rot: Mat3,
    trans: Vec3,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    w: usize,
    h: usize,
    dist: Vec<f32>,
    frame: usize,
}

/// Carves the proxy of `rig` (whose Gaussians give the extent and the weights) from `views`.
pub fn carve(rig: &Rig, views: &[Silhouette], opt: &CarveOptions) -> Result<Proxy, ProxyError> {
    let g = rig.gaussians.as_ref().ok_or(ProxyError::NoGaussians)?;
    if g.is_empty() {
        return Err(ProxyError::NoGaussians);
    }
    if opt.budget < 8 {
        return Err(ProxyError::Budget(opt.budget));
    }
    if views.is_empty() {
        return Err(ProxyError::EmptyField);
    }
    let step = views.len().div_ceil(opt.max_views.max(1)).max(1);
    let prepared: Vec<Prepared> = views
        .par_iter()
        .step_by(step)
        .map(|v| {
            let c = v.camera;
            let w2c = c.world_to_cam();
            Prepared {
                rot: Mat3::from_mat4(w2c),
                trans: w2c.w_axis.truncate(),
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                w: c.width as usize,
                h: c.height as usize,
                dist: distance_to_mask(v.alpha, c.width as usize, c.height as usize),
                frame: v.frame,
            }
        })
        .collect();
    // Bone transforms per animation frame, as 3x4 affines in f32.
    let (bones, _, _, poses) = crate::rig::rig_bones(rig);
    let affines: Vec<Vec<(Mat3, Vec3)>> = poses
        .iter()
        .map(|p| {
            globals(&bones, p)
                .iter()
                .map(|r| {
                    let m = r.affine();
                    (m.matrix3.as_mat3(), m.translation.as_vec3())
                })
                .collect()
        })
        .collect();
    let (lo, hi) = crate::scene::bbox(&g.positions);
    let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
    let longest = (hi - lo).max_element().max(1e-6);
    let index = PointGrid::new(&g.positions);
    let mut sig: Vec<f32> = (0..g.len())
        .map(|i| Vec3::from(g.linear_scale(i)).max_element())
        .collect();
    sig.sort_by(f32::total_cmp);
    let median_sigma = sig[sig.len() / 2];
    // Carve at about one pixel's footprint at the views' median depth (finer says nothing
    // more), within the grid limit; coarser surfaces come from block averages of that one
    // occupancy, so a coarse mesh still sits where the fine hull's boundary is.
    let mut px: Vec<f32> = prepared
        .iter()
        .map(|p| {
            let c = p.rot * (0.5 * (lo + hi)) + p.trans;
            (-c.z).max(1e-6) / p.fx.max(1e-6)
        })
        .collect();
    px.sort_by(f32::total_cmp);
    let pixel = px[px.len() / 2];
    let h = pixel.max(longest / opt.max_resolution.max(8) as f32);
    // The tightest slack that keeps the parts the loosest one sees: a thin limb a pixel
    // wide can erode into pieces under the tight test, but is one part under the loose one.
    let slacks = [opt.slack_px, opt.slack_px + 0.5, opt.slack_px + 1.0];
    let grids = occupancy(
        &affines,
        &prepared,
        rig,
        &index,
        (lo, hi),
        h,
        median_sigma,
        opt,
        &slacks,
    );
    let mut meshes: Vec<Option<(Vec<[f32; 3]>, Vec<[u32; 3]>, f32)>> =
        grids.iter().map(|fine| surface_within(fine, opt)).collect();
    let parts = |m: &Option<(Vec<[f32; 3]>, Vec<[u32; 3]>, f32)>| {
        m.as_ref()
            .map_or(usize::MAX, |(p, f, _)| part_count(p.len(), f))
    };
    let reference = parts(&meshes[slacks.len() - 1]);
    let pick = (0..slacks.len())
        .find(|&i| parts(&meshes[i]) <= reference)
        .unwrap_or(slacks.len() - 1);
    let Some((positions, faces, voxel)) = meshes.swap_remove(pick) else {
        return Err(ProxyError::Budget(opt.budget));
    };
    if faces.is_empty() {
        return Err(ProxyError::EmptyField);
    }
    let weights = transfer(&positions, g, &rig.weights, 8);
    Ok(Proxy {
        positions,
        faces,
        weights,
        voxel,
        iso: 0.5,
    })
}

/// The finest surface of `fine`'s block averages within the triangle budget, fragments
/// dropped: (positions, faces, spacing); None when no coarsening fits.
fn surface_within(fine: &Grid, opt: &CarveOptions) -> Option<(Vec<[f32; 3]>, Vec<[u32; 3]>, f32)> {
    for m in 1..=16usize {
        let mut grid = coarsen(fine, m);
        let inside = solidify(&mut grid, 0.5);
        let (positions, faces, _) = surface_nets(&grid, &inside, 0.5);
        let (positions, faces) = drop_fragments(positions, faces, opt.min_part);
        if faces.len() <= opt.budget {
            return Some((positions, faces, grid.h));
        }
    }
    None
}

/// Block averages of `g` over `m` x `m` x `m` samples (m = 1: a copy), with an empty border
/// so the surface closes inside the grid.
fn coarsen(g: &Grid, m: usize) -> Grid {
    let n = g.n.map(|k| k.div_ceil(m) + 2);
    let mut v = vec![0.0f32; n[0] * n[1] * n[2]];
    let inv = 1.0 / (m * m * m) as f32;
    for k in 0..g.n[2] {
        for j in 0..g.n[1] {
            for i in 0..g.n[0] {
                let x = g.v[g.idx(i, j, k)];
                if x > 0.0 {
                    let (a, b, c) = (i / m + 1, j / m + 1, k / m + 1);
                    v[(c * n[1] + b) * n[0] + a] += x * inv;
                }
            }
        }
    }
    // Sample (1, 1, 1) of the coarse grid is the centre of the first block.
    let h = g.h * m as f32;
    let origin = g.origin + Vec3::splat(0.5 * (m as f32 - 1.0) * g.h) - Vec3::splat(h);
    Grid { origin, h, n, v }
}

/// For each slack (pixels a projection may miss the mask by), 1 where the views agree a
/// voxel of spacing `h` is inside the object, else 0.
#[allow(clippy::too_many_arguments)]
fn occupancy(
    affines: &[Vec<(Mat3, Vec3)>],
    views: &[Prepared],
    rig: &Rig,
    index: &PointGrid,
    (lo, hi): (Vec3, Vec3),
    h: f32,
    median_sigma: f32,
    opt: &CarveOptions,
    slacks: &[f32],
) -> Vec<Grid> {
    let margin = 3usize;
    let origin = lo - Vec3::splat(margin as f32 * h);
    let n = [0, 1, 2].map(|a| ((hi[a] - lo[a]) / h).ceil() as usize + 2 * margin + 1);
    // A voxel farther than this from every Gaussian centre is outside.
    let reach = (3.0 * median_sigma).max(2.0 * h);
    let w = &rig.weights;
    let slab = n[0] * n[1];
    let ns = slacks.len();
    let mut v = vec![0.0f32; slab * n[2] * ns];
    v.par_chunks_mut(slab * ns)
        .enumerate()
        .for_each(|(k, out)| {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    let x = origin + h * Vec3::new(i as f32, j as f32, k as f32);
                    let near = index.nearest(x, 4);
                    let Some(&(first, d2)) = near.first() else {
                        continue;
                    };
                    if d2.sqrt() > reach {
                        continue;
                    }
                    // The voxel moves like its nearest Gaussians.
                    let mut slots: Vec<(u32, f32)> = Vec::with_capacity(8);
                    let scale = near.last().map_or(1.0, |n| n.1).max(1e-12);
                    for &(gi, dd) in &near {
                        let wi = 1.0 / (dd + 1e-4 * scale);
                        for (b, wb) in w.slots(gi) {
                            if wb > 0.0 {
                                match slots.iter_mut().find(|e| e.0 == b as u32) {
                                    Some(e) => e.1 += wi * wb,
                                    None => slots.push((b as u32, wi * wb)),
                                }
                            }
                        }
                    }
                    let total: f32 = slots.iter().map(|e| e.1).sum();
                    if !(total > 0.0) {
                        slots = vec![(w.slots(first).next().map_or(0, |s| s.0) as u32, 1.0)];
                    } else {
                        for e in &mut slots {
                            e.1 /= total;
                        }
                    }
                    let mut seen = 0u32;
                    let mut inside = [0u32; 4];
                    for p in views {
                        let a = &affines[p.frame.min(affines.len() - 1)];
                        let mut y = Vec3::ZERO;
                        for &(b, wb) in &slots {
                            let (m, t) = a[b as usize];
                            y += wb * (m * x + t);
                        }
                        let c = p.rot * y + p.trans;
                        let depth = -c.z;
                        if !(depth > 1e-6) {
                            continue;
                        }
                        let u = p.cx + p.fx * c.x / depth;
                        let vv = p.cy - p.fy * c.y / depth;
                        if !(u >= 0.0 && vv >= 0.0 && (u as usize) < p.w && (vv as usize) < p.h) {
                            continue;
                        }
                        seen += 1;
                        let d = p.dist[vv as usize * p.w + u as usize];
                        for (c, s) in inside.iter_mut().zip(slacks) {
                            if d <= *s {
                                *c += 1;
                            }
                        }
                    }
                    for (si, c) in inside.iter().take(ns).enumerate() {
                        if seen > 0 && *c as f32 >= opt.agreement * seen as f32 {
                            out[si * slab + j * n[0] + i] = 1.0;
                        }
                    }
                }
            }
        });
    // Planes were interleaved per z slab; gather each slack's grid.
    (0..ns)
        .map(|si| {
            let mut g = vec![0.0f32; slab * n[2]];
            for k in 0..n[2] {
                let src = &v[(k * ns + si) * slab..(k * ns + si + 1) * slab];
                g[k * slab..(k + 1) * slab].copy_from_slice(src);
            }
            Grid { origin, h, n, v: g }
        })
        .collect()
}

/// Drops connected parts with fewer than `min_part` of the faces, and the vertices only
/// they used.
fn drop_fragments(
    positions: Vec<[f32; 3]>,
    faces: Vec<[u32; 3]>,
    min_part: f32,
) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let parts = components(positions.len(), &faces);
    let count = parts.iter().copied().max().map_or(0, |m| m + 1);
    let mut size = vec![0usize; count];
    for f in &faces {
        size[parts[f[0] as usize]] += 1;
    }
    let keep_part: Vec<bool> = size
        .iter()
        .map(|&s| s as f32 >= min_part * faces.len() as f32)
        .collect();
    let mut remap = vec![u32::MAX; positions.len()];
    let mut out_p = Vec::new();
    let mut out_f = Vec::new();
    for f in &faces {
        if !keep_part[parts[f[0] as usize]] {
            continue;
        }
        out_f.push(f.map(|v| {
            if remap[v as usize] == u32::MAX {
                remap[v as usize] = out_p.len() as u32;
                out_p.push(positions[v as usize]);
            }
            remap[v as usize]
        }));
    }
    (out_p, out_f)
}

/// The connected part of each vertex (union-find over the faces' edges).
pub fn components(vertices: usize, faces: &[[u32; 3]]) -> Vec<usize> {
    let mut parent: Vec<usize> = (0..vertices).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for f in faces {
        for e in 0..3 {
            let (a, b) = (
                find(&mut parent, f[e] as usize),
                find(&mut parent, f[(e + 1) % 3] as usize),
            );
            if a != b {
                parent[a] = b;
            }
        }
    }
    let mut label = vec![usize::MAX; vertices];
    let mut next = 0;
    (0..vertices)
        .map(|v| {
            let r = find(&mut parent, v);
            if label[r] == usize::MAX {
                label[r] = next;
                next += 1;
            }
            label[r]
        })
        .collect()
}

/// Connected parts of a mesh (each a set of faces sharing edges or vertices).
pub fn part_count(vertices: usize, faces: &[[u32; 3]]) -> usize {
    let labels = components(vertices, faces);
    let mut used: Vec<usize> = faces.iter().map(|f| labels[f[0] as usize]).collect();
    used.sort_unstable();
    used.dedup();
    used.len()
}
