//! Image losses and their gradients with respect to the rendered image: L1, SSIM
//! (11x11 Gaussian window, sigma 1.5, zero padding as in 3DGS) and PSNR.
//! Images are row-major RGB triples.

use super::real::Real;
use super::RenderError;

fn check<R>(a: &[[R; 3]], b: &[[R; 3]], w: u32, h: u32) -> Result<(), RenderError> {
    let n = w as usize * h as usize;
    if a.len() != n || b.len() != n {
        return Err(RenderError::Invalid(format!(
            "loss: images have {} and {} pixels, want {w}x{h} = {n}",
            a.len(),
            b.len()
        )));
    }
    Ok(())
}

/// Mean absolute difference over pixels and channels, and its gradient w.r.t. `a`.
pub fn l1<R: Real>(
    a: &[[R; 3]],
    b: &[[R; 3]],
    w: u32,
    h: u32,
) -> Result<(R, Vec<[R; 3]>), RenderError> {
    check(a, b, w, h)?;
    if a.is_empty() {
        return Ok((R::c(0.0), Vec::new()));
    }
    let inv = R::c(1.0 / (3.0 * a.len() as f64));
    let mut sum = R::c(0.0);
    let grad = a
        .iter()
        .zip(b)
        .map(|(x, y)| {
            std::array::from_fn(|c| {
                let d = x[c] - y[c];
                sum += d.abs();
                if d > R::c(0.0) {
                    inv
                } else if d < R::c(0.0) {
                    -inv
                } else {
                    R::c(0.0)
                }
            })
        })
        .collect();
    Ok((sum * inv, grad))
}

/// Peak signal-to-noise ratio in dB for images in [0, 1] (infinite when equal).
pub fn psnr<R: Real>(a: &[[R; 3]], b: &[[R; 3]], w: u32, h: u32) -> Result<f64, RenderError> {
    check(a, b, w, h)?;
    if a.is_empty() {
        return Err(RenderError::Invalid("psnr of an empty image".into()));
    }
    let mse: f64 = a
        .iter()
        .zip(b)
        .flat_map(|(x, y)| (0..3).map(move |c| (x[c].to_f64() - y[c].to_f64()).powi(2)))
        .sum::<f64>()
        / (3.0 * a.len() as f64);
    Ok(-10.0 * mse.log10())
}

/// Half-width of the SSIM window in pixels.
pub(crate) const RADIUS: usize = 5;

fn window() -> [f64; 2 * RADIUS + 1] {
    let mut k: [f64; 2 * RADIUS + 1] =
        std::array::from_fn(|i| (-((i as f64 - RADIUS as f64).powi(2)) / (2.0 * 1.5 * 1.5)).exp());
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k
}

/// Separable zero-padded Gaussian blur of one plane (its own adjoint: the window is symmetric).
fn blur<R: Real>(
    src: &[R],
    w: usize,
    h: usize,
    k: &[R; 2 * RADIUS + 1],
    tmp: &mut [R],
    dst: &mut [R],
) {
    for y in 0..h {
        for x in 0..w {
            let mut s = R::c(0.0);
            for (i, kv) in k.iter().enumerate() {
                let xx = x as isize + i as isize - RADIUS as isize;
                if xx >= 0 && (xx as usize) < w {
                    s += *kv * src[y * w + xx as usize];
                }
            }
            tmp[y * w + x] = s;
        }
    }
    for y in 0..h {
        for x in 0..w {
            let mut s = R::c(0.0);
            for (i, kv) in k.iter().enumerate() {
                let yy = y as isize + i as isize - RADIUS as isize;
                if yy >= 0 && (yy as usize) < h {
                    s += *kv * tmp[yy as usize * w + x];
                }
            }
            dst[y * w + x] = s;
        }
    }
}

/// Mean SSIM over pixels and channels, and its gradient w.r.t. `a` (a loss uses `1 - ssim`).
pub fn ssim<R: Real>(
    a: &[[R; 3]],
    b: &[[R; 3]],
    w: u32,
    h: u32,
) -> Result<(R, Vec<[R; 3]>), RenderError> {
    check(a, b, w, h)?;
    let (wu, hu) = (w as usize, h as usize);
    let n = wu * hu;
    if n == 0 {
        return Ok((R::c(0.0), Vec::new()));
    }
    let k = window().map(R::c);
    let (c1, c2) = (R::c(0.01f64.powi(2)), R::c(0.03f64.powi(2)));
    let zero = R::c(0.0);
    let two = R::c(2.0);
    let mut grad = vec![[zero; 3]; n];
    let mut total = zero;
    let mut tmp = vec![zero; n];
    let plane = |f: &dyn Fn(usize) -> R| (0..n).map(f).collect::<Vec<R>>();
    let blurred = |src: &[R], tmp: &mut [R]| {
        let mut out = vec![zero; n];
        blur(src, wu, hu, &k, tmp, &mut out);
        out
    };
    let inv = R::c(1.0 / (3.0 * n as f64));
    for c in 0..3 {
        let pa = plane(&|i| a[i][c]);
        let pb = plane(&|i| b[i][c]);
        let mu_a = blurred(&pa, &mut tmp);
        let mu_b = blurred(&pb, &mut tmp);
        let e_aa = blurred(&plane(&|i| pa[i] * pa[i]), &mut tmp);
        let e_bb = blurred(&plane(&|i| pb[i] * pb[i]), &mut tmp);
        let e_ab = blurred(&plane(&|i| pa[i] * pb[i]), &mut tmp);
        let mut g_mu = vec![zero; n];
        let mut g_aa = vec![zero; n];
        let mut g_ab = vec![zero; n];
        for i in 0..n {
            let (ma, mb) = (mu_a[i], mu_b[i]);
            let saa = e_aa[i] - ma * ma;
            let sbb = e_bb[i] - mb * mb;
            let sab = e_ab[i] - ma * mb;
            let a1 = two * ma * mb + c1;
            let a2 = two * sab + c2;
            let b1 = ma * ma + mb * mb + c1;
            let b2 = saa + sbb + c2;
            let s = a1 * a2 / (b1 * b2);
            total += s;
            let ds_mu = two * mb * a2 / (b1 * b2) - two * ma * s / b1;
            let ds_saa = -s / b2;
            let ds_sab = two * a1 / (b1 * b2);
            g_mu[i] = (ds_mu - two * ma * ds_saa - mb * ds_sab) * inv;
            g_aa[i] = ds_saa * inv;
            g_ab[i] = ds_sab * inv;
        }
        let b_mu = blurred(&g_mu, &mut tmp);
        let b_aa = blurred(&g_aa, &mut tmp);
        let b_ab = blurred(&g_ab, &mut tmp);
        for i in 0..n {
            grad[i][c] = b_mu[i] + two * pa[i] * b_aa[i] + pb[i] * b_ab[i];
        }
    }
    Ok((total * inv, grad))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn images() -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
        let a = (0..63)
            .map(|i| std::array::from_fn(|c| ((i * 7 + c * 3) % 11) as f64 / 11.0))
            .collect();
        let b = (0..63)
            .map(|i| std::array::from_fn(|c| ((i * 5 + c) % 13) as f64 / 13.0))
            .collect();
        (a, b)
    }

    #[test]
    fn ssim_of_identical_images_is_one_and_gradient_matches_finite_differences() {
        let (a, b) = images();
        let (s, _) = ssim(&a, &a, 9, 7).unwrap();
        assert!((s - 1.0).abs() < 1e-12);
        let (s, g) = ssim(&a, &b, 9, 7).unwrap();
        assert!(s < 0.9);
        for &(i, c) in &[(0usize, 0usize), (30, 1), (62, 2), (17, 0)] {
            let mut p = a.clone();
            let mut m = a.clone();
            p[i][c] += 1e-6;
            m[i][c] -= 1e-6;
            let fd = (ssim(&p, &b, 9, 7).unwrap().0 - ssim(&m, &b, 9, 7).unwrap().0) / 2e-6;
            assert!(
                (fd - g[i][c]).abs() < 1e-7,
                "pixel {i} ch {c}: {fd} vs {}",
                g[i][c]
            );
        }
    }

    #[test]
    fn l1_and_psnr_values() {
        let a = vec![[0.5f64; 3]; 4];
        let b = vec![[0.25f64; 3]; 4];
        let (l, g) = l1(&a, &b, 2, 2).unwrap();
        assert!((l - 0.25).abs() < 1e-12);
        assert!((g[0][0] - 1.0 / 12.0).abs() < 1e-12);
        let p = psnr(&a, &b, 2, 2).unwrap();
        assert!((p - 12.041199826559248).abs() < 1e-9);
        assert!(l1(&a, &b, 3, 2).is_err());
    }
}
