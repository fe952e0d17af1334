//! The f32 blend loops of [`super::raster`], written over chunks of 8 pixels (half a tile
//! row) so that the compiler vectorises them, and compiled a second time for AVX2 (chosen
//! at run time). They do the operations of the generic loops in the same order, so the
//! results are the same; only the work on chunks outside a splat's box is skipped.

use super::project::{Grad2D, Splat};
use super::raster::{clip, Images, RowOut, TILE};
use super::real::exp_f32;
use super::{ALPHA_MAX, ALPHA_MIN, T_MIN};

/// Pixels per chunk.
const L: usize = 8;
/// Chunks per tile (16 rows of 2).
const Q: usize = (TILE * TILE) as usize / L;
type Lanes = [f32; L];

/// How many list entries ahead the loops prefetch splats (lists are in depth order, so
/// their splats are scattered in memory).
const AHEAD: usize = 8;

/// Asks the CPU to start loading `s` into the cache.
#[inline(always)]
fn prefetch<T>(s: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: prefetching is a hint; it never faults or changes memory.
    unsafe {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        _mm_prefetch::<_MM_HINT_T0>((s as *const T).cast());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = s;
}

/// Whether the 8 pixel centres from `c0` on a row can reach alpha 1/255: where
/// `power = ha dx^2 + bdy dx + cdy` (with `dx = x - centre`) is at most `pmax`, widened by
/// a pixel, so that a chunk skipped is one the loops would leave unchanged.
#[inline(always)]
fn row_hits(x: f32, ha: f32, bdy: f32, cdy: f32, c0: f32, pmax: f32) -> bool {
    let disc = bdy * bdy - 4.0 * ha * (cdy - pmax);
    if ha.is_nan() || ha <= 0.0 || !disc.is_finite() || !pmax.is_finite() {
        return true;
    }
    if disc < 0.0 {
        return false;
    }
    let r = disc.sqrt();
    let (d0, d1) = ((-bdy - r) / (2.0 * ha), (-bdy + r) / (2.0 * ha));
    let (lo, hi) = (x - d1 - 1.0, x - d0 + 1.0);
    !(lo > c0 + (L - 1) as f32 || hi < c0)
}

/// Per-pixel state of a tile, chunk-major (`q = row * 2 + half`).
struct Tile {
    t: [Lanes; Q],
    col: [[Lanes; Q]; 4],
    last: [Lanes; Q],
    live: [Lanes; Q],
}

/// Pixel centres of the two halves of a tile row starting at `x0`.
#[inline(always)]
fn centres(x0: u32) -> [Lanes; 2] {
    std::array::from_fn(|h| std::array::from_fn(|k| (x0 as usize + h * L + k) as f32 + 0.5))
}

/// 1/0 lane masks of the columns `[lx0, lx1)` in half `h`.
#[inline(always)]
fn cols(h: usize, lx0: usize, lx1: usize) -> Lanes {
    std::array::from_fn(|k| {
        let x = h * L + k;
        if x >= lx0 && x < lx1 {
            1.0
        } else {
            0.0
        }
    })
}

/// Renders one tile (see `raster::forward_tile`); returns the evaluations made.
#[allow(clippy::too_many_arguments)]
pub(super) fn forward_tile(
    splats: &[Splat<f32>],
    list: &[u32],
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    bg: [f32; 3],
    out: &mut RowOut<f32>,
) -> u64 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { forward_tile_avx2(splats, list, x0, y0, w, h, bg, out) };
    }
    forward_tile_body(splats, list, x0, y0, w, h, bg, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn forward_tile_avx2(
    splats: &[Splat<f32>],
    list: &[u32],
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    bg: [f32; 3],
    out: &mut RowOut<f32>,
) -> u64 {
    forward_tile_body(splats, list, x0, y0, w, h, bg, out)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forward_tile_body(
    splats: &[Splat<f32>],
    list: &[u32],
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    bg: [f32; 3],
    out: &mut RowOut<f32>,
) -> u64 {
    let tw = TILE.min(w - x0);
    let th = TILE.min(h - y0);
    let (amin, amax, tmin) = (ALPHA_MIN as f32, ALPHA_MAX as f32, T_MIN as f32);
    let mut st = Tile {
        t: [[1.0; L]; Q],
        col: [[[0.0; L]; Q]; 4],
        last: [[0.0; L]; Q],
        live: [[0.0; L]; Q],
    };
    for ly in 0..th as usize {
        for lx in 0..tw as usize {
            st.live[ly * 2 + lx / L][lx % L] = 1.0;
        }
    }
    let px = centres(x0);
    let total = (tw * th) as f32;
    let mut killed = [0.0f32; L];
    let mut evals = [0.0f32; L];
    for (j, &g) in list.iter().enumerate() {
        if let Some(&next) = list.get(j + AHEAD) {
            prefetch(&splats[next as usize]);
        }
        let s = &splats[g as usize];
        let (lx0, lx1, ly0, ly1) = clip(&s.rect, x0, y0, tw, th);
        let [ca, cbx, cc] = s.conic;
        let ha = 0.5 * ca;
        let pmax = (s.opacity / ALPHA_MIN as f32).ln() + 0.01;
        let jj = j as f32 + 1.0;
        for half in 0..2 {
            if lx1 <= half * L || lx0 >= (half + 1) * L {
                continue;
            }
            let cm = cols(half, lx0, lx1);
            let px = &px[half];
            for ly in ly0..ly1 {
                let q = ly * 2 + half;
                let dy = s.xy[1] - ((y0 as usize + ly) as f32 + 0.5);
                let bdy = cbx * dy;
                let cdy = 0.5 * cc * dy * dy;
                if !row_hits(s.xy[0], ha, bdy, cdy, px[0], pmax) {
                    continue;
                }
                // Copies: locals cannot alias, so the chunk loop vectorises.
                let [mut cr, mut cg, mut cb, mut cd] = [0, 1, 2, 3].map(|c| st.col[c][q]);
                let (mut t, mut last, mut live) = (st.t[q], st.last[q], st.live[q]);
                for k in 0..L {
                    let inside = cm[k] * live[k];
                    let dx = s.xy[0] - px[k];
                    let power = (ha * dx + bdy) * dx + cdy;
                    let raw = s.opacity * exp_f32(-power);
                    let a = if raw < amax { raw } else { amax };
                    let ok = if power >= 0.0 && a >= amin {
                        inside
                    } else {
                        0.0
                    };
                    let test_t = t[k] * (1.0 - a);
                    let kill = if test_t < tmin { ok } else { 0.0 };
                    let take = ok - kill;
                    let wgt = take * a * t[k];
                    cr[k] += wgt * s.color[0];
                    cg[k] += wgt * s.color[1];
                    cb[k] += wgt * s.color[2];
                    cd[k] += wgt * s.depth;
                    t[k] = if take > 0.0 { test_t } else { t[k] };
                    last[k] = if take > 0.0 { jj } else { last[k] };
                    live[k] -= kill;
                    killed[k] += kill;
                    evals[k] += inside;
                }
                for (c, v) in st.col.iter_mut().zip([cr, cg, cb, cd]) {
                    c[q] = v;
                }
                (st.t[q], st.last[q], st.live[q]) = (t, last, live);
            }
        }
        if killed.iter().sum::<f32>() >= total {
            break;
        }
    }
    for ly in 0..th as usize {
        for lx in 0..tw as usize {
            let (q, k) = (ly * 2 + lx / L, lx % L);
            let o = ly * w as usize + x0 as usize + lx;
            let t = st.t[q][k];
            let cov = 1.0 - t;
            out.rgb[o] = [
                st.col[0][q][k] + t * bg[0],
                st.col[1][q][k] + t * bg[1],
                st.col[2][q][k] + t * bg[2],
            ];
            out.alpha[o] = cov;
            out.depth[o] = if cov > 0.0 {
                st.col[3][q][k] / cov
            } else {
                0.0
            };
            out.final_t[o] = t;
            out.n_contrib[o] = st.last[q][k] as u32;
        }
    }
    evals.iter().map(|&e| e as u64).sum()
}

/// Per-pixel state of the backward pass of a tile, chunk-major.
struct Back {
    t: [Lanes; Q],
    tfin: [Lanes; Q],
    acc: [[Lanes; Q]; 3],
    dc: [[Lanes; Q]; 3],
    da: [Lanes; Q],
    last: [Lanes; Q],
}

/// Gradients of one tile's splats (see `raster::backward_tile`).
#[allow(clippy::too_many_arguments)]
pub(super) fn backward_tile(
    splats: &[Splat<f32>],
    list: &[u32],
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    bg: [f32; 3],
    img: &Images<f32>,
    grads: &mut [Grad2D<f32>],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { backward_tile_avx2(splats, list, x0, y0, w, h, bg, img, grads) };
    }
    backward_tile_body(splats, list, x0, y0, w, h, bg, img, grads)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn backward_tile_avx2(
    splats: &[Splat<f32>],
    list: &[u32],
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    bg: [f32; 3],
    img: &Images<f32>,
    grads: &mut [Grad2D<f32>],
) {
    backward_tile_body(splats, list, x0, y0, w, h, bg, img, grads)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn backward_tile_body(
    splats: &[Splat<f32>],
    list: &[u32],
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    bg: [f32; 3],
    img: &Images<f32>,
    grads: &mut [Grad2D<f32>],
) {
    let tw = TILE.min(w - x0);
    let th = TILE.min(h - y0);
    let (amin, amax) = (ALPHA_MIN as f32, ALPHA_MAX as f32);
    let mut st = Back {
        t: [[0.0; L]; Q],
        tfin: [[0.0; L]; Q],
        acc: bg.map(|b| [[b; L]; Q]),
        dc: [[[0.0; L]; Q]; 3],
        da: [[0.0; L]; Q],
        last: [[0.0; L]; Q],
    };
    let mut max_last = 0u32;
    for ly in 0..th as usize {
        for lx in 0..tw as usize {
            let (q, k) = (ly * 2 + lx / L, lx % L);
            let o = (y0 as usize + ly) * img.width as usize + x0 as usize + lx;
            st.t[q][k] = img.final_t[o];
            st.tfin[q][k] = img.final_t[o];
            for c in 0..3 {
                st.dc[c][q][k] = img.d_rgb[o][c];
            }
            st.da[q][k] = img.d_alpha[o];
            st.last[q][k] = img.n_contrib[o] as f32;
            max_last = max_last.max(img.n_contrib[o]);
        }
    }
    let px = centres(x0);
    for j in (0..max_last as usize).rev() {
        if j >= AHEAD {
            prefetch(&splats[list[j - AHEAD] as usize]);
        }
        let s = &splats[list[j] as usize];
        let (lx0, lx1, ly0, ly1) = clip(&s.rect, x0, y0, tw, th);
        let [ca, cbx, cc] = s.conic;
        let ha = 0.5 * ca;
        let pmax = (s.opacity / ALPHA_MIN as f32).ln() + 0.01;
        let ju = j as f32;
        // Per-lane partial sums, summed over the 16 lanes in order at the end.
        let mut lanes = [[[0.0f32; L]; 9]; 2];
        for half in 0..2 {
            if lx1 <= half * L || lx0 >= (half + 1) * L {
                continue;
            }
            let cm = cols(half, lx0, lx1);
            let px = &px[half];
            let mut ln = [[0.0f32; L]; 9];
            for ly in ly0..ly1 {
                let q = ly * 2 + half;
                let dy = s.xy[1] - ((y0 as usize + ly) as f32 + 0.5);
                let bdy = cbx * dy;
                let cdy = 0.5 * cc * dy * dy;
                if !row_hits(s.xy[0], ha, bdy, cdy, px[0], pmax) {
                    continue;
                }
                // Copies: locals cannot alias, so the chunk loop vectorises.
                let [mut acc0, mut acc1, mut acc2] = [0, 1, 2].map(|c| st.acc[c][q]);
                let mut t = st.t[q];
                let (tfin, da, last) = (st.tfin[q], st.da[q], st.last[q]);
                let [dc0, dc1, dc2] = [0, 1, 2].map(|c| st.dc[c][q]);
                for k in 0..L {
                    let dx = s.xy[0] - px[k];
                    let power = (ha * dx + bdy) * dx + cdy;
                    let gauss = exp_f32(-power);
                    let raw = s.opacity * gauss;
                    let a = if raw < amax { raw } else { amax };
                    let ok = cm[k]
                        * (if ju < last[k] { 1.0 } else { 0.0 })
                        * (if power >= 0.0 { 1.0 } else { 0.0 })
                        * (if a >= amin { 1.0 } else { 0.0 })
                        > 0.0;
                    let inv = 1.0 / (1.0 - a);
                    let ti = t[k] * inv;
                    let wgt = a * ti;
                    let dl_da = da[k] * tfin[k] * inv
                        + ti * ((s.color[0] - acc0[k]) * dc0[k]
                            + (s.color[1] - acc1[k]) * dc1[k]
                            + (s.color[2] - acc2[k]) * dc2[k]);
                    let wk = if ok { wgt } else { 0.0 };
                    ln[6][k] += wk * dc0[k];
                    ln[7][k] += wk * dc1[k];
                    ln[8][k] += wk * dc2[k];
                    let n0 = a * s.color[0] + (1.0 - a) * acc0[k];
                    let n1 = a * s.color[1] + (1.0 - a) * acc1[k];
                    let n2 = a * s.color[2] + (1.0 - a) * acc2[k];
                    acc0[k] = if ok { n0 } else { acc0[k] };
                    acc1[k] = if ok { n1 } else { acc1[k] };
                    acc2[k] = if ok { n2 } else { acc2[k] };
                    t[k] = if ok { ti } else { t[k] };
                    let dl = if ok & (raw <= amax) { dl_da } else { 0.0 };
                    ln[5][k] += gauss * dl;
                    let dp = -a * dl;
                    ln[0][k] += dp * (ca * dx + bdy);
                    ln[1][k] += dp * (cbx * dx + cc * dy);
                    ln[2][k] += dp * 0.5 * dx * dx;
                    ln[3][k] += dp * dx * dy;
                    ln[4][k] += dp * 0.5 * dy * dy;
                }
                for (c, v) in st.acc.iter_mut().zip([acc0, acc1, acc2]) {
                    c[q] = v;
                }
                st.t[q] = t;
            }
            lanes[half] = ln;
        }
        let mut g = [0.0f32; 9];
        for (k, gk) in g.iter_mut().enumerate() {
            for half in &lanes {
                for v in &half[k] {
                    *gk += v;
                }
            }
        }
        grads[j] = g;
    }
}
