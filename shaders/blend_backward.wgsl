// Reverse of blend_forward.wgsl: one workgroup per 16x16 tile walks the tile's splats
// back to front, each invocation undoing its pixel's blend (as raster::backward_tile on
// the CPU). `accumulate` (blend_reduce_subgroup.wgsl or blend_reduce_workgroup.wgsl,
// prepended by gpu.rs) sums the 9 per-splat gradients over the tile's pixels and adds
// them to the splat's totals with `add_f32`; `loop_end` (same files) says how far back
// the walk starts.
// Layouts and alpha bounds come from splat.wgsl, bindings 0-3 from blend_common.wgsl
// (both prepended by gpu.rs).

// Per pixel: final transmittance, n_contrib (bits), unused, unused.
@group(0) @binding(4) var<storage, read> pix_state: array<vec2<f32>>;
// Per pixel: dL/dr, dL/dg, dL/db, dL/dalpha.
@group(0) @binding(5) var<storage, read> d_pix: array<vec4<f32>>;
// 9 f32 (as bits) per splat: du, dv, da, db, dc, dopacity, dr, dg, db.
@group(0) @binding(6) var<storage, read_write> grads: array<atomic<u32>>;


var<workgroup> max_last: atomic<u32>;

// Adds `v` to the f32 stored as bits at `grads[i]` (compare-and-swap: portable f32 atomics).
fn add_f32(i: u32, v: f32) {
    var old = atomicLoad(&grads[i]);
    loop {
        let r = atomicCompareExchangeWeak(&grads[i], old, bitcast<u32>(bitcast<f32>(old) + v));
        if r.exchanged {
            break;
        }
        old = r.old_value;
    }
}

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
    var t = 0.0;
    var tfin = 0.0;
    var last = 0u;
    var dc = vec3<f32>(0.0);
    var da = 0.0;
    var acc = frame.bg.xyz;
    if li == 0u {
        atomicStore(&max_last, 0u);
    }
    workgroupBarrier();
    if inside {
        let o = y * frame.width + x;
        let st = pix_state[o];
        t = st.x;
        tfin = st.x;
        last = bitcast<u32>(st.y);
        let d = d_pix[o];
        dc = d.xyz;
        da = d.w;
        atomicMax(&max_last, last);
    }
    let n = loop_end(last, workgroupUniformLoad(&max_last));
    for (var jj = n; jj > 0u; jj--) {
        let j = jj - 1u;
        let gi = entries[start + j];
        let s = splats[gi];
        var g: array<f32, 9>;
        let in_rect = x >= s.rect.x && x < s.rect.z && y >= s.rect.y && y < s.rect.w;
        if inside && in_rect && j < last {
            let dx = s.a.x - px;
            let dy = s.a.y - py;
            let bdy = s.a.w * dy;
            let power = (0.5 * s.a.z * dx + bdy) * dx + 0.5 * s.b.x * dy * dy;
            let gauss = exp(-power);
            let raw = s.b.y * gauss;
            let a = min(raw, ALPHA_MAX);
            if power >= 0.0 && a >= ALPHA_MIN {
                let col = vec3<f32>(s.b.z, s.b.w, s.c.x);
                let inv = 1.0 / (1.0 - a);
                let ti = t * inv;
                let w = a * ti;
                let dl_da = da * tfin * inv + ti * dot(col - acc, dc);
                g[6] = w * dc.x;
                g[7] = w * dc.y;
                g[8] = w * dc.z;
                acc = a * col + (1.0 - a) * acc;
                t = ti;
                if raw <= ALPHA_MAX {
                    g[5] = gauss * dl_da;
                    let dp = -a * dl_da;
                    g[0] = dp * (s.a.z * dx + bdy);
                    g[1] = dp * (s.a.w * dx + s.b.x * dy);
                    g[2] = dp * 0.5 * dx * dx;
                    g[3] = dp * dx * dy;
                    g[4] = dp * 0.5 * dy * dy;
                }
            }
        }
        accumulate(gi, g, li);
    }
}
