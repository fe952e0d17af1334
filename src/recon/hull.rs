//! Visual hull carving: a voxel is kept when its centre projects inside the (dilated)
//! silhouette in enough views. A moving object seen by a moving camera has no exact hull
//! (each view shows another pose), so `min_fraction` below 1 keeps the voxels that most
//! views agree on; 1 is the classical hull of a static object.

use super::project::Projector;
use super::silhouette::Mask;
use crate::scene::Camera;
use rayon::prelude::*;

/// Why a hull could not be carved.
#[derive(Debug, thiserror::Error)]
pub enum HullError {
    /// Mask and camera lists disagree.
    #[error("{masks} masks for {cameras} cameras")]
    Count {
        /// Masks given.
        masks: usize,
        /// Cameras given.
        cameras: usize,
    },
    /// A mask has another size than its camera's image.
    #[error("view {view}: mask is {mw}x{mh} but the camera's image is {cw}x{ch}")]
    Size {
        /// The view.
        view: usize,
        /// Mask width.
        mw: usize,
        /// Mask height.
        mh: usize,
        /// Camera width.
        cw: u32,
        /// Camera height.
        ch: u32,
    },
    /// No voxel survives: the silhouettes and cameras do not agree on any region.
    #[error("the silhouettes of {views} views share no region in space (check the cameras and alpha masks)")]
    Empty {
        /// Views used.
        views: usize,
    },
}

/// Carving settings.
#[derive(Clone, Debug)]
pub struct HullConfig {
    /// Voxels along the longest side of the object's box.
    pub resolution: usize,
    /// Fraction of views (that see the voxel) whose silhouette must contain it.
    pub min_fraction: f32,
    /// Silhouette dilation in pixels before carving (keeps thin parts and edge voxels).
    pub dilate: usize,
}

impl Default for HullConfig {
    fn default() -> Self {
        HullConfig {
            resolution: 64,
            min_fraction: 0.9,
            dilate: 1,
        }
    }
}

/// A carved voxel grid.
#[derive(Clone, Debug)]
pub struct Hull {
    /// Corner of voxel (0, 0, 0).
    pub origin: [f32; 3],
    /// Edge length of a voxel.
    pub voxel: f32,
    /// Voxels per axis.
    pub dims: [usize; 3],
    /// Occupancy, x fastest.
    pub occupied: Vec<bool>,
}

impl Hull {
    fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.dims[1] + j) * self.dims[0] + i
    }
    /// Centre of voxel (i, j, k).
    pub fn centre(&self, i: usize, j: usize, k: usize) -> [f32; 3] {
        [
            self.origin[0] + (i as f32 + 0.5) * self.voxel,
            self.origin[1] + (j as f32 + 0.5) * self.voxel,
            self.origin[2] + (k as f32 + 0.5) * self.voxel,
        ]
    }
    /// Centres of all occupied voxels.
    pub fn points(&self) -> Vec<[f32; 3]> {
        self.collect(|_, _, _| true)
    }
    /// Centres of occupied voxels with at least one empty (or out-of-grid) 6-neighbour.
    pub fn surface_points(&self) -> Vec<[f32; 3]> {
        self.collect(|i, j, k| {
            let d = self.dims;
            let free = |a: i64, b: i64, c: i64| {
                a < 0
                    || b < 0
                    || c < 0
                    || a >= d[0] as i64
                    || b >= d[1] as i64
                    || c >= d[2] as i64
                    || !self.occupied[self.index(a as usize, b as usize, c as usize)]
            };
            let (i, j, k) = (i as i64, j as i64, k as i64);
            free(i - 1, j, k)
                || free(i + 1, j, k)
                || free(i, j - 1, k)
                || free(i, j + 1, k)
                || free(i, j, k - 1)
                || free(i, j, k + 1)
        })
    }
    fn collect(&self, keep: impl Fn(usize, usize, usize) -> bool) -> Vec<[f32; 3]> {
        let mut out = Vec::new();
        for k in 0..self.dims[2] {
            for j in 0..self.dims[1] {
                for i in 0..self.dims[0] {
                    if self.occupied[self.index(i, j, k)] && keep(i, j, k) {
                        out.push(self.centre(i, j, k));
                    }
                }
            }
        }
        out
    }
}

/// Grows a mask by `r` pixels (square structuring element).
pub fn dilate(mask: &Mask, r: usize) -> Mask {
    if r == 0 {
        return mask.clone();
    }
    let r = r as i64;
    Mask::from_fn(mask.width, mask.height, |x, y| {
        (-r..=r).any(|dy| (-r..=r).any(|dx| mask.get(x as i64 + dx, y as i64 + dy)))
    })
}

/// The point nearest to all optical axes (least squares), and the distance from it to the
/// nearest camera; None when the axes are (nearly) parallel.
fn axes_meeting_point(projs: &[Camera]) -> Option<(glam::DVec3, f64)> {
    let mut a = glam::DMat3::ZERO;
    let mut b = glam::DVec3::ZERO;
    for c in projs {
        let m = c.cam_to_world.as_dmat4();
        let o = m.w_axis.truncate();
        let d = (-m.z_axis.truncate()).normalize_or_zero();
        let p = glam::DMat3::IDENTITY - glam::DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        a += p;
        b += p * o;
    }
    if a.determinant().abs() < 1e-9 * (projs.len() as f64).powi(3) {
        return None;
    }
    let x = a.inverse() * b;
    let r = projs
        .iter()
        .map(|c| (c.cam_to_world.as_dmat4().w_axis.truncate() - x).length())
        .fold(f64::INFINITY, f64::min);
    x.is_finite().then_some((x, r))
}

fn carve(
    projs: &[Projector],
    masks: &[Mask],
    lo: [f32; 3],
    voxel: f32,
    dims: [usize; 3],
    min_fraction: f32,
) -> Hull {
    let mut hull = Hull {
        origin: lo,
        voxel,
        dims,
        occupied: vec![false; dims[0] * dims[1] * dims[2]],
    };
    let h = &hull;
    let occ: Vec<bool> = (0..h.occupied.len())
        .into_par_iter()
        .map(|idx| {
            let i = idx % dims[0];
            let j = (idx / dims[0]) % dims[1];
            let k = idx / (dims[0] * dims[1]);
            let p = h.centre(i, j, k);
            let (mut seen, mut inside) = (0usize, 0usize);
            for (pr, m) in projs.iter().zip(masks) {
                let (uv, depth) = pr.project(p);
                if !(depth > 0.0) || !pr.inside(uv) {
                    continue;
                }
                seen += 1;
                if m.get(uv[0] as i64, uv[1] as i64) {
                    inside += 1;
                }
            }
            // A voxel no view sees is unconstrained; keep only what every view agrees to see.
            seen == projs.len() && inside as f32 >= min_fraction * seen as f32
        })
        .collect();
    hull.occupied = occ;
    hull
}

fn occupied_box(h: &Hull) -> Option<([f32; 3], [f32; 3])> {
    let pts = h.points();
    if pts.is_empty() {
        return None;
    }
    let (lo, hi) = crate::scene::bbox(&pts);
    let pad = h.voxel;
    Some((
        [lo[0] - pad, lo[1] - pad, lo[2] - pad],
        [hi[0] + pad, hi[1] + pad, hi[2] + pad],
    ))
}

/// Carves the hull of `masks` seen by `cameras`: a coarse pass over a box around the
/// optical axes' meeting point finds the object, a fine pass at `resolution` carves it.
pub fn visual_hull(
    cameras: &[Camera],
    masks: &[Mask],
    config: &HullConfig,
) -> Result<Hull, HullError> {
    if cameras.len() != masks.len() {
        return Err(HullError::Count {
            masks: masks.len(),
            cameras: cameras.len(),
        });
    }
    for (v, (c, m)) in cameras.iter().zip(masks).enumerate() {
        if m.width != c.width as usize || m.height != c.height as usize {
            return Err(HullError::Size {
                view: v,
                mw: m.width,
                mh: m.height,
                cw: c.width,
                ch: c.height,
            });
        }
    }
    let empty = HullError::Empty {
        views: cameras.len(),
    };
    if cameras.is_empty() {
        return Err(empty);
    }
    let projs: Vec<Projector> = cameras.iter().map(Projector::new).collect();
    let masks: Vec<Mask> = masks.iter().map(|m| dilate(m, config.dilate)).collect();
    // Centre: where the optical axes meet; for one view or parallel axes, a point in front
    // of the first camera at the distance where its image is about as wide as it is deep.
    let (centre, reach) = axes_meeting_point(cameras).unwrap_or_else(|| {
        let m = cameras[0].cam_to_world.as_dmat4();
        let d = (-m.z_axis.truncate()).normalize_or_zero();
        (m.w_axis.truncate() + 3.0 * d, 3.0)
    });
    let coarse_n = 48usize;
    let half = reach as f32;
    let lo = [
        centre.x as f32 - half,
        centre.y as f32 - half,
        centre.z as f32 - half,
    ];
    let coarse = carve(
        &projs,
        &masks,
        lo,
        2.0 * half / coarse_n as f32,
        [coarse_n; 3],
        config.min_fraction,
    );
    let (lo, hi) = occupied_box(&coarse).ok_or(empty)?;
    let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let voxel = ext.iter().fold(0.0f32, |a, b| a.max(*b)) / config.resolution.max(1) as f32;
    let dims = [0, 1, 2].map(|a| ((ext[a] / voxel).ceil() as usize).max(1));
    let fine = carve(&projs, &masks, lo, voxel, dims, config.min_fraction);
    if fine.occupied.iter().any(|v| *v) {
        Ok(fine)
    } else {
        Err(HullError::Empty {
            views: cameras.len(),
        })
    }
}

/// How well `hull` explains the silhouettes: the mean over the views with a non-empty mask
/// of the fraction of mask pixels covered by the hull's voxels drawn into that view (each
/// voxel as a square as wide as its projection). A hull of a static object covers nearly all
/// of each silhouette; one carved from views of an object that moves too much keeps only a
/// small common core and covers little. 0 when no mask has a pixel.
pub fn silhouette_coverage(hull: &Hull, cameras: &[Camera], masks: &[Mask]) -> f64 {
    let pts = hull.points();
    let per_view: Vec<Option<f64>> = cameras
        .par_iter()
        .zip(masks)
        .map(|(cam, m)| {
            let total = m.count();
            if total == 0 || m.width != cam.width as usize || m.height != cam.height as usize {
                return None;
            }
            let pr = Projector::new(cam);
            let (w, h) = (m.width as i64, m.height as i64);
            let mut drawn = vec![false; m.data.len()];
            for p in &pts {
                let (uv, depth) = pr.project(*p);
                if !(depth > 0.0) || !uv[0].is_finite() || !uv[1].is_finite() {
                    continue;
                }
                let r = (0.5 * pr.fx * hull.voxel / depth).min(w.max(h) as f32) as i64;
                let (u, v) = (uv[0].floor() as i64, uv[1].floor() as i64);
                for y in (v - r).max(0)..=(v + r).min(h - 1) {
                    for x in (u - r).max(0)..=(u + r).min(w - 1) {
                        drawn[(y * w + x) as usize] = true;
                    }
                }
            }
            let hit = m
                .data
                .iter()
                .zip(&drawn)
                .filter(|(a, b)| **a && **b)
                .count();
            Some(hit as f64 / total as f64)
        })
        .collect();
    let seen: Vec<f64> = per_view.into_iter().flatten().collect();
    if seen.is_empty() {
        0.0
    } else {
        seen.iter().sum::<f64>() / seen.len() as f64
    }
}

/// The exact silhouette of a sphere seen by `camera` (ray-sphere tests at pixel centres).
#[cfg(test)]
pub(crate) fn sphere_mask(camera: &Camera, centre: glam::Vec3, r: f32) -> Mask {
    Mask::from_fn(camera.width as usize, camera.height as usize, |x, y| {
        let (u, v) = (x as f32 + 0.5, y as f32 + 0.5);
        let d = glam::Vec3::new(
            (u - camera.cx) / camera.fx,
            -(v - camera.cy) / camera.fy,
            -1.0,
        );
        let dir = camera.cam_to_world.transform_vector3(d).normalize();
        let o = camera.position();
        let t = (centre - o).dot(dir);
        (o + t * dir - centre).length() < r
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// Views of a sphere from three rings of cameras; masks by exact ray-sphere tests at
    /// pixel centres.
    fn sphere_views(centre: Vec3, r: f32) -> (Vec<Camera>, Vec<Mask>) {
        let mut cams = Vec::new();
        for (el, n) in [(-0.9f32, 6), (0.0, 8), (0.9, 6), (1.5, 1)] {
            for a in 0..n {
                let az = a as f32 / n as f32 * std::f32::consts::TAU + el;
                let eye =
                    centre + 4.0 * Vec3::new(el.cos() * az.cos(), el.sin(), el.cos() * az.sin());
                let up = if el.abs() > 1.4 { Vec3::Z } else { Vec3::Y };
                cams.push(Camera::look_at(48, 48, 0.8, eye, centre, up));
            }
        }
        let masks = cams.iter().map(|c| sphere_mask(c, centre, r)).collect();
        (cams, masks)
    }

    #[test]
    fn sphere_hull_contains_the_sphere_and_stays_close() {
        let (c, r) = (Vec3::new(0.2, -0.1, 0.3), 0.8);
        let (cams, masks) = sphere_views(c, r);
        let cfg = HullConfig {
            resolution: 32,
            min_fraction: 1.0,
            dilate: 1,
        };
        let h = visual_hull(&cams, &masks, &cfg).unwrap();
        // Every voxel whose centre is inside the sphere is kept.
        let mut inside = 0;
        for k in 0..h.dims[2] {
            for j in 0..h.dims[1] {
                for i in 0..h.dims[0] {
                    let p = Vec3::from(h.centre(i, j, k));
                    if (p - c).length() < r {
                        inside += 1;
                        assert!(
                            h.occupied[h.index(i, j, k)],
                            "voxel inside the sphere carved"
                        );
                    }
                }
            }
        }
        assert!(inside > 1000, "grid too coarse: {inside}");
        // And every kept voxel is within a few voxels of the sphere.
        let worst = h
            .points()
            .iter()
            .map(|p| (Vec3::from(*p) - c).length() - r)
            .fold(0.0f32, f32::max);
        assert!(
            worst < 3.0 * h.voxel,
            "hull reaches {worst} past the sphere (voxel {})",
            h.voxel
        );
        // Surface points lie near the sphere's surface.
        let s = h.surface_points();
        assert!(!s.is_empty() && s.len() < h.points().len());
        for p in &s {
            let d = (Vec3::from(*p) - c).length() - r;
            assert!(d.abs() < 3.0 * h.voxel, "surface point {d} off the sphere");
        }
    }

    #[test]
    fn disagreeing_inputs_are_errors() {
        let (cams, masks) = sphere_views(Vec3::ZERO, 0.5);
        let cfg = HullConfig::default();
        assert!(matches!(
            visual_hull(&cams[..3], &masks[..2], &cfg),
            Err(HullError::Count { .. })
        ));
        let small = vec![Mask::from_fn(4, 4, |_, _| true); cams.len()];
        assert!(matches!(
            visual_hull(&cams, &small, &cfg),
            Err(HullError::Size { view: 0, .. })
        ));
        let blank = vec![Mask::from_fn(48, 48, |_, _| false); cams.len()];
        let e = visual_hull(&cams, &blank, &cfg).unwrap_err();
        assert!(e.to_string().contains("share no region"), "{e}");
        assert!(matches!(
            visual_hull(&[], &[], &cfg),
            Err(HullError::Empty { .. })
        ));
    }

    #[test]
    fn a_hull_covers_its_own_silhouettes_and_not_those_of_elsewhere() {
        let (cams, masks) = sphere_views(Vec3::ZERO, 0.6);
        let h = visual_hull(&cams, &masks, &HullConfig::default()).unwrap();
        let own = silhouette_coverage(&h, &cams, &masks);
        assert!(own > 0.97, "own silhouettes covered {own}");
        // The same cameras seeing a sphere twice as large: the hull covers about a quarter.
        let (_, big) = sphere_views(Vec3::ZERO, 1.2);
        let c = silhouette_coverage(&h, &cams, &big);
        assert!((0.15..0.45).contains(&c), "larger silhouettes covered {c}");
        // Empty masks have nothing to cover.
        let blank = vec![Mask::from_fn(48, 48, |_, _| false); cams.len()];
        assert_eq!(silhouette_coverage(&h, &cams, &blank), 0.0);
    }

    #[test]
    fn dilation_grows_by_the_radius() {
        let m = Mask::from_fn(9, 9, |x, y| x == 4 && y == 4);
        assert_eq!(dilate(&m, 1).count(), 9);
        assert_eq!(dilate(&m, 2).count(), 25);
        assert_eq!(dilate(&m, 0), m);
    }
}
