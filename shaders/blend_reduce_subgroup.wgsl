// The per-splat sum of blend_backward.wgsl with subgroup operations: each subgroup sums
// its lanes in registers and one lane adds the result to the global total. No workgroup
// barrier per splat (on lavapipe a barrier switches every subgroup of the workgroup,
// which made the tree reduction of blend_reduce_workgroup.wgsl the backward's cost).

fn accumulate(gi: u32, g_in: array<f32, 9>, li: u32) {
    var g = g_in;
    var any_nonzero = false;
    for (var k = 0u; k < 9u; k++) {
        any_nonzero = any_nonzero || g[k] != 0.0;
    }
    // Most subgroups lie outside a splat's footprint: skip them whole.
    if !subgroupAny(any_nonzero) {
        return;
    }
    // The first active lane writes (naga has no subgroupElect).
    let first = subgroupExclusiveAdd(1u) == 0u;
    for (var k = 0u; k < 9u; k++) {
        let v = subgroupAdd(g[k]);
        if first && v != 0.0 {
            add_f32(gi * 9u + k, v);
        }
    }
}

// Nothing in the walk needs the whole workgroup, so each subgroup starts at its own
// pixels' last contributor instead of the tile's.
fn loop_end(last: u32, tile_max: u32) -> u32 {
    return subgroupMax(last);
}
