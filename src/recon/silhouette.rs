//! 2D skeletons of silhouettes and the projection loss that pulls nodes onto them.
//!
//! The skeleton is the Zhang-Suen thinning of the binary mask (pixels outside the image
//! count as background). The loss is the two-sided chamfer distance (L1 of Euclidean
//! pixel distances, each side averaged) between projected points and skeleton pixels.
//! Pixel (x, y) has its centre at (x + 0.5, y + 0.5), the convention of `Camera::project`.

/// A binary image, row-major, `true` = inside.
#[derive(Clone, Debug, PartialEq)]
pub struct Mask {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// width x height flags.
    pub data: Vec<bool>,
}

impl Mask {
    /// A mask from a predicate over pixels.
    pub fn from_fn(width: usize, height: usize, f: impl Fn(usize, usize) -> bool) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y));
            }
        }
        Mask {
            width,
            height,
            data,
        }
    }
    /// Whether (x, y) is inside; false outside the image.
    pub fn get(&self, x: i64, y: i64) -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < self.width
            && (y as usize) < self.height
            && self.data[y as usize * self.width + x as usize]
    }
    /// Number of pixels set.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|v| **v).count()
    }
}

/// Zhang-Suen thinning: a skeleton one pixel wide that keeps the mask's connectivity.
pub fn thin(mask: &Mask) -> Mask {
    let mut m = mask.clone();
    let (w, h) = (m.width as i64, m.height as i64);
    let mut remove = Vec::new();
    loop {
        let mut changed = false;
        for pass in 0..2 {
            remove.clear();
            for y in 0..h {
                for x in 0..w {
                    if !m.get(x, y) {
                        continue;
                    }
                    // Neighbours P2..P9 clockwise from north.
                    let p = [
                        m.get(x, y - 1),
                        m.get(x + 1, y - 1),
                        m.get(x + 1, y),
                        m.get(x + 1, y + 1),
                        m.get(x, y + 1),
                        m.get(x - 1, y + 1),
                        m.get(x - 1, y),
                        m.get(x - 1, y - 1),
                    ];
                    let b = p.iter().filter(|v| **v).count();
                    if !(2..=6).contains(&b) {
                        continue;
                    }
                    let a = (0..8).filter(|&i| !p[i] && p[(i + 1) % 8]).count();
                    if a != 1 {
                        continue;
                    }
                    let (n, e, s, wst) = (p[0], p[2], p[4], p[6]);
                    // Zhang-Suen's two sub-iterations, written as the paper states them.
                    #[allow(clippy::nonminimal_bool)]
                    let ok = if pass == 0 {
                        !(n && e && s) && !(e && s && wst)
                    } else {
                        !(n && e && wst) && !(n && s && wst)
                    };
                    if ok {
                        remove.push((y * w + x) as usize);
                    }
                }
            }
            changed |= !remove.is_empty();
            for &i in &remove {
                m.data[i] = false;
            }
        }
        if !changed {
            return m;
        }
    }
}

/// Pixel centres of a mask's set pixels.
pub fn pixel_centres(mask: &Mask) -> Vec<[f32; 2]> {
    let mut out = Vec::new();
    for y in 0..mask.height {
        for x in 0..mask.width {
            if mask.data[y * mask.width + x] {
                out.push([x as f32 + 0.5, y as f32 + 0.5]);
            }
        }
    }
    out
}

/// For every pixel, the index (y * width + x) of the nearest set pixel of `mask`
/// (exact Euclidean feature transform, Felzenszwalb-Huttenlocher); None when `mask` is empty.
pub fn nearest_set_pixel(mask: &Mask) -> Option<Vec<u32>> {
    let (w, h) = (mask.width, mask.height);
    if !mask.data.iter().any(|v| *v) {
        return None;
    }
    // Columns: nearest set row per pixel (1D exact), then rows with parabolas.
    let mut col_d = vec![f64::INFINITY; w * h];
    let mut col_y = vec![0u32; w * h];
    for x in 0..w {
        let sites: Vec<usize> = (0..h).filter(|&y| mask.data[y * w + x]).collect();
        if sites.is_empty() {
            continue;
        }
        let mut k = 0;
        for y in 0..h {
            while k + 1 < sites.len() && sites[k + 1].abs_diff(y) <= sites[k].abs_diff(y) {
                k += 1;
            }
            let d = sites[k].abs_diff(y) as f64;
            col_d[y * w + x] = d * d;
            col_y[y * w + x] = sites[k] as u32;
        }
    }
    let mut out = vec![0u32; w * h];
    let mut v = vec![0usize; w];
    let mut z = vec![0f64; w + 1];
    for y in 0..h {
        let f = |q: usize| col_d[y * w + q];
        let finite: Vec<usize> = (0..w).filter(|&q| f(q).is_finite()).collect();
        if finite.is_empty() {
            continue;
        }
        // Lower envelope of parabolas rooted at the columns that have a site.
        let mut k = 0usize;
        v[0] = finite[0];
        z[0] = f64::NEG_INFINITY;
        z[1] = f64::INFINITY;
        let inter = |q: usize, p: usize| {
            ((f(q) + (q * q) as f64) - (f(p) + (p * p) as f64)) / (2.0 * q as f64 - 2.0 * p as f64)
        };
        for &q in &finite[1..] {
            // z[0] = -inf stops the loop at k = 0.
            let mut s = inter(q, v[k]);
            while s <= z[k] {
                k -= 1;
                s = inter(q, v[k]);
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
        }
        let mut k = 0usize;
        for q in 0..w {
            while z[k + 1] < q as f64 {
                k += 1;
            }
            let p = v[k];
            out[y * w + q] = col_y[y * w + p] * w as u32 + p as u32;
        }
    }
    Some(out)
}

/// A frame's 2D skeleton, ready for chamfer queries.
#[derive(Clone, Debug)]
pub struct Skeleton2d {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Centres of the skeleton pixels.
    pub pixels: Vec<[f32; 2]>,
    /// Nearest skeleton pixel (index into the image) for every image pixel.
    nearest: Vec<u32>,
}

impl Skeleton2d {
    /// Thins `silhouette` and precomputes its feature transform; None for an empty silhouette.
    pub fn from_silhouette(silhouette: &Mask) -> Option<Self> {
        let sk = thin(silhouette);
        let nearest = nearest_set_pixel(&sk)?;
        Some(Skeleton2d {
            width: sk.width,
            height: sk.height,
            pixels: pixel_centres(&sk),
            nearest,
        })
    }

    /// Centre of the skeleton pixel nearest to the pixel containing `q` (clamped to the image).
    fn nearest_to(&self, q: [f32; 2]) -> [f32; 2] {
        let x = (q[0].floor().max(0.0) as usize).min(self.width - 1);
        let y = (q[1].floor().max(0.0) as usize).min(self.height - 1);
        let i = self.nearest[y * self.width + x] as usize;
        [(i % self.width) as f32 + 0.5, (i / self.width) as f32 + 0.5]
    }

    /// Two-sided chamfer distance to `points` (non-finite points are ignored) and its
    /// gradient with respect to each point.
    pub fn chamfer(&self, points: &[[f32; 2]]) -> (f32, Vec<[f32; 2]>) {
        let mut grad = vec![[0.0f32; 2]; points.len()];
        let valid: Vec<usize> = (0..points.len())
            .filter(|&j| points[j][0].is_finite() && points[j][1].is_finite())
            .collect();
        if valid.is_empty() || self.pixels.is_empty() {
            return (0.0, grad);
        }
        let dist = |a: [f32; 2], b: [f32; 2]| -> (f32, [f32; 2]) {
            let d = [a[0] - b[0], a[1] - b[1]];
            let n = (d[0] * d[0] + d[1] * d[1]).sqrt();
            if n > 1e-9 {
                (n, [d[0] / n, d[1] / n])
            } else {
                (0.0, [0.0, 0.0])
            }
        };
        let np = valid.len() as f32;
        let mut loss = 0.0f64;
        for &j in &valid {
            let s = self.nearest_to(points[j]);
            let (d, g) = dist(points[j], s);
            loss += (d / np) as f64;
            grad[j][0] += g[0] / np;
            grad[j][1] += g[1] / np;
        }
        // Skeleton side: brute force, the node count is small (hundreds).
        let ns = self.pixels.len() as f32;
        for s in &self.pixels {
            let mut best = (f32::INFINITY, 0usize);
            for &j in &valid {
                let d = (points[j][0] - s[0]).powi(2) + (points[j][1] - s[1]).powi(2);
                if d < best.0 {
                    best = (d, j);
                }
            }
            let (d, g) = dist(points[best.1], *s);
            loss += (d / ns) as f64;
            grad[best.1][0] += g[0] / ns;
            grad[best.1][1] += g[1] / ns;
        }
        (loss as f32, grad)
    }
}

/// The adaptive per-frame projection weight of METHOD.md:
/// `w_t = base * exp(-L_t^2 / (2 sigma^2))` with `sigma = median(L) / 2` over the frames'
/// latest chamfer values, so frames whose thinning disagrees with the 3D skeleton count less.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdaptiveWeight {
    /// Latest chamfer value per frame (None until the frame was seen).
    pub last: Vec<Option<f32>>,
}

impl AdaptiveWeight {
    /// Tracking for `frames` frames.
    pub fn new(frames: usize) -> Self {
        AdaptiveWeight {
            last: vec![None; frames],
        }
    }
    /// Records frame `t`'s latest chamfer value.
    pub fn record(&mut self, t: usize, value: f32) {
        if value.is_finite() {
            self.last[t] = Some(value);
        }
    }
    /// Weight of frame `t`: `base` until the frame and a median are known.
    pub fn weight(&self, t: usize, base: f32) -> f32 {
        let mut seen: Vec<f32> = self.last.iter().flatten().copied().collect();
        let Some(lt) = self.last[t] else {
            return base;
        };
        seen.sort_by(f32::total_cmp);
        let median = seen[seen.len() / 2];
        let sigma = median / 2.0;
        if sigma <= 1e-6 {
            return base;
        }
        base * (-lt * lt / (2.0 * sigma * sigma)).exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn neighbours(m: &Mask, x: i64, y: i64) -> usize {
        let mut c = 0;
        for dy in -1..=1 {
            for dx in -1..=1 {
                if (dx, dy) != (0, 0) && m.get(x + dx, y + dy) {
                    c += 1;
                }
            }
        }
        c
    }

    /// Number of 8-connected components of the set pixels.
    fn components(m: &Mask) -> usize {
        let mut seen = vec![false; m.data.len()];
        let mut count = 0;
        for start in 0..m.data.len() {
            if !m.data[start] || seen[start] {
                continue;
            }
            count += 1;
            let mut stack = vec![start];
            seen[start] = true;
            while let Some(i) = stack.pop() {
                let (x, y) = ((i % m.width) as i64, (i / m.width) as i64);
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        if m.get(x + dx, y + dy) {
                            let j = (y + dy) as usize * m.width + (x + dx) as usize;
                            if !seen[j] {
                                seen[j] = true;
                                stack.push(j);
                            }
                        }
                    }
                }
            }
        }
        count
    }

    #[test]
    fn rectangle_thins_to_its_midline() {
        // 40 x 9 bar from x = 5..45, y = 10..19: midline y = 14.
        let m = Mask::from_fn(50, 30, |x, y| (5..45).contains(&x) && (10..19).contains(&y));
        let s = thin(&m);
        assert!(s.count() > 25, "skeleton too short: {}", s.count());
        for y in 0..30 {
            for x in 0..50 {
                if s.data[y * 50 + x] {
                    assert!(m.data[y * 50 + x], "skeleton leaves the mask");
                    // Along the bar the skeleton is the midline; the ends may bend.
                    if (12..38).contains(&x) {
                        assert!(
                            (y as i64 - 14).abs() <= 1,
                            "pixel ({x},{y}) off the midline"
                        );
                    }
                }
            }
        }
        assert_eq!(components(&s), 1);
    }

    #[test]
    fn skeleton_is_one_pixel_wide() {
        let m = Mask::from_fn(40, 40, |x, y| {
            let (dx, dy) = (x as f32 - 20.0, y as f32 - 20.0);
            dx * dx + dy * dy < 15.0 * 15.0
        });
        let s = thin(&m);
        // No 2x2 block of skeleton pixels.
        for y in 0..39 {
            for x in 0..39 {
                let b = [(x, y), (x + 1, y), (x, y + 1), (x + 1, y + 1)]
                    .iter()
                    .all(|&(a, b)| s.data[b * 40 + a]);
                assert!(!b, "2x2 block at ({x},{y})");
            }
        }
    }

    #[test]
    fn disk_thins_to_a_small_set_near_the_centre() {
        let m = Mask::from_fn(41, 41, |x, y| {
            let (dx, dy) = (x as f32 - 20.0, y as f32 - 20.0);
            dx * dx + dy * dy <= 12.0 * 12.0
        });
        let s = thin(&m);
        assert!(
            s.count() >= 1 && s.count() <= 6,
            "disk skeleton has {} pixels",
            s.count()
        );
        for p in pixel_centres(&s) {
            assert!(
                (p[0] - 20.5).abs() <= 3.0 && (p[1] - 20.5).abs() <= 3.0,
                "{p:?}"
            );
        }
    }

    #[test]
    fn l_shape_keeps_both_arms_connected() {
        // Vertical arm x 5..12, y 5..40; horizontal arm x 5..40, y 33..40.
        let m = Mask::from_fn(45, 45, |x, y| {
            ((5..12).contains(&x) && (5..40).contains(&y))
                || ((5..40).contains(&x) && (33..40).contains(&y))
        });
        let s = thin(&m);
        assert_eq!(components(&s), 1);
        let px = pixel_centres(&s);
        assert!(
            px.iter().any(|p| p[1] < 12.0 && (p[0] - 9.0).abs() <= 1.5),
            "vertical arm lost"
        );
        assert!(
            px.iter().any(|p| p[0] > 32.0 && (p[1] - 36.5).abs() <= 1.5),
            "horizontal arm lost"
        );
        // Endpoints (one neighbour) exist at both arm tips: the shape is a curve, not a blob.
        let ends = (0..45i64)
            .flat_map(|y| (0..45i64).map(move |x| (x, y)))
            .filter(|&(x, y)| s.get(x, y) && neighbours(&s, x, y) == 1)
            .count();
        assert!(ends >= 2, "{ends} endpoints");
    }

    #[test]
    fn degenerate_masks() {
        let empty = Mask::from_fn(10, 10, |_, _| false);
        assert_eq!(thin(&empty).count(), 0);
        assert!(Skeleton2d::from_silhouette(&empty).is_none());
        let one = Mask::from_fn(1, 1, |_, _| true);
        assert_eq!(thin(&one).count(), 1);
        let zero = Mask::from_fn(0, 0, |_, _| true);
        assert_eq!(thin(&zero).count(), 0);
        assert!(nearest_set_pixel(&zero).is_none());
        let full = Mask::from_fn(20, 7, |_, _| true);
        let s = thin(&full);
        assert!(s.count() >= 8);
        for p in pixel_centres(&s) {
            assert!(
                (p[1] - 3.5).abs() <= 1.01,
                "full mask skeleton off the midline: {p:?}"
            );
        }
    }

    #[test]
    fn feature_transform_matches_brute_force() {
        let m = Mask::from_fn(23, 17, |x, y| (x * 7 + y * 13) % 29 == 0);
        let near = nearest_set_pixel(&m).unwrap();
        let sites = pixel_centres(&m);
        for y in 0..17 {
            for x in 0..23 {
                let c = [x as f32 + 0.5, y as f32 + 0.5];
                let best = sites
                    .iter()
                    .map(|s| (s[0] - c[0]).powi(2) + (s[1] - c[1]).powi(2))
                    .fold(f32::INFINITY, f32::min);
                let i = near[y * 23 + x] as usize;
                let s = [(i % 23) as f32 + 0.5, (i / 23) as f32 + 0.5];
                let got = (s[0] - c[0]).powi(2) + (s[1] - c[1]).powi(2);
                assert!(m.data[i], "nearest index is not a site");
                assert!((got - best).abs() < 1e-4, "({x},{y}): {got} vs {best}");
            }
        }
    }

    #[test]
    fn chamfer_is_zero_on_the_skeleton_and_grows_off_it() {
        let m = Mask::from_fn(40, 20, |x, y| (4..36).contains(&x) && (6..13).contains(&y));
        let sk = Skeleton2d::from_silhouette(&m).unwrap();
        let (l0, _) = sk.chamfer(&sk.pixels);
        assert!(l0.abs() < 1e-6);
        let shifted: Vec<[f32; 2]> = sk.pixels.iter().map(|p| [p[0], p[1] + 3.0]).collect();
        let (l1, g) = sk.chamfer(&shifted);
        assert!(
            (l1 - 6.0).abs() < 0.5,
            "two-sided chamfer of a 3 px shift: {l1}"
        );
        // The gradient pulls the points back up (towards smaller y).
        assert!(g.iter().map(|v| v[1]).sum::<f32>() > 0.0);
        let (lnan, gnan) = sk.chamfer(&[[f32::NAN, 1.0]]);
        assert_eq!(lnan, 0.0);
        assert_eq!(gnan, vec![[0.0, 0.0]]);
    }

    #[test]
    fn chamfer_gradient_matches_finite_differences() {
        let m = Mask::from_fn(40, 40, |x, y| {
            ((8..32).contains(&x) && (18..23).contains(&y))
                || ((18..23).contains(&x) && (5..35).contains(&y))
        });
        let sk = Skeleton2d::from_silhouette(&m).unwrap();
        // Points at generic positions so no nearest-neighbour switch happens within eps.
        let pts = vec![
            [10.3f32, 25.7],
            [27.9, 14.2],
            [21.1, 33.4],
            [5.6, 6.8],
            [30.2, 30.9],
        ];
        let (_, g) = sk.chamfer(&pts);
        let eps = 1e-3f32;
        for j in 0..pts.len() {
            for a in 0..2 {
                let mut p = pts.clone();
                let mut q = pts.clone();
                p[j][a] += eps;
                q[j][a] -= eps;
                let fd = (sk.chamfer(&p).0 as f64 - sk.chamfer(&q).0 as f64) / (2.0 * eps as f64);
                assert!(
                    (fd - g[j][a] as f64).abs() < 1e-2,
                    "point {j} axis {a}: fd {fd} vs {}",
                    g[j][a]
                );
            }
        }
    }

    #[test]
    fn adaptive_weight_downweights_outliers() {
        let mut w = AdaptiveWeight::new(5);
        assert_eq!(w.weight(0, 1e-3), 1e-3);
        for (t, v) in [2.0, 2.2, 1.8, 2.1, 20.0].iter().enumerate() {
            w.record(t, *v);
        }
        let normal = w.weight(0, 1e-3);
        let outlier = w.weight(4, 1e-3);
        // A typical frame (L near the median = 2 sigma) keeps about exp(-2) of the base.
        assert!(normal > 1e-3 * 0.1, "{normal}");
        assert!(outlier < 1e-3 * 1e-6, "{outlier}");
        // sigma = median / 2 = 1.05 for frame 0 (L = 2.0): exp(-4 / (2 * 1.1025)).
        let want = 1e-3 * (-4.0f32 / (2.0 * 1.05 * 1.05)).exp();
        assert!((normal - want).abs() < 1e-7);
    }
}
