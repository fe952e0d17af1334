//! Tile binning, the front-to-back blend (forward) and its reverse (backward) on the CPU.
//! Work is parallel over rows of 16x16 tiles; inside a tile the loop runs Gaussian by
//! Gaussian over the pixels of its footprint, with per-pixel state in fixed arrays.

use super::fast;
use super::project::{Grad2D, Splat, View};
use super::real::Real;
use super::{RenderOutput, ALPHA_MAX, ALPHA_MIN, T_MIN};
use rayon::prelude::*;
use std::any::TypeId;

/// Tile side in pixels.
pub const TILE: u32 = 16;

/// Counts from the binning of one render.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TileStats {
    /// Gaussians that reach at least one pixel.
    pub visible: usize,
    /// (Gaussian, tile) pairs.
    pub intersections: usize,
}

/// The binned splats and per-pixel state of a forward pass.
#[derive(Clone, Debug)]
pub(crate) struct State<R> {
    pub splats: Vec<Splat<R>>,
    pub tiles_x: u32,
    pub tiles_y: u32,
    /// Start of each tile's entries; `ntiles + 1` values.
    pub tile_start: Vec<u32>,
    /// Gaussian index of each (tile, Gaussian) pair, tile-major, front to back.
    pub entries: Vec<u32>,
    /// Transmittance left at each pixel.
    pub final_t: Vec<R>,
    /// Per pixel, how many of its tile's entries were walked up to the last contributor.
    pub n_contrib: Vec<u32>,
    /// Gaussian-pixel evaluations the forward blend loop made (for the benchmark).
    pub blend_evals: u64,
}

impl<R> State<R> {
    pub fn gaussians(&self) -> usize {
        self.splats.len()
    }
    pub fn stats(&self) -> TileStats {
        TileStats {
            visible: self.splats.iter().filter(|s| s.visible()).count(),
            intersections: self.entries.len(),
        }
    }
}

fn tile_span(lo: u32, hi: u32) -> (u32, u32) {
    (lo / TILE, (hi - 1) / TILE + 1)
}

/// Sorts the visible splats by depth and lists them per tile (so each list is in depth order).
pub(crate) fn bin<R: Real>(
    splats: &[Splat<R>],
    width: u32,
    height: u32,
) -> (u32, u32, Vec<u32>, Vec<u32>) {
    let tiles_x = width.div_ceil(TILE);
    let tiles_y = height.div_ceil(TILE);
    let ntiles = (tiles_x * tiles_y) as usize;
    // Visible splats have finite depths >= NEAR > 0, whose bit patterns sort like the
    // numbers: sorting (bits, index) pairs needs no indirection and breaks ties by index.
    let mut keys: Vec<(u64, u32)> = (0..splats.len() as u32)
        .into_par_iter()
        .filter(|&i| splats[i as usize].visible())
        .map(|i| (splats[i as usize].depth.to_f64().to_bits(), i))
        .collect();
    keys.par_sort_unstable();
    let order: Vec<u32> = keys.into_par_iter().map(|(_, i)| i).collect();
    // Counting sort by tile, in parallel over chunks of the depth order: each chunk
    // counts its (Gaussian, tile) pairs per tile, then writes them at its own offsets,
    // so every tile's list stays in depth order.
    let tiles = |g: u32| {
        let r = splats[g as usize].rect;
        let (tx0, tx1) = tile_span(r[0], r[2]);
        let (ty0, ty1) = tile_span(r[1], r[3]);
        (ty0..ty1).flat_map(move |ty| (tx0..tx1).map(move |tx| (ty * tiles_x + tx) as usize))
    };
    let chunk = order
        .len()
        .div_ceil(4 * rayon::current_num_threads().max(1))
        .max(4096);
    let mut offsets: Vec<Vec<u32>> = order
        .par_chunks(chunk)
        .map(|c| {
            let mut n = vec![0u32; ntiles];
            for &g in c {
                for t in tiles(g) {
                    n[t] += 1;
                }
            }
            n
        })
        .collect();
    let mut start = vec![0u32; ntiles + 1];
    for t in 0..ntiles {
        let mut o = start[t];
        for c in offsets.iter_mut() {
            let n = c[t];
            c[t] = o;
            o += n;
        }
        start[t + 1] = o;
    }
    let mut entries = vec![0u32; start[ntiles] as usize];
    let out = Shared(entries.as_mut_ptr());
    order
        .par_chunks(chunk)
        .zip(offsets.par_iter_mut())
        .for_each(|(c, off)| {
            for &g in c {
                for t in tiles(g) {
                    // SAFETY: the offsets of different chunks and tiles are disjoint
                    // ranges of `entries` (prefix sums of the counts above).
                    unsafe { *out.at(off[t] as usize) = g };
                    off[t] += 1;
                }
            }
        });
    (tiles_x, tiles_y, start, entries)
}

/// A pointer that threads write disjoint elements through.
struct Shared(*mut u32);
// SAFETY: users write disjoint elements only.
unsafe impl Sync for Shared {}
impl Shared {
    /// Element `i`. SAFETY: `i` is in bounds and no other thread touches it.
    unsafe fn at(&self, i: usize) -> *mut u32 {
        self.0.add(i)
    }
}

/// The part of a splat's box inside the tile at pixel origin `(x0, y0)` of size `tw x th`,
/// in tile-local coordinates.
#[inline(always)]
pub(super) fn clip(
    rect: &[u32; 4],
    x0: u32,
    y0: u32,
    tw: u32,
    th: u32,
) -> (usize, usize, usize, usize) {
    let lx0 = rect[0].max(x0) - x0;
    let lx1 = rect[2].min(x0 + tw).saturating_sub(x0);
    let ly0 = rect[1].max(y0) - y0;
    let ly1 = rect[3].min(y0 + th).saturating_sub(y0);
    (lx0 as usize, lx1 as usize, ly0 as usize, ly1 as usize)
}

/// Renders from projected splats.
pub(crate) fn forward<R: Real>(
    view: &View<R>,
    splats: Vec<Splat<R>>,
    bg: [R; 3],
) -> RenderOutput<R> {
    let (w, h) = (view.width, view.height);
    let (tiles_x, tiles_y, tile_start, entries) = bin(&splats, w, h);
    let npix = w as usize * h as usize;
    let zero = R::c(0.0);
    let mut rgb = vec![[zero; 3]; npix];
    let mut alpha = vec![zero; npix];
    let mut depth = vec![zero; npix];
    let mut final_t = vec![R::c(1.0); npix];
    let mut n_contrib = vec![0u32; npix];
    let row = (TILE * w) as usize;
    let mut blend_evals = 0;
    if npix > 0 {
        blend_evals = rgb
            .par_chunks_mut(row)
            .zip(alpha.par_chunks_mut(row))
            .zip(depth.par_chunks_mut(row))
            .zip(final_t.par_chunks_mut(row))
            .zip(n_contrib.par_chunks_mut(row))
            .enumerate()
            .map(|(ty, ((((rgb, alpha), depth), final_t), n_contrib))| {
                let mut out = RowOut {
                    rgb,
                    alpha,
                    depth,
                    final_t,
                    n_contrib,
                };
                let mut evals = 0u64;
                for tx in 0..tiles_x {
                    let t = (ty as u32 * tiles_x + tx) as usize;
                    let list = &entries[tile_start[t] as usize..tile_start[t + 1] as usize];
                    evals += forward_tile(
                        &splats,
                        list,
                        tx * TILE,
                        ty as u32 * TILE,
                        w,
                        h,
                        bg,
                        &mut out,
                    );
                }
                evals
            })
            .sum();
    }
    RenderOutput {
        width: w,
        height: h,
        rgb,
        alpha,
        depth,
        background: bg,
        state: State {
            splats,
            tiles_x,
            tiles_y,
            tile_start,
            entries,
            final_t,
            n_contrib,
            blend_evals,
        },
    }
}

/// The output rows of one row of tiles.
pub(super) struct RowOut<'a, R> {
    pub rgb: &'a mut [[R; 3]],
    pub alpha: &'a mut [R],
    pub depth: &'a mut [R],
    pub final_t: &'a mut [R],
    pub n_contrib: &'a mut [u32],
}

/// True when `R` is `f32` (then the vectorised loops of [`fast`] run).
fn is_f32<R: 'static>() -> bool {
    TypeId::of::<R>() == TypeId::of::<f32>()
}

/// Views a slice of `A` as a slice of `B`.
/// SAFETY: the caller checks that `A` and `B` are the same type (only their generic
/// spelling differs).
unsafe fn same<A, B>(a: &[A]) -> &[B] {
    debug_assert_eq!(std::mem::size_of::<A>(), std::mem::size_of::<B>());
    std::slice::from_raw_parts(a.as_ptr().cast(), a.len())
}

/// Mutable [`same`].
/// SAFETY: as for [`same`].
unsafe fn same_mut<A, B>(a: &mut [A]) -> &mut [B] {
    debug_assert_eq!(std::mem::size_of::<A>(), std::mem::size_of::<B>());
    std::slice::from_raw_parts_mut(a.as_mut_ptr().cast(), a.len())
}

/// 1 or 0 as a float, so masks stay in vector registers.
#[inline(always)]
fn mask<R: Real>(b: bool) -> R {
    if b {
        R::c(1.0)
    } else {
        R::c(0.0)
    }
}

/// Lane masks of the columns `[lx0, lx1)` of a 16-pixel tile row.
#[inline(always)]
fn columns<R: Real>(lx0: usize, lx1: usize) -> [R; TILE as usize] {
    std::array::from_fn(|lx| mask(lx >= lx0 && lx < lx1))
}

#[allow(clippy::too_many_arguments)]
fn forward_tile<R: Real>(
    splats: &[Splat<R>],
    list: &[u32],
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    bg: [R; 3],
    out: &mut RowOut<R>,
) -> u64 {
    if is_f32::<R>() {
        // SAFETY: R is f32, so every cast below is to the same type.
        unsafe {
            let mut o = RowOut {
                rgb: same_mut(out.rgb),
                alpha: same_mut(out.alpha),
                depth: same_mut(out.depth),
                final_t: same_mut(out.final_t),
                n_contrib: &mut *out.n_contrib,
            };
            let bg = bg.map(|c| c.to_f32());
            return fast::forward_tile(same(splats), list, x0, y0, w, h, bg, &mut o);
        }
    }
    const S: usize = TILE as usize;
    let tw = TILE.min(w - x0);
    let th = TILE.min(h - y0);
    let zero = R::c(0.0);
    let one = R::c(1.0);
    let half = R::c(0.5);
    let (amin, amax, tmin) = (R::c(ALPHA_MIN), R::c(ALPHA_MAX), R::c(T_MIN));
    // Structure-of-arrays pixel state with float masks: the 16-pixel row loop below
    // is branch-free and the compiler vectorises it.
    let mut t = [[one; S]; S];
    let mut cr = [[zero; S]; S];
    let mut cg = [[zero; S]; S];
    let mut cb = [[zero; S]; S];
    let mut dep = [[zero; S]; S];
    let mut last = [[zero; S]; S];
    let mut live = [[zero; S]; S];
    for ly in 0..th as usize {
        for lx in 0..tw as usize {
            live[ly][lx] = one;
        }
    }
    let px: [R; S] = std::array::from_fn(|lx| R::c((x0 as usize + lx) as f64) + half);
    let total = R::c((tw * th) as f64);
    let mut killed = [zero; S];
    let mut evals = [zero; S];
    for (j, &g) in list.iter().enumerate() {
        let s = &splats[g as usize];
        let (lx0, lx1, ly0, ly1) = clip(&s.rect, x0, y0, tw, th);
        let cols = columns::<R>(lx0, lx1);
        let [ca, cbx, cc] = s.conic;
        let ha = half * ca;
        let jj = R::c(j as f64 + 1.0);
        for ly in ly0..ly1 {
            let dy = s.xy[1] - (R::c((y0 as usize + ly) as f64) + half);
            let bdy = cbx * dy;
            let cdy = half * cc * dy * dy;
            for lx in 0..S {
                let inside = cols[lx] * live[ly][lx];
                let dx = s.xy[0] - px[lx];
                let power = (ha * dx + bdy) * dx + cdy;
                let raw = s.opacity * (-power).blend_exp();
                let a = if raw < amax { raw } else { amax };
                let ok = inside * mask::<R>(power >= zero) * mask::<R>(a >= amin);
                let test_t = t[ly][lx] * (one - a);
                let kill = ok * mask::<R>(test_t < tmin);
                let take = ok - kill;
                let wgt = take * a * t[ly][lx];
                cr[ly][lx] += wgt * s.color[0];
                cg[ly][lx] += wgt * s.color[1];
                cb[ly][lx] += wgt * s.color[2];
                dep[ly][lx] += wgt * s.depth;
                t[ly][lx] = if take > zero { test_t } else { t[ly][lx] };
                last[ly][lx] = if take > zero { jj } else { last[ly][lx] };
                live[ly][lx] -= kill;
                killed[lx] += kill;
                evals[lx] += inside;
            }
        }
        let mut done = zero;
        for k in killed {
            done += k;
        }
        if done >= total {
            break;
        }
    }
    for ly in 0..th as usize {
        for lx in 0..tw as usize {
            let o = ly * w as usize + x0 as usize + lx;
            let cov = one - t[ly][lx];
            out.rgb[o] = [
                cr[ly][lx] + t[ly][lx] * bg[0],
                cg[ly][lx] + t[ly][lx] * bg[1],
                cb[ly][lx] + t[ly][lx] * bg[2],
            ];
            out.alpha[o] = cov;
            out.depth[o] = if cov > zero { dep[ly][lx] / cov } else { zero };
            out.final_t[o] = t[ly][lx];
            out.n_contrib[o] = last[ly][lx].to_f64() as u32;
        }
    }
    evals.iter().map(|e| e.to_f64() as u64).sum()
}

/// Per-Gaussian 2D gradients from image gradients, walking each pixel back to front.
pub(crate) fn backward<R: Real>(
    view: &View<R>,
    out: &RenderOutput<R>,
    d_rgb: &[[R; 3]],
    d_alpha: &[R],
) -> Vec<Grad2D<R>> {
    let st = &out.state;
    let (w, h) = (view.width, view.height);
    let zero = R::c(0.0);
    let ntiles = (st.tiles_x * st.tiles_y) as usize;
    // One gradient slot per (tile, Gaussian) pair, so tiles never write the same memory.
    let mut buf: Vec<Grad2D<R>> = vec![[zero; 9]; st.entries.len()];
    let mut slices: Vec<(usize, &mut [Grad2D<R>])> = Vec::with_capacity(ntiles);
    let mut rest = buf.as_mut_slice();
    for t in 0..ntiles {
        let n = (st.tile_start[t + 1] - st.tile_start[t]) as usize;
        let (a, b) = rest.split_at_mut(n);
        slices.push((t, a));
        rest = b;
    }
    let img = Images {
        d_rgb,
        d_alpha,
        final_t: &st.final_t,
        n_contrib: &st.n_contrib,
        width: w,
    };
    slices.into_par_iter().for_each(|(t, g)| {
        let tx = t as u32 % st.tiles_x;
        let ty = t as u32 / st.tiles_x;
        let list = &st.entries[st.tile_start[t] as usize..st.tile_start[t + 1] as usize];
        backward_tile(
            &st.splats,
            list,
            tx * TILE,
            ty * TILE,
            w,
            h,
            out.background,
            &img,
            g,
        );
    });
    let mut d2 = vec![[zero; 9]; st.splats.len()];
    for (e, g) in st.entries.iter().zip(&buf) {
        let d = &mut d2[*e as usize];
        for k in 0..9 {
            d[k] += g[k];
        }
    }
    d2
}

/// What the backward pass of a tile reads per pixel.
pub(super) struct Images<'a, R> {
    pub d_rgb: &'a [[R; 3]],
    pub d_alpha: &'a [R],
    pub final_t: &'a [R],
    pub n_contrib: &'a [u32],
    pub width: u32,
}

#[allow(clippy::too_many_arguments)]
fn backward_tile<R: Real>(
    splats: &[Splat<R>],
    list: &[u32],
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    bg: [R; 3],
    img: &Images<R>,
    grads: &mut [Grad2D<R>],
) {
    if is_f32::<R>() {
        // SAFETY: R is f32, so every cast below is to the same type.
        unsafe {
            let img = Images {
                d_rgb: same(img.d_rgb),
                d_alpha: same(img.d_alpha),
                final_t: same(img.final_t),
                n_contrib: img.n_contrib,
                width: img.width,
            };
            let bg = bg.map(|c| c.to_f32());
            fast::backward_tile(same(splats), list, x0, y0, w, h, bg, &img, same_mut(grads));
            return;
        }
    }
    const S: usize = TILE as usize;
    let tw = TILE.min(w - x0);
    let th = TILE.min(h - y0);
    let zero = R::c(0.0);
    let one = R::c(1.0);
    let half = R::c(0.5);
    let (amin, amax) = (R::c(ALPHA_MIN), R::c(ALPHA_MAX));
    let mut t = [[zero; S]; S];
    let mut tfin = [[zero; S]; S];
    let mut acc = [[[bg[0]; S]; S], [[bg[1]; S]; S], [[bg[2]; S]; S]];
    let mut dc = [[[zero; S]; S]; 3];
    let mut da = [[zero; S]; S];
    let mut last = [[zero; S]; S];
    let mut max_last = 0u32;
    for ly in 0..th as usize {
        for lx in 0..tw as usize {
            let o = (y0 as usize + ly) * img.width as usize + x0 as usize + lx;
            t[ly][lx] = img.final_t[o];
            tfin[ly][lx] = img.final_t[o];
            for c in 0..3 {
                dc[c][ly][lx] = img.d_rgb[o][c];
            }
            da[ly][lx] = img.d_alpha[o];
            last[ly][lx] = R::c(img.n_contrib[o] as f64);
            max_last = max_last.max(img.n_contrib[o]);
        }
    }
    let px: [R; S] = std::array::from_fn(|lx| R::c((x0 as usize + lx) as f64) + half);
    for j in (0..max_last as usize).rev() {
        let s = &splats[list[j] as usize];
        let (lx0, lx1, ly0, ly1) = clip(&s.rect, x0, y0, tw, th);
        let [ca, cbx, cc] = s.conic;
        let ha = half * ca;
        let ju = R::c(j as f64);
        let cols = columns::<R>(lx0, lx1);
        // Per-lane partial sums (strict float order forbids vectorising one running sum).
        let mut lanes = [[zero; S]; 9];
        for ly in ly0..ly1 {
            let dy = s.xy[1] - (R::c((y0 as usize + ly) as f64) + half);
            let bdy = cbx * dy;
            let cdy = half * cc * dy * dy;
            for lx in 0..S {
                let dx = s.xy[0] - px[lx];
                let power = (ha * dx + bdy) * dx + cdy;
                let gauss = (-power).blend_exp();
                let raw = s.opacity * gauss;
                let a = if raw < amax { raw } else { amax };
                let ok = cols[lx]
                    * mask::<R>(ju < last[ly][lx])
                    * mask::<R>(power >= zero)
                    * mask::<R>(a >= amin)
                    > zero;
                let inv = one / (one - a);
                let ti = t[ly][lx] * inv;
                let wgt = a * ti;
                let dl_da = da[ly][lx] * tfin[ly][lx] * inv
                    + ti * ((s.color[0] - acc[0][ly][lx]) * dc[0][ly][lx]
                        + (s.color[1] - acc[1][ly][lx]) * dc[1][ly][lx]
                        + (s.color[2] - acc[2][ly][lx]) * dc[2][ly][lx]);
                let wk = if ok { wgt } else { zero };
                lanes[6][lx] += wk * dc[0][ly][lx];
                lanes[7][lx] += wk * dc[1][ly][lx];
                lanes[8][lx] += wk * dc[2][ly][lx];
                for c in 0..3 {
                    let na = a * s.color[c] + (one - a) * acc[c][ly][lx];
                    acc[c][ly][lx] = if ok { na } else { acc[c][ly][lx] };
                }
                t[ly][lx] = if ok { ti } else { t[ly][lx] };
                let dl = if ok & (raw <= amax) { dl_da } else { zero };
                lanes[5][lx] += gauss * dl;
                let dp = -a * dl;
                lanes[0][lx] += dp * (ca * dx + bdy);
                lanes[1][lx] += dp * (cbx * dx + cc * dy);
                lanes[2][lx] += dp * half * dx * dx;
                lanes[3][lx] += dp * dx * dy;
                lanes[4][lx] += dp * half * dy * dy;
            }
        }
        let mut g = [zero; 9];
        for k in 0..9 {
            for lx in 0..S {
                g[k] += lanes[k][lx];
            }
        }
        grads[j] = g;
    }
}
