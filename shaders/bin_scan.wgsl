// Exclusive prefix sum of the per-tile counts in one workgroup: each invocation sums a
// contiguous run of tiles, the 256 run totals are scanned in workgroup memory, and each
// invocation writes its run's starts. `tile_start[ntiles]` is the total; sums saturate
// at 0xffffffff so that an overflow shows there instead of wrapping.

@group(0) @binding(0) var<uniform> grid: Grid;
@group(0) @binding(1) var<storage, read> counts: array<u32>;
@group(0) @binding(2) var<storage, read_write> tile_start: array<u32>;

var<workgroup> sums: array<u32, 256>;

fn sat_add(a: u32, b: u32) -> u32 {
    return select(a + b, 0xffffffffu, a + b < a);
}

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(local_invocation_index) li: u32) {
    let nt = grid.ntiles;
    let per = (nt + 255u) / 256u;
    let lo = min(li * per, nt);
    let hi = min(lo + per, nt);
    var run = 0u;
    for (var t = lo; t < hi; t++) {
        run = sat_add(run, counts[t]);
    }
    sums[li] = run;
    workgroupBarrier();
    for (var off = 1u; off < 256u; off <<= 1u) {
        var v = sums[li];
        if li >= off {
            v = sat_add(v, sums[li - off]);
        }
        workgroupBarrier();
        sums[li] = v;
        workgroupBarrier();
    }
    // sums[li] is now inclusive; the run starts after the runs before it.
    var at = 0u;
    if li > 0u {
        at = sums[li - 1u];
    }
    for (var t = lo; t < hi; t++) {
        tile_start[t] = at;
        at = sat_add(at, counts[t]);
    }
    if li == 255u {
        tile_start[nt] = sums[255];
    }
}
