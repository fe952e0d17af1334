// Shared by blend_forward.wgsl and blend_backward.wgsl (src/render/gpu.rs prepends
// splat.wgsl and this file to each): the inputs both read.

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var<storage, read> splats: array<Splat>;
@group(0) @binding(2) var<storage, read> tile_start: array<u32>;
@group(0) @binding(3) var<storage, read> entries: array<u32>;
