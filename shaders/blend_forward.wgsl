// Front-to-back blend of depth-sorted splats, one workgroup per 16x16 tile and one
// invocation per pixel. Mirrors raster::forward_tile on the CPU (same tests, same order).
// Layouts and alpha bounds come from splat.wgsl, bindings 0-3 from blend_common.wgsl
// (both prepended by gpu.rs).

// Per pixel: r, g, b, alpha.
@group(0) @binding(4) var<storage, read_write> out_rgba: array<vec4<f32>>;
// Per pixel: depth, final transmittance, n_contrib (bits), unused.
@group(0) @binding(5) var<storage, read_write> out_state: array<vec4<f32>>;

const T_MIN: f32 = 0.0001;
const BATCH: u32 = 128u;

var<workgroup> batch: array<Splat, 128>;
var<workgroup> done_count: atomic<u32>;

@compute @workgroup_size(16, 16, 1)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let tile = wg.y * frame.tiles_x + wg.x;
    let x = wg.x * 16u + lid.x;
    let y = wg.y * 16u + lid.y;
    let inside = x < frame.width && y < frame.height;
    let px = f32(x) + 0.5;
    let py = f32(y) + 0.5;
    let start = tile_start[tile];
    let end = tile_start[tile + 1u];
    var t = 1.0;
    var col = vec3<f32>(0.0);
    var dep = 0.0;
    var last = 0u;
    var live = inside;
    if li == 0u {
        atomicStore(&done_count, 0u);
    }
    if !inside {
        atomicAdd(&done_count, 1u);
    }
    workgroupBarrier();
    for (var base = start; base < end; base += BATCH) {
        // Every pixel finished: stop the whole tile (a uniform decision).
        if workgroupUniformLoad(&done_count) >= 256u {
            break;
        }
        let k = base + li;
        if li < BATCH && k < end {
            batch[li] = splats[entries[k]];
        }
        workgroupBarrier();
        let n = min(BATCH, end - base);
        for (var i = 0u; i < n; i++) {
            if !live {
                break;
            }
            let s = batch[i];
            if x < s.rect.x || x >= s.rect.z || y < s.rect.y || y >= s.rect.w {
                continue;
            }
            let dx = s.a.x - px;
            let dy = s.a.y - py;
            let power = (0.5 * s.a.z * dx + s.a.w * dy) * dx + 0.5 * s.b.x * dy * dy;
            let raw = s.b.y * exp(-power);
            let a = min(raw, ALPHA_MAX);
            if power < 0.0 || a < ALPHA_MIN {
                continue;
            }
            let test_t = t * (1.0 - a);
            if test_t < T_MIN {
                live = false;
                atomicAdd(&done_count, 1u);
                break;
            }
            let w = a * t;
            col += w * vec3<f32>(s.b.z, s.b.w, s.c.x);
            dep += w * s.c.y;
            t = test_t;
            last = base + i - start + 1u;
        }
        workgroupBarrier();
    }
    if inside {
        let o = y * frame.width + x;
        let cov = 1.0 - t;
        out_rgba[o] = vec4<f32>(col + t * frame.bg.xyz, cov);
        var d = 0.0;
        if cov > 0.0 {
            d = dep / cov;
        }
        out_state[o] = vec4<f32>(d, t, bitcast<f32>(last), 0.0);
    }
}
