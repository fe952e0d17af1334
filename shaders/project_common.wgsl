// Shared by project_forward.wgsl and project_backward.wgsl (src/render/gpu.rs prepends
// splat.wgsl and this file to each): the camera, the parameters, and `local`, which
// mirrors project::local on the CPU step by step (same culling, same dilation, same
// Jacobian clamp) so that both backends keep the same Gaussians.

struct View {
    // Rows of the world-to-camera rotation (xyz) with the translation in w.
    w0: vec4<f32>,
    w1: vec4<f32>,
    w2: vec4<f32>,
    campos: vec4<f32>,
    // fx, fy, cx, cy
    focal: vec4<f32>,
    // Limits of |x/z| and |y/z| in the Jacobian, unused, unused.
    lim: vec4<f32>,
    // width, height, tiles_x, tiles_y
    dims: vec4<u32>,
    // Gaussians, SH triples per Gaussian, 1 when anisotropic, workgroups per grid row.
    counts: vec4<u32>,
}

@group(0) @binding(0) var<uniform> view: View;
@group(0) @binding(1) var<storage, read> means: array<f32>;
@group(0) @binding(2) var<storage, read> log_scales: array<f32>;
@group(0) @binding(3) var<storage, read> rotations: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> logits: array<f32>;
@group(0) @binding(5) var<storage, read> sh: array<f32>;

const NEAR: f32 = 0.01;
const DILATION: f32 = 0.3;

const SH_C0: f32 = 0.28209479177387814;
const SH_C1: f32 = 0.4886025119029199;
const SH_C2: array<f32, 5> = array<f32, 5>(
    1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792,
    0.5462742152960396,
);
const SH_C3: array<f32, 7> = array<f32, 7>(
    -0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
    -0.4570457994644658, 1.445305721320277, -0.5900435899266435,
);

// Everything the forward pass computes for one Gaussian, kept for the backward pass.
struct Local {
    visible: bool,
    tcam: vec3<f32>,
    // Per axis: whether x/z (y/z) was clamped, and the limit used.
    clamped: vec2<bool>,
    clamp_lim: vec2<f32>,
    // Rows of the 2x3 Jacobian.
    j0: vec3<f32>,
    j1: vec3<f32>,
    cov2: vec3<f32>,
    conic: vec3<f32>,
    xy: vec2<f32>,
    opacity: f32,
    // Isotropic variance, or rotation rows, unit quaternion, its norm, per-axis
    // variances and the 3D covariance rows.
    var_iso: f32,
    r0: vec3<f32>,
    r1: vec3<f32>,
    r2: vec3<f32>,
    q: vec4<f32>,
    qn: f32,
    var3: vec3<f32>,
    s0: vec3<f32>,
    s1: vec3<f32>,
    s2: vec3<f32>,
    dir: vec3<f32>,
    dir_len: f32,
    raw_color: vec3<f32>,
}

// The workgroup grid's invocation index (2D grids hold more than 65535 groups).
fn grid_index(wg: vec3<u32>, lid: vec3<u32>) -> u32 {
    return (wg.y * view.counts.w + wg.x) * 64u + lid.x;
}

fn sigmoid(l: f32) -> f32 {
    return 1.0 / (1.0 + exp(-l));
}

// The SH basis at unit direction `d` for the first `n` (1, 4, 9 or 16) functions.
fn sh_basis(d: vec3<f32>, n: u32) -> array<f32, 16> {
    var o: array<f32, 16>;
    let x = d.x;
    let y = d.y;
    let z = d.z;
    o[0] = SH_C0;
    if n > 1u {
        o[1] = -SH_C1 * y;
        o[2] = SH_C1 * z;
        o[3] = -SH_C1 * x;
    }
    let xx = x * x;
    let yy = y * y;
    let zz = z * z;
    if n > 4u {
        o[4] = SH_C2[0] * x * y;
        o[5] = SH_C2[1] * y * z;
        o[6] = SH_C2[2] * (2.0 * zz - xx - yy);
        o[7] = SH_C2[3] * x * z;
        o[8] = SH_C2[4] * (xx - yy);
    }
    if n > 9u {
        o[9] = SH_C3[0] * y * (3.0 * xx - yy);
        o[10] = SH_C3[1] * x * y * z;
        o[11] = SH_C3[2] * y * (4.0 * zz - xx - yy);
        o[12] = SH_C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
        o[13] = SH_C3[4] * x * (4.0 * zz - xx - yy);
        o[14] = SH_C3[5] * z * (xx - yy);
        o[15] = SH_C3[6] * x * (xx - 3.0 * yy);
    }
    return o;
}

fn mean_of(i: u32) -> vec3<f32> {
    return vec3<f32>(means[3u * i], means[3u * i + 1u], means[3u * i + 2u]);
}

// Row `r` of a 2x3 matrix times a 3x3 matrix given by rows (a0, a1, a2).
fn row_times(r: vec3<f32>, a0: vec3<f32>, a1: vec3<f32>, a2: vec3<f32>) -> vec3<f32> {
    return r.x * a0 + r.y * a1 + r.z * a2;
}

fn local(i: u32) -> Local {
    var l: Local;
    l.visible = false;
    let m = mean_of(i);
    let w0 = view.w0.xyz;
    let w1 = view.w1.xyz;
    let w2 = view.w2.xyz;
    l.tcam = vec3<f32>(
        w0.x * m.x + w0.y * m.y + w0.z * m.z + view.w0.w,
        w1.x * m.x + w1.y * m.y + w1.z * m.z + view.w1.w,
        w2.x * m.x + w2.y * m.y + w2.z * m.z + view.w2.w,
    );
    let z = l.tcam.z;
    if !(finite(z) && z >= NEAR) {
        return l;
    }
    l.opacity = sigmoid(logits[i]);
    if !(finite(l.opacity) && l.opacity > ALPHA_MIN) {
        return l;
    }
    var tc = l.tcam.xy;
    for (var a = 0u; a < 2u; a++) {
        let r = l.tcam[a] / z;
        let lim = view.lim[a];
        if r > lim {
            l.clamped[a] = true;
            l.clamp_lim[a] = lim;
            tc[a] = lim * z;
        } else if r < -lim {
            l.clamped[a] = true;
            l.clamp_lim[a] = -lim;
            tc[a] = -lim * z;
        }
    }
    let fx = view.focal.x;
    let fy = view.focal.y;
    l.j0 = vec3<f32>(fx / z, 0.0, -fx * tc.x / (z * z));
    l.j1 = vec3<f32>(0.0, fy / z, -fy * tc.y / (z * z));
    if view.counts.z == 0u {
        l.var_iso = exp(2.0 * log_scales[i]);
        l.cov2 = vec3<f32>(
            l.j0.x * l.j0.x + l.j0.z * l.j0.z,
            l.j0.z * l.j1.z,
            l.j1.y * l.j1.y + l.j1.z * l.j1.z,
        ) * l.var_iso;
    } else {
        let q = rotations[i];
        let qn = sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w);
        if !(finite(qn) && qn > 1e-12) {
            l.q = vec4<f32>(1.0, 0.0, 0.0, 0.0);
            l.qn = 0.0;
        } else {
            l.q = q / qn;
            l.qn = qn;
        }
        let qw = l.q.x;
        let qx = l.q.y;
        let qy = l.q.z;
        let qz = l.q.w;
        l.r0 = vec3<f32>(1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy));
        l.r1 = vec3<f32>(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx));
        l.r2 = vec3<f32>(2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy));
        l.var3 = exp(2.0 * vec3<f32>(log_scales[3u * i], log_scales[3u * i + 1u], log_scales[3u * i + 2u]));
        let rv0 = l.r0 * l.var3;
        let rv1 = l.r1 * l.var3;
        let rv2 = l.r2 * l.var3;
        l.s0 = vec3<f32>(dot(rv0, l.r0), dot(rv0, l.r1), dot(rv0, l.r2));
        l.s1 = vec3<f32>(dot(rv1, l.r0), dot(rv1, l.r1), dot(rv1, l.r2));
        l.s2 = vec3<f32>(dot(rv2, l.r0), dot(rv2, l.r1), dot(rv2, l.r2));
        let t0 = row_times(l.j0, w0, w1, w2);
        let t1 = row_times(l.j1, w0, w1, w2);
        let ts0 = row_times(t0, l.s0, l.s1, l.s2);
        let ts1 = row_times(t1, l.s0, l.s1, l.s2);
        l.cov2 = vec3<f32>(dot(ts0, t0), dot(ts0, t1), dot(ts1, t1));
    }
    l.cov2.x += DILATION;
    l.cov2.z += DILATION;
    let det = l.cov2.x * l.cov2.z - l.cov2.y * l.cov2.y;
    if !(finite(det) && det > 0.0) {
        return l;
    }
    l.conic = vec3<f32>(l.cov2.z / det, -l.cov2.y / det, l.cov2.x / det);
    l.xy = vec2<f32>(view.focal.z + fx * l.tcam.x / z, view.focal.w + fy * l.tcam.y / z);
    if !(finite(l.xy.x) && finite(l.xy.y) && finite(l.conic.x) && finite(l.conic.y) && finite(l.conic.z)) {
        return l;
    }
    let d = m - view.campos.xyz;
    l.dir_len = max(sqrt(dot(d, d)), 1e-30);
    l.dir = d / l.dir_len;
    let nc = view.counts.y;
    var basis = sh_basis(l.dir, nc);
    l.raw_color = vec3<f32>(0.5);
    for (var k = 0u; k < nc; k++) {
        let o = 3u * (i * nc + k);
        l.raw_color += basis[k] * vec3<f32>(sh[o], sh[o + 1u], sh[o + 2u]);
    }
    l.visible = true;
    return l;
}
