//! Tile binning, the front-to-back blend (forward) and its reverse (backward) on the CPU.
//! Work is parallel over rows of 16x16 tiles; inside a tile the loop runs Gaussian by
//! Gaussian over the pixels of its footprint, with per-pixel state in fixed arrays.

use super::project::{Grad2D, Splat, View};
use super::real::Real;
use super::{RenderOutput, ALPHA_MAX, ALPHA_MIN, T_MIN};
use rayon::prelude::*;

/// Tile side in pixels.
pub const TILE: u32 = 16;
const TP: usize = (TILE * TILE) as usize;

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
    let mut order: Vec<u32> = (0..splats.len() as u32)
        .filter(|&i| splats[i as usize].visible())
        .collect();
    order.par_sort_unstable_by(|&a, &b| {
        let (da, db) = (splats[a as usize].depth, splats[b as usize].depth);
        da.partial_cmp(&db)
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(a.cmp(&b))
    });
    let mut start = vec![0u32; ntiles + 1];
    for &g in &order {
        let r = splats[g as usize].rect;
        let (tx0, tx1) = tile_span(r[0], r[2]);
        let (ty0, ty1) = tile_span(r[1], r[3]);
        for ty in ty0..ty1 {
            for tx in tx0..tx1 {
                start[(ty * tiles_x + tx) as usize + 1] += 1;
            }
        }
    }
    for t in 0..ntiles {
        start[t + 1] += start[t];
    }
    let mut fill: Vec<u32> = start[..ntiles].to_vec();
    let mut entries = vec![0u32; start[ntiles] as usize];
    for &g in &order {
        let r = splats[g as usize].rect;
        let (tx0, tx1) = tile_span(r[0], r[2]);
        let (ty0, ty1) = tile_span(r[1], r[3]);
        for ty in ty0..ty1 {
            for tx in tx0..tx1 {
                let t = (ty * tiles_x + tx) as usize;
                entries[fill[t] as usize] = g;
                fill[t] += 1;
            }
        }
    }
    (tiles_x, tiles_y, start, entries)
}

/// The part of a splat's box inside the tile at pixel origin `(x0, y0)` of size `tw x th`,
/// in tile-local coordinates.
#[inline(always)]
fn clip(rect: &[u32; 4], x0: u32, y0: u32, tw: u32, th: u32) -> (usize, usize, usize, usize) {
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
    if npix > 0 {
        rgb.par_chunks_mut(row)
            .zip(alpha.par_chunks_mut(row))
            .zip(depth.par_chunks_mut(row))
            .zip(final_t.par_chunks_mut(row))
            .zip(n_contrib.par_chunks_mut(row))
            .enumerate()
            .for_each(|(ty, ((((rgb, alpha), depth), final_t), n_contrib))| {
                let mut out = RowOut {
                    rgb,
                    alpha,
                    depth,
                    final_t,
                    n_contrib,
                };
                for tx in 0..tiles_x {
                    let t = (ty as u32 * tiles_x + tx) as usize;
                    let list = &entries[tile_start[t] as usize..tile_start[t + 1] as usize];
                    forward_tile(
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
            });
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
        },
    }
}

struct RowOut<'a, R> {
    rgb: &'a mut [[R; 3]],
    alpha: &'a mut [R],
    depth: &'a mut [R],
    final_t: &'a mut [R],
    n_contrib: &'a mut [u32],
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
) {
    let tw = TILE.min(w - x0);
    let th = TILE.min(h - y0);
    let zero = R::c(0.0);
    let one = R::c(1.0);
    let half = R::c(0.5);
    let (amin, amax, tmin) = (R::c(ALPHA_MIN), R::c(ALPHA_MAX), R::c(T_MIN));
    let mut t = [one; TP];
    let mut col = [[zero; 3]; TP];
    let mut dep = [zero; TP];
    let mut last = [0u32; TP];
    let mut alive = [false; TP];
    for ly in 0..th as usize {
        for lx in 0..tw as usize {
            alive[ly * TILE as usize + lx] = true;
        }
    }
    let total = (tw * th) as usize;
    let mut done = 0usize;
    for (j, &g) in list.iter().enumerate() {
        let s = &splats[g as usize];
        let (lx0, lx1, ly0, ly1) = clip(&s.rect, x0, y0, tw, th);
        let [ca, cb, cc] = s.conic;
        for ly in ly0..ly1 {
            let dy = s.xy[1] - (R::c((y0 as usize + ly) as f64) + half);
            for lx in lx0..lx1 {
                let p = ly * TILE as usize + lx;
                if !alive[p] {
                    continue;
                }
                let dx = s.xy[0] - (R::c((x0 as usize + lx) as f64) + half);
                let power = half * (ca * dx * dx + cc * dy * dy) + cb * dx * dy;
                if power < zero {
                    continue;
                }
                let a = (s.opacity * (-power).exp()).min(amax);
                if a < amin {
                    continue;
                }
                let test_t = t[p] * (one - a);
                if test_t < tmin {
                    alive[p] = false;
                    done += 1;
                    continue;
                }
                let wgt = a * t[p];
                for c in 0..3 {
                    col[p][c] += wgt * s.color[c];
                }
                dep[p] += wgt * s.depth;
                t[p] = test_t;
                last[p] = j as u32 + 1;
            }
        }
        if done == total {
            break;
        }
    }
    for ly in 0..th as usize {
        for lx in 0..tw as usize {
            let p = ly * TILE as usize + lx;
            let o = ly * w as usize + x0 as usize + lx;
            let cov = one - t[p];
            out.rgb[o] = std::array::from_fn(|c| col[p][c] + t[p] * bg[c]);
            out.alpha[o] = cov;
            out.depth[o] = if cov > zero { dep[p] / cov } else { zero };
            out.final_t[o] = t[p];
            out.n_contrib[o] = last[p];
        }
    }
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

struct Images<'a, R> {
    d_rgb: &'a [[R; 3]],
    d_alpha: &'a [R],
    final_t: &'a [R],
    n_contrib: &'a [u32],
    width: u32,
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
    let tw = TILE.min(w - x0);
    let th = TILE.min(h - y0);
    let zero = R::c(0.0);
    let one = R::c(1.0);
    let half = R::c(0.5);
    let (amin, amax) = (R::c(ALPHA_MIN), R::c(ALPHA_MAX));
    let mut t = [zero; TP];
    let mut tfin = [zero; TP];
    let mut acc = [bg; TP];
    let mut dc = [[zero; 3]; TP];
    let mut da = [zero; TP];
    let mut last = [0u32; TP];
    let mut max_last = 0u32;
    for ly in 0..th as usize {
        for lx in 0..tw as usize {
            let p = ly * TILE as usize + lx;
            let o = ly * w as usize + x0 as usize + lx + y0 as usize * img.width as usize;
            t[p] = img.final_t[o];
            tfin[p] = img.final_t[o];
            dc[p] = img.d_rgb[o];
            da[p] = img.d_alpha[o];
            last[p] = img.n_contrib[o];
            max_last = max_last.max(last[p]);
        }
    }
    for j in (0..max_last as usize).rev() {
        let s = &splats[list[j] as usize];
        let (lx0, lx1, ly0, ly1) = clip(&s.rect, x0, y0, tw, th);
        let [ca, cb, cc] = s.conic;
        let mut g = [zero; 9];
        for ly in ly0..ly1 {
            let dy = s.xy[1] - (R::c((y0 as usize + ly) as f64) + half);
            for lx in lx0..lx1 {
                let p = ly * TILE as usize + lx;
                if j as u32 >= last[p] {
                    continue;
                }
                let dx = s.xy[0] - (R::c((x0 as usize + lx) as f64) + half);
                let power = half * (ca * dx * dx + cc * dy * dy) + cb * dx * dy;
                if power < zero {
                    continue;
                }
                let gauss = (-power).exp();
                let raw = s.opacity * gauss;
                let a = raw.min(amax);
                if a < amin {
                    continue;
                }
                let ti = t[p] / (one - a);
                let wgt = a * ti;
                let mut dl_da = da[p] * tfin[p] / (one - a);
                for c in 0..3 {
                    dl_da += ti * (s.color[c] - acc[p][c]) * dc[p][c];
                    g[6 + c] += wgt * dc[p][c];
                    acc[p][c] = a * s.color[c] + (one - a) * acc[p][c];
                }
                t[p] = ti;
                if raw <= amax {
                    g[5] += gauss * dl_da;
                    let dp = -a * dl_da;
                    g[0] += dp * (ca * dx + cb * dy);
                    g[1] += dp * (cb * dx + cc * dy);
                    g[2] += dp * half * dx * dx;
                    g[3] += dp * dx * dy;
                    g[4] += dp * half * dy * dy;
                }
            }
        }
        grads[j] = g;
    }
}
