//! Lens distortion of real cameras (the OpenCV and COLMAP models with a closed form), removed
//! on load: every frame becomes a pinhole image with the same focal lengths and principal
//! point, so the renderer's pinhole cameras see what the lens saw. Each output pixel's ray is
//! distorted forward and the source sampled there (bilinear), which needs no inversion.

/// A lens model; coefficients as nerfstudio and COLMAP write them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Distortion {
    /// Brown-Conrady: radial k1, k2, k3 and tangential p1, p2 (OPENCV; COLMAP's
    /// SIMPLE_RADIAL and RADIAL are its k1 and k1, k2 cases).
    Brown {
        /// Radial coefficients.
        k: [f64; 3],
        /// Tangential coefficients.
        p: [f64; 2],
    },
    /// Kannala-Brandt equidistant fisheye, k1..k4 on the angle (OPENCV_FISHEYE).
    Fisheye {
        /// Coefficients of theta^3, theta^5, theta^7, theta^9.
        k: [f64; 4],
    },
}

impl Distortion {
    /// None when every coefficient is zero (a pinhole).
    pub fn nonzero(self) -> Option<Self> {
        let zero = match self {
            Distortion::Brown { k, p } => k.iter().chain(&p).all(|c| *c == 0.0),
            Distortion::Fisheye { k } => k.iter().all(|c| *c == 0.0),
        };
        (!zero).then_some(self)
    }

    /// Whether every coefficient is finite.
    pub fn is_finite(self) -> bool {
        match self {
            Distortion::Brown { k, p } => k.iter().chain(&p).all(|c| c.is_finite()),
            Distortion::Fisheye { k } => k.iter().all(|c| c.is_finite()),
        }
    }

    /// The distorted normalised image point of the undistorted one `(x, y)`.
    pub fn distort(self, x: f64, y: f64) -> (f64, f64) {
        match self {
            Distortion::Brown { k, p } => {
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[2]));
                (
                    x * radial + 2.0 * p[0] * x * y + p[1] * (r2 + 2.0 * x * x),
                    y * radial + p[0] * (r2 + 2.0 * y * y) + 2.0 * p[1] * x * y,
                )
            }
            Distortion::Fisheye { k } => {
                let r = (x * x + y * y).sqrt();
                if r < 1e-12 {
                    return (x, y);
                }
                let th = r.atan();
                let t2 = th * th;
                let thd = th * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))));
                (x * thd / r, y * thd / r)
            }
        }
    }
}

/// `img` (straight RGBA, row-major) seen through `lens` with intrinsics `(fx, fy, cx, cy)`,
/// resampled to the pinhole image with the same intrinsics. Pixels whose ray leaves the
/// source are transparent (background).
pub fn undistort(
    img: &image::Rgba32FImage,
    (fx, fy, cx, cy): (f64, f64, f64, f64),
    lens: Distortion,
) -> image::Rgba32FImage {
    let (w, h) = img.dimensions();
    let src = |x: i64, y: i64| -> [f32; 4] {
        if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
            [0.0; 4]
        } else {
            img.get_pixel(x as u32, y as u32).0
        }
    };
    image::Rgba32FImage::from_fn(w, h, |u, v| {
        // Pixel centres at +0.5, as COLMAP and nerfstudio place the principal point.
        let x = (u as f64 + 0.5 - cx) / fx;
        let y = (v as f64 + 0.5 - cy) / fy;
        let (xd, yd) = lens.distort(x, y);
        let (su, sv) = (fx * xd + cx - 0.5, fy * yd + cy - 0.5);
        if !(su > -1.0 && sv > -1.0 && su < w as f64 && sv < h as f64) {
            return image::Rgba([0.0; 4]);
        }
        let (x0, y0) = (su.floor() as i64, sv.floor() as i64);
        let (ax, ay) = ((su - x0 as f64) as f32, (sv - y0 as f64) as f32);
        let mut out = [0.0f32; 4];
        // Premultiplied, so transparent samples outside the frame do not darken the edge.
        let mut acc = [0.0f32; 3];
        for (dx, dy, wt) in [
            (0, 0, (1.0 - ax) * (1.0 - ay)),
            (1, 0, ax * (1.0 - ay)),
            (0, 1, (1.0 - ax) * ay),
            (1, 1, ax * ay),
        ] {
            let p = src(x0 + dx, y0 + dy);
            for c in 0..3 {
                acc[c] += wt * p[c] * p[3];
            }
            out[3] += wt * p[3];
        }
        for c in 0..3 {
            out[c] = if out[3] > 0.0 { acc[c] / out[3] } else { 0.0 };
        }
        image::Rgba(out)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_coefficients_are_a_pinhole_and_models_distort_as_published() {
        assert!(Distortion::Brown {
            k: [0.0; 3],
            p: [0.0; 2]
        }
        .nonzero()
        .is_none());
        assert!(Distortion::Fisheye { k: [0.0; 4] }.nonzero().is_none());
        // OpenCV's formula at (0.3, -0.2) with k1 = 0.1, p1 = 0.01, by hand.
        let b = Distortion::Brown {
            k: [0.1, 0.0, 0.0],
            p: [0.01, 0.0],
        };
        let (x, y) = b.distort(0.3, -0.2);
        let r2 = 0.13;
        assert!((x - (0.3 * (1.0 + 0.1 * r2) + 2.0 * 0.01 * 0.3 * -0.2)).abs() < 1e-15);
        assert!((y - (-0.2 * (1.0 + 0.1 * r2) + 0.01 * (r2 + 0.08))).abs() < 1e-15);
        // The fisheye maps a ray at angle theta to radius theta (k = 0): atan(r) at r = 1.
        let (x, _) = Distortion::Fisheye { k: [0.0; 4] }.distort(1.0, 0.0);
        assert!((x - std::f64::consts::FRAC_PI_4).abs() < 1e-15);
    }

    #[test]
    fn undistorting_a_distorted_grid_puts_its_lines_back() {
        // A synthetic frame drawn through barrel distortion: a dot at the undistorted point
        // (u, v) lands at its distorted position; undistorting puts it back at (u, v).
        let (w, h, f) = (64u32, 48u32, 40.0);
        let (cx, cy) = (32.0, 24.0);
        let lens = Distortion::Brown {
            k: [-0.2, 0.05, 0.0],
            p: [0.002, -0.001],
        };
        let (u, v) = (52.5, 40.5);
        let (xd, yd) = lens.distort((u - cx) / f, (v - cy) / f);
        let (du, dv) = (f * xd + cx, f * yd + cy);
        let img = image::Rgba32FImage::from_fn(w, h, |x, y| {
            let d = ((x as f64 + 0.5 - du).powi(2) + (y as f64 + 0.5 - dv).powi(2)).sqrt();
            let on = (1.5 - d).clamp(0.0, 1.0) as f32;
            image::Rgba([on, on, on, 1.0])
        });
        let out = undistort(&img, (f, f, cx, cy), lens);
        let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
        for (x, y, p) in out.enumerate_pixels() {
            let m = p.0[0] as f64;
            sx += m * (x as f64 + 0.5);
            sy += m * (y as f64 + 0.5);
            sw += m;
        }
        assert!(sw > 1.0);
        let (mx, my) = (sx / sw, sy / sw);
        assert!(
            (mx - u).abs() < 0.3 && (my - v).abs() < 0.3,
            "dot at ({mx}, {my}), want ({u}, {v})"
        );
        assert!(
            ((du - u).powi(2) + (dv - v).powi(2)).sqrt() > 2.0,
            "the lens must move the dot"
        );
    }
}
