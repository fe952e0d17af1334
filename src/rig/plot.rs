//! Pictures of a rig: a tiny software plotter (points, lines, dots) writing PNG. Views are
//! orthographic onto the two axes along which the rest points spread most.

use super::fit::{globals, Pose};
use super::{rig_bones, Rig};
use crate::io::{write_atomic, IoError};
use glam::DVec3;
use std::path::Path;

/// An RGB canvas with a world-to-pixel mapping.
pub struct Canvas {
    w: u32,
    h: u32,
    px: Vec<[u8; 3]>,
}

impl Canvas {
    /// A white canvas.
    pub fn new(w: u32, h: u32) -> Canvas {
        Canvas {
            w,
            h,
            px: vec![[255, 255, 255]; (w * h) as usize],
        }
    }
    /// Sets one pixel (ignored outside).
    pub fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < self.w && (y as u32) < self.h {
            self.px[(y as u32 * self.w + x as u32) as usize] = c;
        }
    }
    /// A filled square dot of radius r.
    pub fn dot(&mut self, x: f64, y: f64, r: i64, c: [u8; 3]) {
        for dy in -r..=r {
            for dx in -r..=r {
                self.put(x.round() as i64 + dx, y.round() as i64 + dy, c);
            }
        }
    }
    /// A line of width about 2 pixels.
    pub fn line(&mut self, a: (f64, f64), b: (f64, f64), c: [u8; 3]) {
        let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            self.dot(a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t, 1, c);
        }
    }
    /// Encodes and writes the canvas as PNG.
    pub fn save(&self, path: &Path) -> Result<(), IoError> {
        let img = image::RgbImage::from_fn(self.w, self.h, |x, y| {
            image::Rgb(self.px[(y * self.w + x) as usize])
        });
        let mut bytes = Vec::new();
        img.write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| IoError::format(path, "png", e.to_string()))?;
        write_atomic(path, &bytes)
    }
}

/// Maps world points to pixels of a panel: the two widest axes of `pts`, y up.
pub struct View {
    axes: (usize, usize),
    lo: (f64, f64),
    scale: f64,
    origin: (f64, f64),
    size: f64,
}

impl View {
    /// A view fitting `pts` into a square panel of `size` pixels at `origin`.
    pub fn fit(pts: &[DVec3], origin: (f64, f64), size: f64) -> View {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for p in pts {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        let ext = (hi - lo).max(DVec3::splat(1e-12));
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| ext[b].total_cmp(&ext[a]));
        // Prefer y as the vertical axis when it is among the two widest (upright figures).
        let (ax, ay) = if order[0] == 1 || order[1] == 1 {
            (if order[0] == 1 { order[1] } else { order[0] }, 1)
        } else {
            (order[0], order[1])
        };
        let scale = 0.9 * size / ext[ax].max(ext[ay]);
        View {
            axes: (ax, ay),
            lo: (lo[ax], lo[ay]),
            scale,
            origin,
            size,
        }
    }
    /// Pixel coordinates of a world point.
    pub fn px(&self, p: DVec3) -> (f64, f64) {
        let m = 0.05 * self.size;
        (
            self.origin.0 + m + (p[self.axes.0] - self.lo.0) * self.scale,
            self.origin.1 + self.size - m - (p[self.axes.1] - self.lo.1) * self.scale,
        )
    }
}

/// A distinct colour per bone.
pub fn palette(j: usize) -> [f64; 3] {
    let h = (j as f64 * 0.618_033_988_75).fract();
    let (r, g, b) = hsv(h, 0.75, 0.9);
    [r, g, b]
}

fn hsv(h: f64, s: f64, v: f64) -> (f64, f64, f64) {
    let i = (h * 6.0).floor();
    let f = h * 6.0 - i;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - f * s), v * (1.0 - (1.0 - f) * s));
    match i as i64 % 6 {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    }
}

fn rgb(c: [f64; 3]) -> [u8; 3] {
    [
        (c[0] * 255.0).clamp(0.0, 255.0) as u8,
        (c[1] * 255.0).clamp(0.0, 255.0) as u8,
        (c[2] * 255.0).clamp(0.0, 255.0) as u8,
    ]
}

/// Draws posed points (coloured by weights or grey) and the posed skeleton into a panel.
fn panel(c: &mut Canvas, view: &View, rig: &Rig, pose: &Pose, coloured: bool) {
    let (b, rest, w, _) = rig_bones(rig);
    let g = globals(&b, pose);
    let step = (rest.len() / 20000).max(1);
    for i in (0..rest.len()).step_by(step) {
        let p = w.skin(i, rest[i], &g);
        let col = if coloured {
            let mut acc = [0.0; 3];
            for s in 0..w.k {
                let (bj, wv) = (w.bone[i * w.k + s] as usize, w.w[i * w.k + s]);
                let pc = palette(bj);
                for a in 0..3 {
                    acc[a] += wv * pc[a];
                }
            }
            rgb(acc)
        } else {
            [170, 170, 170]
        };
        let (x, y) = view.px(p);
        c.dot(x, y, 1, col);
    }
    const SLIDE: [u8; 3] = [240, 140, 0];
    let joints: Vec<DVec3> = (0..b.len()).map(|j| g[j].apply(b.joints[j])).collect();
    for (j, p) in b.parents.iter().enumerate() {
        if let Some(p) = p {
            // A sliding bone's head leaves its parent joint: the slide is drawn in orange.
            let head = g[j].apply(b.pivot(j));
            if b.slides(j) {
                c.line(view.px(joints[*p]), view.px(head), SLIDE);
            }
            c.line(view.px(head), view.px(joints[j]), [200, 30, 30]);
        }
    }
    for (j, q) in joints.iter().enumerate() {
        let (x, y) = view.px(*q);
        c.dot(
            x,
            y,
            if j == 0 { 4 } else { 3 },
            if j == 0 { [20, 20, 200] } else { [20, 20, 20] },
        );
    }
    // The head of a sliding bone (its joint node on export) is what slides.
    for j in (0..b.len()).filter(|&j| b.slides(j)) {
        let (x, y) = view.px(g[j].apply(b.pivot(j)));
        c.dot(x, y, 4, SLIDE);
    }
}

/// Writes skeleton.png (skeleton over the rest points), weights.png (weights as colours)
/// and poses.png (four frames across the clip) into `dir`.
pub fn write_pictures(rig: &Rig, dir: &Path) -> Result<(), IoError> {
    let (_, rest, _, poses) = rig_bones(rig);
    let rest_pose = Pose::identity(rig.skeleton.len());
    let size = 512.0;
    let view = View::fit(&rest, (0.0, 0.0), size);
    let mut c = Canvas::new(size as u32, size as u32);
    panel(&mut c, &view, rig, &rest_pose, false);
    c.save(&dir.join("skeleton.png"))?;
    let mut c = Canvas::new(size as u32, size as u32);
    panel(&mut c, &view, rig, &rest_pose, true);
    c.save(&dir.join("weights.png"))?;
    let t = poses.len();
    let picks: Vec<usize> = if t == 0 {
        vec![]
    } else {
        (0..4).map(|s| s * (t - 1) / 3).collect()
    };
    let panel_size = 384.0;
    let mut c = Canvas::new(
        (panel_size as usize * picks.len().max(1)) as u32,
        panel_size as u32,
    );
    // One shared view across the frames so motion is visible.
    let (b, _, w, _) = rig_bones(rig);
    let mut all_pts = Vec::new();
    for &f in &picks {
        let g = globals(&b, &poses[f]);
        all_pts.extend(
            (0..rest.len())
                .step_by((rest.len() / 2000).max(1))
                .map(|i| w.skin(i, rest[i], &g)),
        );
    }
    for (k, &f) in picks.iter().enumerate() {
        let v = View::fit(&all_pts, (k as f64 * panel_size, 0.0), panel_size);
        panel(&mut c, &v, rig, &poses[f], true);
    }
    c.save(&dir.join("poses.png"))
}
