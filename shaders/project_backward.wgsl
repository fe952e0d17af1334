// Backward of the projection, one invocation per Gaussian: chains the per-splat 2D
// gradients of blend_backward.wgsl to the parameters, as project::backward_one on the
// CPU (the same `local` recomputed, the same clamp rules). Culled Gaussians and those
// with no 2D gradient keep the zeros the output buffers start with.

// 9 per splat: du, dv, da, db, dc, dopacity, dr, dg, db.
@group(0) @binding(6) var<storage, read> d2: array<f32>;
@group(0) @binding(7) var<storage, read_write> g_means: array<f32>;
@group(0) @binding(8) var<storage, read_write> g_scales: array<f32>;
@group(0) @binding(9) var<storage, read_write> g_rot: array<vec4<f32>>;
@group(0) @binding(10) var<storage, read_write> g_logits: array<f32>;
@group(0) @binding(11) var<storage, read_write> g_sh: array<f32>;

// sum_k w_k dY_k/dd over the first `n` basis functions (sh::basis_grad).
fn sh_basis_grad(d: vec3<f32>, n: u32, w_in: array<f32, 16>) -> vec3<f32> {
    var w = w_in;
    let x = d.x;
    let y = d.y;
    let z = d.z;
    var g = vec3<f32>(0.0);
    if n > 1u {
        g += w[1] * vec3<f32>(0.0, -SH_C1, 0.0);
        g += w[2] * vec3<f32>(0.0, 0.0, SH_C1);
        g += w[3] * vec3<f32>(-SH_C1, 0.0, 0.0);
    }
    let xx = x * x;
    let yy = y * y;
    let zz = z * z;
    if n > 4u {
        g += w[4] * vec3<f32>(SH_C2[0] * y, SH_C2[0] * x, 0.0);
        g += w[5] * vec3<f32>(0.0, SH_C2[1] * z, SH_C2[1] * y);
        g += w[6] * vec3<f32>(-2.0 * SH_C2[2] * x, -2.0 * SH_C2[2] * y, 4.0 * SH_C2[2] * z);
        g += w[7] * vec3<f32>(SH_C2[3] * z, 0.0, SH_C2[3] * x);
        g += w[8] * vec3<f32>(2.0 * SH_C2[4] * x, -2.0 * SH_C2[4] * y, 0.0);
    }
    if n > 9u {
        g += w[9] * vec3<f32>(6.0 * SH_C3[0] * x * y, SH_C3[0] * (3.0 * xx - 3.0 * yy), 0.0);
        g += w[10] * vec3<f32>(SH_C3[1] * y * z, SH_C3[1] * x * z, SH_C3[1] * x * y);
        g += w[11] * vec3<f32>(-2.0 * SH_C3[2] * x * y, SH_C3[2] * (4.0 * zz - xx - 3.0 * yy), 8.0 * SH_C3[2] * y * z);
        g += w[12] * vec3<f32>(-6.0 * SH_C3[3] * x * z, -6.0 * SH_C3[3] * y * z, SH_C3[3] * (6.0 * zz - 3.0 * xx - 3.0 * yy));
        g += w[13] * vec3<f32>(SH_C3[4] * (4.0 * zz - 3.0 * xx - yy), -2.0 * SH_C3[4] * x * y, 8.0 * SH_C3[4] * x * z);
        g += w[14] * vec3<f32>(2.0 * SH_C3[5] * x * z, -2.0 * SH_C3[5] * y * z, SH_C3[5] * (xx - yy));
        g += w[15] * vec3<f32>(SH_C3[6] * (3.0 * xx - 3.0 * yy), -6.0 * SH_C3[6] * x * y, 0.0);
    }
    return g;
}

// sum_ab a[a][b] m[a][b] of two 3x3 matrices given by rows.
fn contract(a0: vec3<f32>, a1: vec3<f32>, a2: vec3<f32>, m0: vec3<f32>, m1: vec3<f32>, m2: vec3<f32>) -> f32 {
    return dot(a0, m0) + dot(a1, m1) + dot(a2, m2);
}

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = grid_index(wg, lid);
    if i >= view.counts.x {
        return;
    }
    var d: array<f32, 9>;
    var any_nonzero = false;
    for (var k = 0u; k < 9u; k++) {
        d[k] = d2[9u * i + k];
        any_nonzero = any_nonzero || d[k] != 0.0;
    }
    if !any_nonzero {
        return;
    }
    var l = local(i);
    if !l.visible {
        return;
    }
    let nc = view.counts.y;
    g_logits[i] = d[5] * l.opacity * (1.0 - l.opacity);
    // Colour: the clamp at 0 stops the gradient of a clamped channel.
    let dcol = select(vec3<f32>(0.0), vec3<f32>(d[6], d[7], d[8]), l.raw_color >= vec3<f32>(0.0));
    var basis = sh_basis(l.dir, nc);
    var w: array<f32, 16>;
    for (var k = 0u; k < nc; k++) {
        let o = 3u * (i * nc + k);
        let g = dcol * basis[k];
        g_sh[o] = g.x;
        g_sh[o + 1u] = g.y;
        g_sh[o + 2u] = g.z;
        w[k] = sh[o] * dcol.x + sh[o + 1u] * dcol.y + sh[o + 2u] * dcol.z;
    }
    let gdir = sh_basis_grad(l.dir, nc, w);
    var g_mean = (gdir - l.dir * dot(l.dir, gdir)) / l.dir_len;
    // Conic -> 2D covariance: dS = -Q dQ Q with dQ symmetric (b appears twice in Q).
    let q0 = vec2<f32>(l.conic.x, l.conic.y);
    let q1 = vec2<f32>(l.conic.y, l.conic.z);
    let gq0 = vec2<f32>(d[2], d[3] * 0.5);
    let gq1 = vec2<f32>(d[3] * 0.5, d[4]);
    let m10 = gq0.x * q0 + gq0.y * q1;
    let m11 = gq1.x * q0 + gq1.y * q1;
    let gs0 = -(q0.x * m10 + q0.y * m11);
    let gs1 = -(q1.x * m10 + q1.y * m11);
    // 2D covariance -> Jacobian (and 3D covariance).
    let j0 = l.j0;
    let j1 = l.j1;
    let w0 = view.w0.xyz;
    let w1 = view.w1.xyz;
    let w2 = view.w2.xyz;
    var dj0: vec3<f32>;
    var dj1: vec3<f32>;
    if view.counts.z == 0u {
        let jj = vec3<f32>(j0.x * j0.x + j0.z * j0.z, j0.z * j1.z, j1.y * j1.y + j1.z * j1.z);
        let dvar = gs0.x * jj.x + 2.0 * gs0.y * jj.y + gs1.y * jj.z;
        g_scales[i] = dvar * 2.0 * l.var_iso;
        dj0 = 2.0 * l.var_iso * (gs0.x * j0 + gs0.y * j1);
        dj1 = 2.0 * l.var_iso * (gs1.x * j0 + gs1.y * j1);
    } else {
        let t0 = row_times(j0, w0, w1, w2);
        let t1 = row_times(j1, w0, w1, w2);
        // dSigma = T^T G T; dT = 2 G T Sigma; dJ = dT W^T.
        let gt0 = gs0.x * t0 + gs0.y * t1;
        let gt1 = gs1.x * t0 + gs1.y * t1;
        let ds0 = t0.x * gt0 + t1.x * gt1;
        let ds1 = t0.y * gt0 + t1.y * gt1;
        let ds2 = t0.z * gt0 + t1.z * gt1;
        let gts0 = row_times(gt0, l.s0, l.s1, l.s2);
        let gts1 = row_times(gt1, l.s0, l.s1, l.s2);
        dj0 = 2.0 * vec3<f32>(dot(gts0, w0), dot(gts0, w1), dot(gts0, w2));
        dj1 = 2.0 * vec3<f32>(dot(gts1, w0), dot(gts1, w1), dot(gts1, w2));
        // Sigma = R D R^T: dD_kk = (R^T dS R)_kk, dR = 2 dS R D.
        let c0 = vec3<f32>(l.r0.x, l.r1.x, l.r2.x);
        let c1 = vec3<f32>(l.r0.y, l.r1.y, l.r2.y);
        let c2 = vec3<f32>(l.r0.z, l.r1.z, l.r2.z);
        let dsc0 = vec3<f32>(dot(ds0, c0), dot(ds1, c0), dot(ds2, c0));
        let dsc1 = vec3<f32>(dot(ds0, c1), dot(ds1, c1), dot(ds2, c1));
        let dsc2 = vec3<f32>(dot(ds0, c2), dot(ds1, c2), dot(ds2, c2));
        let gsc = vec3<f32>(dot(c0, dsc0), dot(c1, dsc1), dot(c2, dsc2)) * 2.0 * l.var3;
        g_scales[3u * i] = gsc.x;
        g_scales[3u * i + 1u] = gsc.y;
        g_scales[3u * i + 2u] = gsc.z;
        // Row a of dR: 2 (dS R)_a * var.
        let dr0 = 2.0 * vec3<f32>(dsc0.x, dsc1.x, dsc2.x) * l.var3;
        let dr1 = 2.0 * vec3<f32>(dsc0.y, dsc1.y, dsc2.y) * l.var3;
        let dr2 = 2.0 * vec3<f32>(dsc0.z, dsc1.z, dsc2.z) * l.var3;
        if l.qn > 0.0 {
            let qw = l.q.x;
            let qx = l.q.y;
            let qy = l.q.z;
            let qz = l.q.w;
            let gw = contract(dr0, dr1, dr2,
                vec3<f32>(0.0, -2.0 * qz, 2.0 * qy),
                vec3<f32>(2.0 * qz, 0.0, -2.0 * qx),
                vec3<f32>(-2.0 * qy, 2.0 * qx, 0.0));
            let gx = contract(dr0, dr1, dr2,
                vec3<f32>(0.0, 2.0 * qy, 2.0 * qz),
                vec3<f32>(2.0 * qy, -4.0 * qx, -2.0 * qw),
                vec3<f32>(2.0 * qz, 2.0 * qw, -4.0 * qx));
            let gy = contract(dr0, dr1, dr2,
                vec3<f32>(-4.0 * qy, 2.0 * qx, 2.0 * qw),
                vec3<f32>(2.0 * qx, 0.0, 2.0 * qz),
                vec3<f32>(-2.0 * qw, 2.0 * qz, -4.0 * qy));
            let gz = contract(dr0, dr1, dr2,
                vec3<f32>(-4.0 * qz, -2.0 * qw, 2.0 * qx),
                vec3<f32>(2.0 * qw, -4.0 * qz, 2.0 * qy),
                vec3<f32>(2.0 * qx, 2.0 * qy, 0.0));
            let gq = vec4<f32>(gw, gx, gy, gz);
            g_rot[i] = (gq - l.q * dot(gq, l.q)) / l.qn;
        }
    }
    // Jacobian and centre -> camera-space point.
    let x = l.tcam.x;
    let y = l.tcam.y;
    let z = l.tcam.z;
    let f = view.focal.xy;
    var dt = vec3<f32>(d[0] * f.x / z, d[1] * f.y / z, 0.0);
    dt.z -= d[0] * f.x * x / (z * z) + d[1] * f.y * y / (z * z);
    dt.z -= dj0.x * f.x / (z * z) + dj1.y * f.y / (z * z);
    let dj2 = vec2<f32>(dj0.z, dj1.z);
    let jz = vec2<f32>(j0.z, j1.z);
    for (var a = 0u; a < 2u; a++) {
        let tc = -jz[a] * z * z / f[a];
        let dtc = -dj2[a] * f[a] / (z * z);
        dt.z += dj2[a] * 2.0 * f[a] * tc / (z * z * z);
        if l.clamped[a] {
            dt.z += dtc * l.clamp_lim[a];
        } else {
            dt[a] += dtc;
        }
    }
    g_mean += dt.x * w0 + dt.y * w1 + dt.z * w2;
    g_means[3u * i] = g_mean.x;
    g_means[3u * i + 1u] = g_mean.y;
    g_means[3u * i + 2u] = g_mean.z;
}
