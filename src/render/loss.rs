//! Image losses and their gradients with respect to the rendered image: L1, SSIM
//! (11x11 Gaussian window, sigma 1.5, zero padding as in 3DGS) and PSNR.
//! Images are row-major RGB triples.

use super::real::Real;
use super::RenderError;
use rayon::prelude::*;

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

/// Separable zero-padded Gaussian blur of one plane (its own adjoint: the window is
/// symmetric). Rows are blurred in parallel; every output pixel is the same ordered sum
/// whatever the thread count.
fn blur<R: Real>(src: &[R], w: usize, h: usize, k: &[R; 2 * RADIUS + 1]) -> Vec<R> {
    // Tap by tap over whole rows, so the inner loops run over contiguous pixels without
    // bounds tests (they vectorise); each pixel still sums its in-range taps in tap order.
    let zero = R::c(0.0);
    let mut tmp = vec![zero; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let line = &src[y * w..(y + 1) * w];
        for (i, &kv) in k.iter().enumerate() {
            // Output x reads line[x + i - RADIUS]: the x range that stays inside the row.
            let (lo, hi) = (
                RADIUS.saturating_sub(i),
                (w + RADIUS).saturating_sub(i).min(w),
            );
            if lo >= hi {
                continue;
            }
            let from = lo + i - RADIUS;
            for (out, x) in row[lo..hi].iter_mut().zip(&line[from..from + hi - lo]) {
                *out += kv * *x;
            }
        }
    });
    let mut dst = vec![zero; w * h];
    dst.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (i, &kv) in k.iter().enumerate() {
            let Some(yy) = (y + i).checked_sub(RADIUS).filter(|&yy| yy < h) else {
                continue;
            };
            for (out, x) in row.iter_mut().zip(&tmp[yy * w..(yy + 1) * w]) {
                *out += kv * *x;
            }
        }
    });
    dst
}

/// Mean SSIM over pixels and channels, and its gradient w.r.t. `a` (a loss uses `1 - ssim`).
/// Channels run in parallel and their sums are added in channel order, so the value does
/// not depend on the thread count.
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
    let inv = R::c(1.0 / (3.0 * n as f64));
    let blurred = |f: &(dyn Fn(usize) -> R + Sync)| {
        let plane: Vec<R> = (0..n).map(f).collect();
        blur(&plane, wu, hu, &k)
    };
    let per_channel: Vec<(R, Vec<R>)> = (0..3usize)
        .into_par_iter()
        .map(|c| {
            let mu_a = blurred(&|i| a[i][c]);
            let mu_b = blurred(&|i| b[i][c]);
            let e_aa = blurred(&|i| a[i][c] * a[i][c]);
            let e_bb = blurred(&|i| b[i][c] * b[i][c]);
            let e_ab = blurred(&|i| a[i][c] * b[i][c]);
            let mut total = zero;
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
            let b_mu = blur(&g_mu, wu, hu, &k);
            let b_aa = blur(&g_aa, wu, hu, &k);
            let b_ab = blur(&g_ab, wu, hu, &k);
            let g: Vec<R> = (0..n)
                .map(|i| b_mu[i] + two * a[i][c] * b_aa[i] + b[i][c] * b_ab[i])
                .collect();
            (total, g)
        })
        .collect();
    let mut grad = vec![[zero; 3]; n];
    let mut total = zero;
    for (c, (t, g)) in per_channel.iter().enumerate() {
        total += *t;
        for (out, gv) in grad.iter_mut().zip(g) {
            out[c] = *gv;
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
    fn ssim_does_not_depend_on_the_thread_count() {
        let (a, b) = images();
        let a: Vec<[f32; 3]> = a.iter().map(|p| p.map(|x| x as f32)).collect();
        let b: Vec<[f32; 3]> = b.iter().map(|p| p.map(|x| x as f32)).collect();
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| ssim(&a, &b, 9, 7).unwrap())
        };
        let (s1, g1) = run(1);
        let (s3, g3) = run(3);
        assert_eq!(s1.to_bits(), s3.to_bits());
        assert!(g1.iter().zip(&g3).all(|(x, y)| x == y));
    }

    #[test]
    fn blur_is_the_ordered_sum_of_its_in_range_taps() {
        // Each pixel against the zero-padded convolution written out pixel by pixel, bit for
        // bit, on sizes narrower and wider than the window.
        let k = window().map(|x| x as f32);
        for (w, h) in [(3usize, 14usize), (17, 4), (11, 11), (1, 1)] {
            let src: Vec<f32> = (0..w * h)
                .map(|i| ((i * 37 % 23) as f32 - 11.0) / 7.0)
                .collect();
            let direct = |plane: &[f32], horizontal: bool| -> Vec<f32> {
                (0..w * h)
                    .map(|p| {
                        let (x, y) = (p % w, p / w);
                        let mut s = 0.0f32;
                        for (i, kv) in k.iter().enumerate() {
                            let (xx, yy) = if horizontal {
                                (x as isize + i as isize - RADIUS as isize, y as isize)
                            } else {
                                (x as isize, y as isize + i as isize - RADIUS as isize)
                            };
                            if (0..w as isize).contains(&xx) && (0..h as isize).contains(&yy) {
                                s += kv * plane[yy as usize * w + xx as usize];
                            }
                        }
                        s
                    })
                    .collect()
            };
            let want = direct(&direct(&src, true), false);
            let got = blur(&src, w, h, &k);
            assert!(
                want.iter()
                    .zip(&got)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{w}x{h}"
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
