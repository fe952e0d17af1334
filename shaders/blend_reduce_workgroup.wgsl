// The per-splat sum of blend_backward.wgsl for adapters without subgroups: a tree
// reduction over the 256 pixels in workgroup memory (9 barriers per splat and tile).

var<workgroup> red: array<array<f32, 256>, 9>;

fn accumulate(gi: u32, g_in: array<f32, 9>, li: u32) {
    var g = g_in;
    for (var k = 0u; k < 9u; k++) {
        red[k][li] = g[k];
    }
    workgroupBarrier();
    for (var step = 128u; step > 0u; step >>= 1u) {
        if li < step {
            for (var k = 0u; k < 9u; k++) {
                red[k][li] += red[k][li + step];
            }
        }
        workgroupBarrier();
    }
    if li < 9u {
        let v = red[li][0];
        if v != 0.0 {
            add_f32(gi * 9u + li, v);
        }
    }
    workgroupBarrier();
}

// The walk has barriers, so every invocation starts at the tile's last contributor.
fn loop_end(last: u32, tile_max: u32) -> u32 {
    return tile_max;
}
