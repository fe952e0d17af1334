//! The photometric loss both training stages use: `0.8 L1 + 0.2 (1 - SSIM)` on colour plus
//! an L1 mask term on coverage, with SSIM evaluated only on the box where the images differ.
//!
//! Where a render and its target agree exactly (the shared background around the object),
//! every SSIM window is 1 and passes no gradient, so SSIM over the box around the differing
//! pixels, grown by two window radii, equals SSIM over the whole image to rounding; SSIM was
//! the largest single cost of an iteration at 200x200.

use crate::render::{loss, RenderError};

/// Margin around the differing pixels: two SSIM window radii (a window touching a
/// differing pixel, and every pixel that window's gradient reaches).
const MARGIN: usize = 2 * loss::RADIUS;

/// Loss value, training PSNR and the gradients the renderer's backward takes.
#[derive(Clone, Debug)]
pub struct ImageLoss {
    /// Total loss.
    pub loss: f64,
    /// PSNR of the colour against the target.
    pub psnr: f64,
    /// dL/d colour per pixel.
    pub d_rgb: Vec<[f32; 3]>,
    /// dL/d coverage per pixel.
    pub d_alpha: Vec<f32>,
}

/// The box `[x0, x1) x [y0, y1)` of pixels where `a` and `b` differ, grown by `MARGIN` and
/// clipped to the image; None when they are identical.
fn differing_box(a: &[[f32; 3]], b: &[[f32; 3]], w: usize, h: usize) -> Option<[usize; 4]> {
    let (mut x0, mut x1, mut y0, mut y1) = (w, 0, h, 0);
    for y in 0..h {
        let row = y * w..(y + 1) * w;
        let (ra, rb) = (&a[row.clone()], &b[row]);
        let Some(first) = ra.iter().zip(rb).position(|(p, q)| p != q) else {
            continue;
        };
        let last = ra
            .iter()
            .zip(rb)
            .rposition(|(p, q)| p != q)
            .unwrap_or(first);
        x0 = x0.min(first);
        x1 = x1.max(last + 1);
        y0 = y0.min(y);
        y1 = y + 1;
    }
    (x1 > x0).then(|| {
        [
            x0.saturating_sub(MARGIN),
            (x1 + MARGIN).min(w),
            y0.saturating_sub(MARGIN),
            (y1 + MARGIN).min(h),
        ]
    })
}

/// Mean SSIM of `a` against `b` and its gradient w.r.t. `a`, as [`loss::ssim`] computes
/// them over the whole image, but evaluated on the box where the images differ.
pub fn ssim(
    a: &[[f32; 3]],
    b: &[[f32; 3]],
    w: u32,
    h: u32,
) -> Result<(f32, Vec<[f32; 3]>), RenderError> {
    let (wu, hu) = (w as usize, h as usize);
    if a.len() != wu * hu || b.len() != wu * hu {
        // The full routine reports the size mismatch.
        return loss::ssim(a, b, w, h);
    }
    let n = wu * hu;
    let Some([x0, x1, y0, y1]) = differing_box(a, b, wu, hu) else {
        return Ok((1.0, vec![[0.0; 3]; n]));
    };
    if (x1 - x0) * (y1 - y0) == n {
        return loss::ssim(a, b, w, h);
    }
    let crop = |img: &[[f32; 3]]| -> Vec<[f32; 3]> {
        (y0..y1)
            .flat_map(|y| img[y * wu + x0..y * wu + x1].iter().copied())
            .collect()
    };
    let (cw, ch) = (x1 - x0, y1 - y0);
    let (s, g) = loss::ssim(&crop(a), &crop(b), cw as u32, ch as u32)?;
    // Windows outside the box are exactly 1; the box's mean and gradient are per its pixels.
    let frac = (cw * ch) as f32 / n as f32;
    let mut grad = vec![[0.0f32; 3]; n];
    for y in 0..ch {
        for x in 0..cw {
            grad[(y0 + y) * wu + x0 + x] = g[y * cw + x].map(|v| v * frac);
        }
    }
    Ok((s * frac + (1.0 - frac), grad))
}

/// `0.8 L1 + 0.2 (1 - SSIM)` of `rgb` against `target` plus `mask_weight` times the mean L1
/// of `alpha` against `target_alpha`.
pub fn image_loss(
    rgb: &[[f32; 3]],
    alpha: &[f32],
    target: &[[f32; 3]],
    target_alpha: &[f32],
    w: u32,
    h: u32,
    mask_weight: f32,
) -> Result<ImageLoss, RenderError> {
    if alpha.len() != rgb.len() || target_alpha.len() != rgb.len() {
        return Err(RenderError::Invalid(format!(
            "coverage has {} pixels, its target {}, the image {}",
            alpha.len(),
            target_alpha.len(),
            rgb.len()
        )));
    }
    let (l1, d_l1) = loss::l1(rgb, target, w, h)?;
    let (ss, d_ss) = ssim(rgb, target, w, h)?;
    let psnr = loss::psnr(rgb, target, w, h)?;
    let npix = rgb.len().max(1) as f32;
    let mut mask_l = 0.0f64;
    let d_alpha = alpha
        .iter()
        .zip(target_alpha)
        .map(|(a, b)| {
            let d = a - b;
            mask_l += d.abs() as f64;
            // sign(d), 0 at 0: an exact match pulls neither way.
            // NaN (a broken render) contributes no gradient rather than poisoning all of it.
            let s = if d > 0.0 {
                1.0
            } else if d < 0.0 {
                -1.0
            } else {
                0.0
            };
            mask_weight * s / npix
        })
        .collect();
    let d_rgb = d_l1
        .iter()
        .zip(&d_ss)
        .map(|(a, b)| std::array::from_fn(|c| 0.8 * a[c] - 0.2 * b[c]))
        .collect();
    Ok(ImageLoss {
        loss: 0.8 * l1 as f64 + 0.2 * (1.0 - ss as f64) + mask_weight as f64 * mask_l / npix as f64,
        psnr,
        d_rgb,
        d_alpha,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn background(w: usize, h: usize) -> Vec<[f32; 3]> {
        vec![[1.0; 3]; w * h]
    }

    /// A patch of varied colour at (x, y) of size s.
    fn paint(img: &mut [[f32; 3]], w: usize, x: usize, y: usize, s: usize, seed: usize) {
        for j in 0..s {
            for i in 0..s {
                let k = (j * s + i) * 7 + seed;
                img[(y + j) * w + x + i] =
                    std::array::from_fn(|c| ((k + 3 * c) % 11) as f32 / 11.0);
            }
        }
    }

    fn assert_matches_full(a: &[[f32; 3]], b: &[[f32; 3]], w: usize, h: usize) {
        let (s0, g0) = loss::ssim(a, b, w as u32, h as u32).unwrap();
        let (s1, g1) = ssim(a, b, w as u32, h as u32).unwrap();
        assert!((s0 - s1).abs() < 1e-5, "{s0} vs {s1}");
        let worst = g0
            .iter()
            .zip(&g1)
            .flat_map(|(p, q)| (0..3).map(move |c| (p[c] - q[c]).abs()))
            .fold(0.0f32, f32::max);
        let scale = g0.iter().flatten().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!(scale > 0.0);
        assert!(
            worst < 1e-4 * scale,
            "gradient differs by {worst} (scale {scale})"
        );
    }

    #[test]
    fn cropped_ssim_equals_the_whole_image_ssim() {
        let (w, h) = (64, 48);
        let mut a = background(w, h);
        let mut b = background(w, h);
        paint(&mut a, w, 20, 15, 9, 0);
        paint(&mut b, w, 22, 16, 9, 5);
        assert_matches_full(&a, &b, w, h);
        // Differences at the image's corner: the box is clipped to the image.
        let mut c = background(w, h);
        paint(&mut c, w, 0, 0, 4, 1);
        paint(&mut c, w, 60, 44, 4, 2);
        assert_matches_full(&c, &b, w, h);
    }

    #[test]
    fn identical_images_have_ssim_one_and_no_gradient() {
        let mut a = background(16, 12);
        paint(&mut a, 16, 3, 3, 5, 0);
        let (s, g) = ssim(&a, &a, 16, 12).unwrap();
        assert_eq!(s, 1.0);
        assert!(g.iter().flatten().all(|v| *v == 0.0));
        assert!(ssim(&a, &a, 15, 12).is_err(), "size mismatch is an error");
    }

    #[test]
    fn image_loss_is_zero_on_a_match_and_rejects_bad_coverage() {
        let mut a = background(16, 12);
        paint(&mut a, 16, 3, 3, 5, 0);
        let al = vec![0.5; 16 * 12];
        let l = image_loss(&a, &al, &a, &al, 16, 12, 0.1).unwrap();
        assert!(l.loss.abs() < 1e-9);
        assert!(l.d_alpha.iter().all(|v| *v == 0.0));
        let other = vec![0.0; 16 * 12];
        let l = image_loss(&a, &al, &a, &other, 16, 12, 0.1).unwrap();
        assert!((l.loss - 0.05).abs() < 1e-6, "{}", l.loss);
        assert!(image_loss(&a, &al[1..], &a, &al, 16, 12, 0.1).is_err());
    }
}
