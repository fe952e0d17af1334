// One invocation per splat: writes the splat's index and depth key into the list of
// every tile its box touches, at the tile's start plus a per-tile atomic cursor. The
// order inside a tile is arbitrary here; bin_sort.wgsl puts it in depth order.

@group(0) @binding(0) var<uniform> grid: Grid;
@group(0) @binding(1) var<storage, read> splats: array<Splat>;
@group(0) @binding(2) var<storage, read> tile_start: array<u32>;
@group(0) @binding(3) var<storage, read_write> cursor: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> entries: array<u32>;
@group(0) @binding(5) var<storage, read_write> depth_keys: array<u32>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = (wg.y * grid.groups_x + wg.x) * 64u + lid.x;
    if i >= grid.n {
        return;
    }
    let s = splats[i];
    if !(s.rect.x < s.rect.z && s.rect.y < s.rect.w) {
        return;
    }
    // Visible depths are finite and >= NEAR > 0: their bits sort like the numbers.
    let key = bitcast<u32>(s.c.y);
    let tr = tile_range(s.rect);
    for (var ty = tr.y; ty < tr.w; ty++) {
        for (var tx = tr.x; tx < tr.z; tx++) {
            let t = ty * grid.tiles_x + tx;
            let k = tile_start[t] + atomicAdd(&cursor[t], 1u);
            entries[k] = i;
            depth_keys[k] = key;
        }
    }
}
