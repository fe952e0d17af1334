// Layouts and constants shared by every shader (src/render/gpu.rs prepends this file):
// the projected splat the blend loops read, the blend's frame constants, the grid of
// the per-Gaussian and per-tile passes, and the bounds of src/render/mod.rs.

struct Splat {
    // x, y, conic a, conic b, conic c, opacity, r, g
    a: vec4<f32>,
    b: vec4<f32>,
    // b, depth, (unused), (unused)
    c: vec4<f32>,
    // pixel box [x0, y0, x1, y1)
    rect: vec4<u32>,
}

struct Frame {
    width: u32,
    height: u32,
    tiles_x: u32,
    _pad: u32,
    bg: vec4<f32>,
}

// What the binning passes iterate over: `n` items (Gaussians or tiles) on a 2D grid of
// workgroups `groups_x` wide (one dimension stops at 65535 groups).
struct Grid {
    n: u32,
    tiles_x: u32,
    ntiles: u32,
    groups_x: u32,
}

const ALPHA_MIN: f32 = 1.0 / 255.0;
const ALPHA_MAX: f32 = 0.99;
const TILE: u32 = 16u;

// True when `x` is neither NaN nor infinite, from its bits (compilers may assume that
// float comparisons never see NaN).
fn finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

// The tiles [x0, y0, x1, y1) a non-empty splat box touches (binning counts and scatter
// must agree on them exactly).
fn tile_range(rect: vec4<u32>) -> vec4<u32> {
    return vec4<u32>(rect.x / TILE, rect.y / TILE, (rect.z - 1u) / TILE + 1u, (rect.w - 1u) / TILE + 1u);
}
