//! Real spherical harmonics up to degree 3 (the 3DGS basis and sign convention) and
//! the derivative of the basis with respect to the (unnormalised) view direction.

use super::real::Real;

const C0: f64 = 0.282_094_791_773_878_14;
const C1: f64 = 0.488_602_511_902_919_9;
const C2: [f64; 5] = [
    1.092_548_430_592_079_2,
    -1.092_548_430_592_079_2,
    0.315_391_565_252_520_05,
    -1.092_548_430_592_079_2,
    0.546_274_215_296_039_6,
];
const C3: [f64; 7] = [
    -0.590_043_589_926_643_5,
    2.890_611_442_640_554,
    -0.457_045_799_464_465_8,
    0.373_176_332_590_115_4,
    -0.457_045_799_464_465_8,
    1.445_305_721_320_277,
    -0.590_043_589_926_643_5,
];

/// The SH basis at unit direction `d` for the first `n` (1, 4, 9 or 16) functions.
pub fn basis<R: Real>(d: [R; 3], n: usize, out: &mut [R; 16]) {
    let [x, y, z] = d;
    let c = R::c;
    out[0] = c(C0);
    if n > 1 {
        out[1] = -c(C1) * y;
        out[2] = c(C1) * z;
        out[3] = -c(C1) * x;
    }
    if n > 4 {
        let (xx, yy, zz) = (x * x, y * y, z * z);
        out[4] = c(C2[0]) * x * y;
        out[5] = c(C2[1]) * y * z;
        out[6] = c(C2[2]) * (c(2.0) * zz - xx - yy);
        out[7] = c(C2[3]) * x * z;
        out[8] = c(C2[4]) * (xx - yy);
    }
    if n > 9 {
        let (xx, yy, zz) = (x * x, y * y, z * z);
        out[9] = c(C3[0]) * y * (c(3.0) * xx - yy);
        out[10] = c(C3[1]) * x * y * z;
        out[11] = c(C3[2]) * y * (c(4.0) * zz - xx - yy);
        out[12] = c(C3[3]) * z * (c(2.0) * zz - c(3.0) * xx - c(3.0) * yy);
        out[13] = c(C3[4]) * x * (c(4.0) * zz - xx - yy);
        out[14] = c(C3[5]) * z * (xx - yy);
        out[15] = c(C3[6]) * x * (xx - c(3.0) * yy);
    }
}

/// Adds `w_k * dY_k/dd` over the first `n` basis functions to `g` (d = unit direction).
pub fn basis_grad<R: Real>(d: [R; 3], n: usize, w: &[R; 16], g: &mut [R; 3]) {
    let [x, y, z] = d;
    let c = R::c;
    let mut add = |k: usize, dx: R, dy: R, dz: R| {
        g[0] += w[k] * dx;
        g[1] += w[k] * dy;
        g[2] += w[k] * dz;
    };
    let zero = R::c(0.0);
    if n > 1 {
        add(1, zero, -c(C1), zero);
        add(2, zero, zero, c(C1));
        add(3, -c(C1), zero, zero);
    }
    if n > 4 {
        add(4, c(C2[0]) * y, c(C2[0]) * x, zero);
        add(5, zero, c(C2[1]) * z, c(C2[1]) * y);
        add(
            6,
            c(-2.0 * C2[2]) * x,
            c(-2.0 * C2[2]) * y,
            c(4.0 * C2[2]) * z,
        );
        add(7, c(C2[3]) * z, zero, c(C2[3]) * x);
        add(8, c(2.0 * C2[4]) * x, c(-2.0 * C2[4]) * y, zero);
    }
    if n > 9 {
        let (xx, yy, zz) = (x * x, y * y, z * z);
        add(
            9,
            c(6.0 * C3[0]) * x * y,
            c(C3[0]) * (c(3.0) * xx - c(3.0) * yy),
            zero,
        );
        add(10, c(C3[1]) * y * z, c(C3[1]) * x * z, c(C3[1]) * x * y);
        add(
            11,
            c(-2.0 * C3[2]) * x * y,
            c(C3[2]) * (c(4.0) * zz - xx - c(3.0) * yy),
            c(8.0 * C3[2]) * y * z,
        );
        add(
            12,
            c(-6.0 * C3[3]) * x * z,
            c(-6.0 * C3[3]) * y * z,
            c(C3[3]) * (c(6.0) * zz - c(3.0) * xx - c(3.0) * yy),
        );
        add(
            13,
            c(C3[4]) * (c(4.0) * zz - c(3.0) * xx - yy),
            c(-2.0 * C3[4]) * x * y,
            c(8.0 * C3[4]) * x * z,
        );
        add(
            14,
            c(2.0 * C3[5]) * x * z,
            c(-2.0 * C3[5]) * y * z,
            c(C3[5]) * (xx - yy),
        );
        add(
            15,
            c(C3[6]) * (c(3.0) * xx - c(3.0) * yy),
            c(-6.0 * C3[6]) * x * y,
            zero,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_gradient_matches_finite_differences() {
        let d = [0.3f64, -0.5, 0.81];
        let w: [f64; 16] = std::array::from_fn(|k| 0.1 * k as f64 - 0.7);
        let f = |d: [f64; 3]| {
            let mut b = [0.0; 16];
            basis(d, 16, &mut b);
            (0..16).map(|k| w[k] * b[k]).sum::<f64>()
        };
        let mut g = [0.0; 3];
        basis_grad(d, 16, &w, &mut g);
        for a in 0..3 {
            let (mut p, mut m) = (d, d);
            p[a] += 1e-6;
            m[a] -= 1e-6;
            let fd = (f(p) - f(m)) / 2e-6;
            assert!((fd - g[a]).abs() < 1e-7, "axis {a}: {fd} vs {}", g[a]);
        }
    }
}
