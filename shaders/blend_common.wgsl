// Shared by blend_forward.wgsl and blend_backward.wgsl (src/render/gpu.rs prepends it to
// each): the splat and frame layouts, the inputs both read, and the alpha bounds.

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

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var<storage, read> splats: array<Splat>;
@group(0) @binding(2) var<storage, read> tile_start: array<u32>;
@group(0) @binding(3) var<storage, read> entries: array<u32>;

const ALPHA_MIN: f32 = 0.003921569; // 1/255
const ALPHA_MAX: f32 = 0.99;
