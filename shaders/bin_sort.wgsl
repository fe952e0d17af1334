// One workgroup per tile sorts the tile's list by (depth bits, splat index), the order
// raster::bin gives on the CPU (depth, ties by index), so both backends blend the same
// lists. Bitonic network in the ascending-only form (a mirrored compare opens each
// stage, then half-cleaners), padded to a power of two with virtual +infinity keys;
// padding never moves, so compares against it are skipped. Lists up to LOCAL entries
// sort in workgroup memory; longer ones sort in place in global memory.

@group(0) @binding(0) var<uniform> grid: Grid;
@group(0) @binding(1) var<storage, read> tile_start: array<u32>;
@group(0) @binding(2) var<storage, read_write> entries: array<u32>;
@group(0) @binding(3) var<storage, read_write> depth_keys: array<u32>;

const LOCAL: u32 = 1024u;
var<workgroup> l_keys: array<u32, 1024>;
var<workgroup> l_ids: array<u32, 1024>;

// Invocations per tile: few, because the sort is barrier-bound on CPU implementations
// (lavapipe: 400x400/50k sorted in ~220 ms with 64 or 32, ~150 ms with 8); 32 is one
// warp on NVIDIA, so barriers stay cheap there too.
const THREADS: u32 = 32u;

// The compare of pair `q` of the step with distance `j` in the stage of size `k`.
fn pair(q: u32, j: u32, k: u32) -> vec2<u32> {
    let a = (q / j) * 2u * j + q % j;
    if j == k / 2u {
        // Mirrored compare: a with the element as far from the block's end.
        return vec2<u32>(a, (a / k) * k + k - 1u - a % k);
    }
    return vec2<u32>(a, a + j);
}

fn less(ka: u32, ia: u32, kb: u32, ib: u32) -> bool {
    return ka < kb || (ka == kb && ia < ib);
}

// The distance of the step after (k, j).
fn next_j(k: u32, j: u32) -> u32 {
    return select(j / 2u, k, j == 1u);
}

// Invocation `li` takes the `pp` consecutive pairs from `li * pp`: a step with distance
// j <= pp then stays inside the invocation's own 2 pp elements, so consecutive such
// steps need no barrier between them.
@compute @workgroup_size(32, 1, 1)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let t = wg.y * grid.groups_x + wg.x;
    if t >= grid.ntiles {
        return;
    }
    let lo = tile_start[t];
    let n = tile_start[t + 1u] - lo;
    if n < 2u {
        return;
    }
    var p = 2u;
    while p < n {
        p <<= 1u;
    }
    let half = p / 2u;
    let pp = max(half / THREADS, 1u);
    if n <= LOCAL {
        for (var e = li; e < n; e += THREADS) {
            l_keys[e] = depth_keys[lo + e];
            l_ids[e] = entries[lo + e];
        }
        workgroupBarrier();
        for (var k = 2u; k <= p; k <<= 1u) {
            for (var j = k / 2u; j > 0u; j >>= 1u) {
                for (var q = li * pp; q < min(li * pp + pp, half); q++) {
                    let ab = pair(q, j, k);
                    if ab.y < n && less(l_keys[ab.y], l_ids[ab.y], l_keys[ab.x], l_ids[ab.x]) {
                        let kk = l_keys[ab.x];
                        let ii = l_ids[ab.x];
                        l_keys[ab.x] = l_keys[ab.y];
                        l_ids[ab.x] = l_ids[ab.y];
                        l_keys[ab.y] = kk;
                        l_ids[ab.y] = ii;
                    }
                }
                if j > pp || next_j(k, j) > pp {
                    workgroupBarrier();
                }
            }
        }
        for (var e = li; e < n; e += THREADS) {
            depth_keys[lo + e] = l_keys[e];
            entries[lo + e] = l_ids[e];
        }
        return;
    }
    for (var k = 2u; k <= p; k <<= 1u) {
        for (var j = k / 2u; j > 0u; j >>= 1u) {
            for (var q = li * pp; q < min(li * pp + pp, half); q++) {
                let ab = pair(q, j, k);
                let a = lo + ab.x;
                let b = lo + ab.y;
                if ab.y < n && less(depth_keys[b], entries[b], depth_keys[a], entries[a]) {
                    let kk = depth_keys[a];
                    let ii = entries[a];
                    depth_keys[a] = depth_keys[b];
                    entries[a] = entries[b];
                    depth_keys[b] = kk;
                    entries[b] = ii;
                }
            }
            if j > pp || next_j(k, j) > pp {
                storageBarrier();
            }
        }
    }
}
