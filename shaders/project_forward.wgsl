// Projection, one invocation per Gaussian: the splat of project::project_all (an empty
// box when culled) and, for each tile its box touches, one count in `tile_counts`
// (the first step of the binning).

@group(0) @binding(6) var<storage, read_write> out_splats: array<Splat>;
@group(0) @binding(7) var<storage, read_write> tile_counts: array<atomic<u32>>;

// The pixel box where alpha can reach 1/255 (project::footprint).
fn footprint(l: Local) -> vec4<u32> {
    let width = view.dims.x;
    let height = view.dims.y;
    let mid = 0.5 * (l.cov2.x + l.cov2.z);
    let det = l.cov2.x * l.cov2.z - l.cov2.y * l.cov2.y;
    let lmax = mid + sqrt(max(mid * mid - det, 0.0));
    let k = sqrt(2.0 * log(l.opacity / ALPHA_MIN));
    let r = k * sqrt(lmax);
    if !finite(r) {
        return vec4<u32>(0u, 0u, width, height);
    }
    let n = vec2<f32>(f32(width), f32(height));
    let lo = clamp(floor(l.xy - r - 0.5), vec2<f32>(0.0), n);
    let hi = clamp(ceil(l.xy + r - 0.5) + 1.0, vec2<f32>(0.0), n);
    return vec4<u32>(u32(lo.x), u32(lo.y), u32(hi.x), u32(hi.y));
}

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = grid_index(wg, lid);
    if i >= view.counts.x {
        return;
    }
    var l = local(i);
    var s: Splat;
    if l.visible {
        let color = max(l.raw_color, vec3<f32>(0.0));
        s.a = vec4<f32>(l.xy, l.conic.x, l.conic.y);
        s.b = vec4<f32>(l.conic.z, l.opacity, color.x, color.y);
        s.c = vec4<f32>(color.z, l.tcam.z, 0.0, 0.0);
        s.rect = footprint(l);
    }
    out_splats[i] = s;
    if s.rect.x < s.rect.z && s.rect.y < s.rect.w {
        let tr = tile_range(s.rect);
        for (var ty = tr.y; ty < tr.w; ty++) {
            for (var tx = tr.x; tx < tr.z; tx++) {
                atomicAdd(&tile_counts[ty * view.dims.z + tx], 1u);
            }
        }
    }
}
