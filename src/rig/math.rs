//! Small f64 kernels the solvers share: rigid transforms, the weighted absolute-orientation
//! (Procrustes) fit in Horn's quaternion form, a 4x4 Jacobi eigen-solver, point-to-segment
//! distance and a tiny constrained least-squares for the weights.
//!
//! Horn's form is used instead of an SVD because it always returns a proper rotation
//! (reflections in the data cannot produce det = -1), and because a prior rotation enters as
//! `c q0 q0^T` added to the 4x4 matrix: when the points are collinear, coplanar, duplicated or
//! absent, the degenerate directions fall back to the prior instead of becoming arbitrary.

use glam::{DMat3, DQuat, DVec3};

/// A rigid transform x -> r x + t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid {
    /// Rotation.
    pub r: DQuat,
    /// Translation.
    pub t: DVec3,
}

impl Rigid {
    /// The identity transform.
    pub const IDENTITY: Rigid = Rigid {
        r: DQuat::IDENTITY,
        t: DVec3::ZERO,
    };
    /// Applies the transform to a point.
    pub fn apply(&self, x: DVec3) -> DVec3 {
        self.r * x + self.t
    }
    /// Composition `self ∘ o` (apply o first).
    pub fn mul(&self, o: &Rigid) -> Rigid {
        Rigid {
            r: (self.r * o.r).normalize(),
            t: self.r * o.t + self.t,
        }
    }
    /// The same transform as an affine matrix (cheaper to apply to many points).
    #[inline]
    pub fn affine(&self) -> glam::DAffine3 {
        glam::DAffine3::from_rotation_translation(self.r, self.t)
    }
    /// Rotation by `r` about the point `c`.
    pub fn about(r: DQuat, c: DVec3) -> Rigid {
        Rigid { r, t: c - r * c }
    }
}

/// A transform of points: rigid, or the same as an affine matrix.
pub trait PointMap {
    /// The image of point `x`.
    fn map_point(&self, x: DVec3) -> DVec3;
}

impl PointMap for Rigid {
    fn map_point(&self, x: DVec3) -> DVec3 {
        self.apply(x)
    }
}

impl PointMap for glam::DAffine3 {
    fn map_point(&self, x: DVec3) -> DVec3 {
        self.transform_point3(x)
    }
}

/// f32 triple to f64 vector.
pub fn v(p: [f32; 3]) -> DVec3 {
    DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

/// Eigen-decomposition of a symmetric N x N matrix by cyclic Jacobi rotations: the
/// eigenvalues and the eigenvectors as columns (`vecs[k][i]` is entry k of vector i).
fn jacobi<const N: usize>(m: [[f64; N]; N]) -> ([f64; N], [[f64; N]; N]) {
    let mut a = m;
    let mut vecs = [[0.0f64; N]; N];
    for (i, row) in vecs.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..30 {
        let off: f64 = (0..N)
            .flat_map(|i| (0..N).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        let scale: f64 = (0..N).map(|i| a[i][i] * a[i][i]).sum::<f64>() + off;
        if off <= 1e-30 * scale.max(1e-300) {
            break;
        }
        for p in 0..N - 1 {
            for q in p + 1..N {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                for k in 0..N {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in vecs.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    let mut vals = [0.0; N];
    for (i, x) in vals.iter_mut().enumerate() {
        *x = a[i][i];
    }
    (vals, vecs)
}

/// Unit eigenvector of the largest eigenvalue of a symmetric 4x4 matrix (Jacobi).
pub fn top_eigenvector4(m: [[f64; 4]; 4]) -> [f64; 4] {
    let (vals, vecs) = jacobi(m);
    let best = (0..4)
        .max_by(|&i, &j| vals[i].total_cmp(&vals[j]))
        .unwrap_or(0);
    let mut e = [vecs[0][best], vecs[1][best], vecs[2][best], vecs[3][best]];
    let n = e.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !(n > 0.0) || !n.is_finite() {
        return [1.0, 0.0, 0.0, 0.0];
    }
    for x in e.iter_mut() {
        *x /= n;
    }
    e
}

/// Eigenvalues and unit eigenvectors of a symmetric 3x3 matrix (Jacobi), largest first.
pub fn sym_eigen3(m: DMat3) -> ([f64; 3], [DVec3; 3]) {
    let rows = [0, 1, 2].map(|r| [0, 1, 2].map(|c| m.col(c)[r]));
    let (vals, vecs) = jacobi(rows);
    let mut order = [0, 1, 2];
    order.sort_by(|&i, &j| vals[j].total_cmp(&vals[i]));
    (
        order.map(|i| vals[i]),
        order.map(|i| DVec3::new(vecs[0][i], vecs[1][i], vecs[2][i])),
    )
}

/// Rotation maximising `tr(R H) + prior * (q . q0)^2` where `H = sum w a b^T` (source a,
/// target b): the weighted least-squares rotation taking a onto b, pulled toward `q0`.
pub fn rotation_from_covariance(h: DMat3, q0: DQuat, prior: f64) -> DQuat {
    // h.col(c).row(r) = H[r][c]; Horn's S_xy = sum a_x b_y = H[x][y].
    let s = |r: usize, c: usize| h.col(c)[r];
    let (sxx, sxy, sxz) = (s(0, 0), s(0, 1), s(0, 2));
    let (syx, syy, syz) = (s(1, 0), s(1, 1), s(1, 2));
    let (szx, szy, szz) = (s(2, 0), s(2, 1), s(2, 2));
    let mut n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let q0v = [q0.w, q0.x, q0.y, q0.z];
    for i in 0..4 {
        for j in 0..4 {
            n[i][j] += prior * q0v[i] * q0v[j];
        }
    }
    let e = top_eigenvector4(n);
    let q = DQuat::from_xyzw(e[1], e[2], e[3], e[0]).normalize();
    // Keep the hemisphere of the prior so sequences stay continuous.
    if q.dot(q0) < 0.0 {
        -q
    } else {
        q
    }
}

/// Normalised mean of rotations, each taken in the hemisphere of `reference` (the chordal
/// mean); None when they cancel out.
pub fn chordal_mean(qs: impl IntoIterator<Item = DQuat>, reference: DQuat) -> Option<DQuat> {
    let mut acc = glam::DVec4::ZERO;
    for q in qs {
        let q = if q.dot(reference) < 0.0 { -q } else { q };
        acc += glam::DVec4::new(q.x, q.y, q.z, q.w);
    }
    (acc.length_squared() >= 1e-20).then(|| {
        let a = acc.normalize();
        DQuat::from_xyzw(a.x, a.y, a.z, a.w)
    })
}

/// Weighted rigid fit with a free translation: (R, t) minimising `sum w |R a + t - b|^2`,
/// pulled toward `q0` by `prior` (relative to the spread of the data).
pub fn fit_rigid(src: &[DVec3], dst: &[DVec3], w: &[f64], q0: DQuat, prior: f64) -> Rigid {
    let sw: f64 = w.iter().sum();
    if !(sw > 0.0) {
        return Rigid {
            r: q0,
            t: DVec3::ZERO,
        };
    }
    let ca = src.iter().zip(w).map(|(a, w)| *a * *w).sum::<DVec3>() / sw;
    let cb = dst.iter().zip(w).map(|(b, w)| *b * *w).sum::<DVec3>() / sw;
    let mut h = DMat3::ZERO;
    let mut spread = 0.0;
    for ((a, b), w) in src.iter().zip(dst).zip(w) {
        let a = *a - ca;
        h += outer(a * *w, *b - cb);
        spread += w * a.length_squared();
    }
    // Coincident points, up to the rounding of their centroid, determine no rotation: the
    // covariance would be rounding noise, so the prior is kept.
    let noise = (1e-12 * ca.length().max(cb.length())).powi(2) * sw;
    let r = if spread <= noise {
        q0
    } else {
        rotation_from_covariance(h, q0, prior * spread.max(1e-300))
    };
    Rigid { r, t: cb - r * ca }
}

/// Outer product a b^T as a column-major matrix.
pub fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// Distance from `p` to the segment [a, b] (to `a` when the segment is a point).
pub fn segment_distance(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let d = b - a;
    let l2 = d.length_squared();
    let s = if l2 > 0.0 {
        ((p - a).dot(d) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + d * s)).length()
}

/// Buffers of [`simplex_qp`], kept between calls: the systems are tiny, so allocation
/// would rival the arithmetic.
#[derive(Default)]
pub struct QpScratch {
    w: Vec<f64>,
    free: Vec<usize>,
    sys: Vec<f64>,
    rhs: Vec<f64>,
    z: Vec<f64>,
    y: Vec<f64>,
}

/// Minimises `w^T Q w - 2 b^T w` subject to `w >= 0`, `sum w = 1` (`q` row-major c x c,
/// positive definite: callers add a ridge) by a primal active-set method: from equal
/// weights on `start` (the best single column when it is empty), solve on the free
/// weights with the sum held; step back to the first weight that would turn negative and
/// fix it at zero, or, when the solution is feasible, free the fixed weight whose
/// multiplier says the objective falls along it. The optimum does not depend on `start`;
/// a start near it (last solve's support) saves iterations.
/// The weights returned live in `sc`, whose buffers only save allocations between calls.
pub fn simplex_qp<'s>(
    q: &[f64],
    b: &[f64],
    c: usize,
    start: &[usize],
    sc: &'s mut QpScratch,
) -> &'s [f64] {
    let QpScratch {
        w,
        free,
        sys,
        rhs,
        z,
        y,
    } = sc;
    w.clear();
    w.resize(c, 0.0);
    free.clear();
    free.extend(start.iter().copied().filter(|&i| i < c));
    free.sort_unstable();
    free.dedup();
    if free.is_empty() {
        let Some(best) = (0..c)
            .min_by(|&i, &j| (q[i * c + i] - 2.0 * b[i]).total_cmp(&(q[j * c + j] - 2.0 * b[j])))
        else {
            return w;
        };
        free.push(best);
    }
    for &i in free.iter() {
        w[i] = 1.0 / free.len() as f64;
    }
    let scale = (0..c)
        .fold(0.0f64, |m, i| m.max(q[i * c + i].abs()))
        .max(1e-300);
    let fill = |sys: &mut Vec<f64>, free: &[usize]| {
        sys.clear();
        for &i in free {
            sys.extend(free.iter().map(|&j| q[i * c + j]));
        }
    };
    for _ in 0..4 * c {
        fill(sys, free);
        rhs.clear();
        rhs.extend(free.iter().map(|&i| b[i]));
        if !constrained_spd(sys, rhs, free.len(), z, y) {
            fill(sys, free);
            match constrained_kkt(sys, rhs, free.len()) {
                Some(s) => *z = s,
                None => break,
            }
        }
        if z.iter().all(|&x| x >= 0.0) {
            for (&i, &x) in free.iter().zip(z.iter()) {
                w[i] = x;
            }
            // Gradient Q w - b (half of it); on the free set it equals the sum's multiplier.
            let grad = |i: usize| free.iter().map(|&j| q[i * c + j] * w[j]).sum::<f64>() - b[i];
            let mu = free.iter().map(|&i| grad(i)).sum::<f64>() / free.len() as f64;
            let enter = (0..c)
                .filter(|i| !free.contains(i))
                .map(|i| (i, grad(i) - mu))
                .min_by(|x, y| x.1.total_cmp(&y.1));
            match enter {
                Some((i, l)) if l < -1e-12 * scale => free.push(i),
                _ => break,
            }
            continue;
        }
        // Move toward z until the first free weight reaches zero; fix it there.
        let (mut alpha, mut leave) = (1.0, 0);
        for (ii, (&i, &x)) in free.iter().zip(z.iter()).enumerate() {
            if x < 0.0 {
                let t = w[i] / (w[i] - x);
                if t < alpha {
                    (alpha, leave) = (t, ii);
                }
            }
        }
        for (&i, &x) in free.iter().zip(z.iter()) {
            w[i] += alpha * (x - w[i]);
        }
        w[free[leave]] = 0.0;
        free.remove(leave);
        let s: f64 = free.iter().map(|&i| w[i].max(0.0)).sum();
        for &i in free.iter() {
            w[i] = w[i].max(0.0) / s.max(1e-300);
        }
    }
    w
}

/// argmin `w^T A w - 2 b^T w` subject to `sum w = 1` into `w`: `w = A^-1 (b - mu 1)` with mu
/// set by the sum, from one Cholesky factor of the row-major m x m `a` (overwritten; `y`
/// is scratch). False when `a` is not clearly positive definite.
fn constrained_spd(a: &mut [f64], b: &[f64], m: usize, w: &mut Vec<f64>, y: &mut Vec<f64>) -> bool {
    if !cholesky(a, m) {
        return false;
    }
    w.clear();
    w.extend_from_slice(b);
    cholesky_solve(a, w, m);
    y.clear();
    y.resize(m, 1.0);
    cholesky_solve(a, y, m);
    let sy: f64 = y.iter().sum();
    if !(sy > 0.0) {
        return false;
    }
    let mu = (w.iter().sum::<f64>() - 1.0) / sy;
    w.iter_mut().zip(y.iter()).for_each(|(w, y)| *w -= mu * y);
    true
}

/// The same by elimination of the bordered system `[A 1; 1^T 0] [w; mu] = [b; 1]`, for a
/// matrix the Cholesky factor refuses.
fn constrained_kkt(a: &[f64], b: &[f64], m: usize) -> Option<Vec<f64>> {
    let dim = m + 1;
    let mut k = vec![0.0; dim * dim];
    let mut r = vec![0.0; dim];
    for i in 0..m {
        k[i * dim..i * dim + m].copy_from_slice(&a[i * m..(i + 1) * m]);
        k[i * dim + m] = 1.0;
        k[m * dim + i] = 1.0;
        r[i] = b[i];
    }
    r[m] = 1.0;
    let mut sol = solve_dense(&mut k, &mut r, dim)?;
    sol.truncate(m);
    Some(sol)
}

/// Gaussian elimination with partial pivoting on a row-major n x n system; None if singular.
pub fn solve_dense(a: &mut [f64], b: &mut [f64], n: usize) -> Option<Vec<f64>> {
    let scale = a.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-300);
    for col in 0..n {
        let piv =
            (col..n).max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()))?;
        if a[piv * n + col].abs() <= 1e-13 * scale {
            return None;
        }
        if piv != col {
            for k in 0..n {
                a.swap(piv * n + k, col * n + k);
            }
            b.swap(piv, col);
        }
        for row in col + 1..n {
            let f = a[row * n + col] / a[col * n + col];
            if f != 0.0 {
                for k in col..n {
                    a[row * n + k] -= f * a[col * n + k];
                }
                b[row] -= f * b[col];
            }
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let mut s = b[row];
        for k in row + 1..n {
            s -= a[row * n + k] * x[k];
        }
        x[row] = s / a[row * n + row];
    }
    Some(x)
}

/// Cholesky solve of a symmetric positive definite row-major n x n system (half the work
/// of [`solve_dense`]); None when a pivot is not clearly positive (singular or indefinite).
pub fn solve_spd(a: &mut [f64], b: &[f64], n: usize) -> Option<Vec<f64>> {
    cholesky(a, n).then(|| {
        let mut x = b.to_vec();
        cholesky_solve(a, &mut x, n);
        x
    })
}

/// Rows of the factor computed together, sharing the loads of each finished row above.
const BLOCK_ROWS: usize = 4;

/// Cholesky factor L (a = L L^T) in the lower triangle of row-major `a`, in place; false
/// when a pivot is not clearly positive (singular or indefinite). Rows go in blocks of
/// [`BLOCK_ROWS`]: left of the block's diagonal every row of the block takes its dot with
/// the same finished row at once; each entry is still exactly the row-by-row dot.
fn cholesky(a: &mut [f64], n: usize) -> bool {
    let scale = (0..n)
        .fold(0.0f64, |m, i| m.max(a[i * n + i].abs()))
        .max(1e-300);
    for i0 in (0..n).step_by(BLOCK_ROWS) {
        let end = (i0 + BLOCK_ROWS).min(n);
        // A short last block repeats its last row (its dots are computed and dropped).
        let rows: [usize; BLOCK_ROWS] = std::array::from_fn(|q| (i0 + q).min(end - 1));
        for j in 0..i0 {
            let rj = j * n;
            let s = {
                let m: &[f64] = a;
                dot_rows(rows.map(|i| &m[i * n..i * n + j]), &m[rj..rj + j])
            };
            for (i, sq) in (i0..end).zip(s) {
                a[i * n + j] = (a[i * n + j] - sq) / a[rj + j];
            }
        }
        for i in i0..end {
            for j in i0..=i {
                let (ri, rj) = (i * n, j * n);
                let s = a[ri + j] - dot(&a[ri..ri + j], &a[rj..rj + j]);
                if i == j {
                    if s <= 1e-13 * scale {
                        return false;
                    }
                    a[ri + i] = s.sqrt();
                } else {
                    a[ri + j] = s / a[rj + j];
                }
            }
        }
    }
    true
}

/// Solves L L^T x = b in place (`x` holds b) with the factor from [`cholesky`].
fn cholesky_solve(l: &[f64], x: &mut [f64], n: usize) {
    for i in 0..n {
        let s = x[i] - dot(&l[i * n..i * n + i], &x[..i]);
        x[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let s = x[i] - (i + 1..n).map(|k| l[k * n + i] * x[k]).sum::<f64>();
        x[i] = s / l[i * n + i];
    }
}

/// Dot product with four running sums (lets the compiler use vector registers).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    dot_rows([a], b)[0]
}

/// [`dot`] of each of `R` rows with `b`, all rows as long as `b`: the same four running
/// sums per row, interleaved, so each result is bit for bit the single dot.
fn dot_rows<const R: usize>(rows: [&[f64]; R], b: &[f64]) -> [f64; R] {
    let body = b.len() - b.len() % 4;
    let mut acc = [[0.0f64; 4]; R];
    for (c, y) in b[..body].chunks_exact(4).enumerate() {
        for (acc, row) in acc.iter_mut().zip(&rows) {
            let x = &row[4 * c..4 * c + 4];
            for l in 0..4 {
                acc[l] += x[l] * y[l];
            }
        }
    }
    std::array::from_fn(|q| {
        let tail: f64 = rows[q][body..]
            .iter()
            .zip(&b[body..])
            .map(|(x, y)| x * y)
            .sum();
        let acc = acc[q];
        (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `B B^T + ridge I` for a row-major n x n `b`: positive definite.
    fn gram_plus_ridge(b: &[f64], n: usize, ridge: f64) -> Vec<f64> {
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                a[i * n + j] = (0..n).map(|k| b[i * n + k] * b[j * n + k]).sum::<f64>()
                    + if i == j { ridge } else { 0.0 };
            }
        }
        a
    }

    #[test]
    fn cholesky_matches_elimination_and_refuses_indefinite_systems() {
        let n = 7;
        // A = B B^T + 0.1 I is positive definite.
        let bm: Vec<f64> = (0..n * n)
            .map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.3)
            .collect();
        let a = gram_plus_ridge(&bm, n, 0.1);
        let rhs: Vec<f64> = (0..n).map(|i| i as f64 - 2.5).collect();
        let x = solve_spd(&mut a.clone(), &rhs, n).expect("positive definite");
        let y = solve_dense(&mut a.clone(), &mut rhs.clone(), n).expect("regular");
        for (p, q) in x.iter().zip(&y) {
            assert!((p - q).abs() < 1e-9 * (1.0 + q.abs()), "{p} vs {q}");
        }
        // A negative diagonal entry: the matrix is indefinite.
        let mut ind = a.clone();
        ind[0] = -ind[0] - 10.0;
        assert!(solve_spd(&mut ind, &rhs, n).is_none());
        // Singular: a zero row and column.
        let mut sing = a;
        for k in 0..n {
            sing[2 * n + k] = 0.0;
            sing[k * n + 2] = 0.0;
        }
        assert!(solve_spd(&mut sing, &rhs, n).is_none());
    }

    #[test]
    fn blocked_cholesky_is_the_row_by_row_factor_bit_for_bit() {
        // The unblocked factor, one dot per entry, as reference.
        fn row_by_row(a: &mut [f64], n: usize) {
            for i in 0..n {
                for j in 0..=i {
                    let s = a[i * n + j] - dot(&a[i * n..i * n + j], &a[j * n..j * n + j]);
                    a[i * n + j] = if i == j { s.sqrt() } else { s / a[j * n + j] };
                }
            }
        }
        // Sizes below, at and between multiples of the block, up to a 40-bone skeleton's.
        for n in [1, 2, 3, 4, 5, 7, 8, 9, 13, 30, 87, 123] {
            let bm: Vec<f64> = (0..n * n)
                .map(|i| ((i * 7919 % 1013) as f64 / 1013.0 - 0.5) * 1.7)
                .collect();
            let mut a = gram_plus_ridge(&bm, n, 0.5);
            let mut want = a.clone();
            row_by_row(&mut want, n);
            assert!(cholesky(&mut a, n), "n = {n}");
            for i in 0..n {
                for j in 0..=i {
                    let (x, y) = (a[i * n + j], want[i * n + j]);
                    assert_eq!(x.to_bits(), y.to_bits(), "n = {n}, ({i}, {j}): {x} vs {y}");
                }
            }
        }
    }

    fn rot_err(a: DQuat, b: DQuat) -> f64 {
        a.angle_between(b)
    }

    #[test]
    fn recovers_general_rotation_and_translation() {
        let r = DQuat::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 2.1);
        let t = DVec3::new(0.3, -1.0, 2.0);
        let src: Vec<DVec3> = (0..20)
            .map(|i| DVec3::new((i as f64).sin(), (i as f64 * 0.7).cos(), i as f64 * 0.1))
            .collect();
        let dst: Vec<DVec3> = src.iter().map(|a| r * *a + t).collect();
        let f = fit_rigid(&src, &dst, &[1.0; 20], DQuat::IDENTITY, 1e-9);
        assert!(rot_err(f.r, r) < 1e-9);
        assert!((f.t - t).length() < 1e-9);
    }

    #[test]
    fn half_turns_are_recovered() {
        for axis in [
            DVec3::X,
            DVec3::Y,
            DVec3::Z,
            DVec3::new(1.0, 1.0, 0.0).normalize(),
        ] {
            let r = DQuat::from_axis_angle(axis, std::f64::consts::PI);
            let src = [DVec3::X, DVec3::Y, DVec3::Z, DVec3::new(0.3, -0.2, 0.9)];
            let dst: Vec<DVec3> = src.iter().map(|a| r * *a).collect();
            let f = fit_rigid(&src, &dst, &[1.0; 4], DQuat::IDENTITY, 1e-9);
            let err: f64 = src
                .iter()
                .zip(&dst)
                .map(|(a, b)| (f.apply(*a) - *b).length())
                .sum();
            assert!(err < 1e-8, "axis {axis}: {err}");
        }
    }

    #[test]
    fn reflected_data_still_gives_a_proper_rotation() {
        let src = [DVec3::X, DVec3::Y, DVec3::Z, DVec3::new(1.0, 1.0, 1.0)];
        let dst: Vec<DVec3> = src.iter().map(|a| DVec3::new(-a.x, a.y, a.z)).collect();
        let f = fit_rigid(&src, &dst, &[1.0; 4], DQuat::IDENTITY, 1e-9);
        let m = DMat3::from_quat(f.r);
        assert!((m.determinant() - 1.0).abs() < 1e-9);
        assert!(f.r.is_finite());
    }

    #[test]
    fn collinear_points_keep_the_prior_about_their_line() {
        let prior = DQuat::from_axis_angle(DVec3::X, 0.4);
        // Points on the x axis, rotated by 0.3 rad about z: the spin about x is undetermined.
        let r = DQuat::from_axis_angle(DVec3::Z, 0.3);
        let src: Vec<DVec3> = (0..5).map(|i| DVec3::X * i as f64).collect();
        let dst: Vec<DVec3> = src.iter().map(|a| r * *a).collect();
        let f = fit_rigid(&src, &dst, &[1.0; 5], prior, 1e-6);
        for (a, b) in src.iter().zip(&dst) {
            assert!((f.apply(*a) - *b).length() < 1e-5);
        }
        // The undetermined spin about the line follows the prior: the prior's y axis maps
        // like the prior does up to the determined part.
        let spin = (r.inverse() * f.r).to_axis_angle();
        assert!((spin.1 - 0.4).abs() < 1e-3, "spin {spin:?}");
    }

    #[test]
    fn coplanar_and_duplicate_points_fit_exactly() {
        let r = DQuat::from_axis_angle(DVec3::new(0.2, 1.0, 0.3).normalize(), 1.0);
        let mut src: Vec<DVec3> = (0..6)
            .map(|i| DVec3::new(i as f64 % 3.0, (i / 3) as f64, 0.0))
            .collect();
        src.extend(src.clone());
        let dst: Vec<DVec3> = src.iter().map(|a| r * *a).collect();
        let f = fit_rigid(&src, &dst, &vec![1.0; src.len()], DQuat::IDENTITY, 1e-9);
        assert!(rot_err(f.r, r) < 1e-7);
        // All points identical: only a translation is determined; rotation stays the prior.
        let same = vec![DVec3::ONE; 4];
        let moved = vec![DVec3::new(2.0, 1.0, 1.0); 4];
        let g = fit_rigid(&same, &moved, &[1.0; 4], DQuat::IDENTITY, 1e-6);
        assert!(rot_err(g.r, DQuat::IDENTITY) < 1e-9);
        assert!((g.apply(DVec3::ONE) - moved[0]).length() < 1e-12);
    }

    /// Random rigid fits on every kind of point set, at scales 1e-4 to 1e4: general and
    /// coplanar sets are recovered exactly; collinear sets are mapped exactly, the spin about
    /// their line following the prior; coincident points get the translation and the prior;
    /// reflected sets still give a proper rotation. Nothing returns NaN.
    #[test]
    fn rigid_fits_on_random_and_degenerate_point_sets() {
        let mut rng = crate::recon::rng::Rng::new(7);
        let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.uniform() as f64;
        for case in 0..400 {
            let scale = 10f64.powf(-4.0 + 8.0 * (case % 9) as f64 / 8.0);
            let axis = DVec3::new(u(-1.0, 1.0), u(-1.0, 1.0), u(-1.0, 1.0)).normalize_or(DVec3::Z);
            let r = DQuat::from_axis_angle(axis, u(0.0, std::f64::consts::PI));
            let t = DVec3::new(u(-1.0, 1.0), u(-1.0, 1.0), u(-1.0, 1.0)) * scale;
            let n = 3 + (case % 7);
            let dir = DVec3::new(u(-1.0, 1.0), u(-1.0, 1.0), u(-1.0, 1.0)).normalize_or(DVec3::X);
            let other = dir.any_orthonormal_vector();
            let kind = case % 5;
            let src: Vec<DVec3> = (0..n)
                .map(|_| {
                    let p = match kind {
                        0 | 4 => DVec3::new(u(-1.0, 1.0), u(-1.0, 1.0), u(-1.0, 1.0)),
                        1 => dir * u(-1.0, 1.0) + other * u(-1.0, 1.0),
                        2 => dir * u(-1.0, 1.0),
                        _ => DVec3::splat(0.25),
                    };
                    p * scale
                })
                .collect();
            let dst: Vec<DVec3> = src
                .iter()
                .map(|a| {
                    let b = r * *a + t;
                    if kind == 4 {
                        DVec3::new(-b.x, b.y, b.z)
                    } else {
                        b
                    }
                })
                .collect();
            let prior = DQuat::from_axis_angle(DVec3::Y, u(-1.0, 1.0));
            let f = fit_rigid(&src, &dst, &vec![1.0; n], prior, 1e-9);
            assert!(f.r.is_finite() && f.t.is_finite(), "case {case}: {f:?}");
            assert!(
                (f.r.length() - 1.0).abs() < 1e-9,
                "case {case}: not a unit quaternion"
            );
            let off = src
                .iter()
                .zip(&dst)
                .map(|(a, b)| (f.apply(*a) - *b).length())
                .fold(0.0, f64::max);
            match kind {
                // A few random points can be nearly collinear, which leaves the spin about
                // their line loosely held: the rotation itself is checked on larger sets.
                0 | 1 => assert!(
                    (n < 6 || rot_err(f.r, r) < 1e-5) && off < 1e-7 * scale,
                    "case {case} (kind {kind}, scale {scale:e}): rotation off by {}, points by {off:e}",
                    rot_err(f.r, r)
                ),
                2 | 3 => assert!(off < 1e-6 * scale, "case {case} (kind {kind}): points off by {off:e}"),
                _ => {}
            }
            if kind == 3 {
                // Compared as quaternions: acos near 1 is too coarse for this bound.
                let gap = (f.r - prior).length().min((f.r + prior).length());
                assert!(
                    gap < 1e-9,
                    "case {case}: coincident points left the prior by {gap:e}"
                );
            }
        }
    }

    #[test]
    fn sym_eigen3_decomposes_rank_deficient_matrices() {
        // A hinge-like normal matrix: rank 2 with a known null axis.
        let axis = DVec3::new(1.0, 2.0, 2.0) / 3.0;
        let u = axis.any_orthonormal_vector();
        let w = axis.cross(u);
        let m = outer(u, u) * 5.0 + outer(w, w) * 2.0;
        let (vals, vecs) = sym_eigen3(m);
        assert!((vals[0] - 5.0).abs() < 1e-12 && (vals[1] - 2.0).abs() < 1e-12);
        assert!(vals[2].abs() < 1e-12);
        assert!(vecs[2].dot(axis).abs() > 1.0 - 1e-12);
        for (l, e) in vals.iter().zip(vecs) {
            assert!((m * e - e * *l).length() < 1e-12);
        }
    }

    #[test]
    fn simplex_qp_finds_the_best_point_of_the_simplex() {
        // Against every support: the best feasible equality-constrained solution.
        let c = 6;
        for seed in 0..40u64 {
            let r = |k: u64| (((seed * 131 + k) * 2_654_435_761) % 1000) as f64 / 500.0 - 1.0;
            let bm: Vec<f64> = (0..c * c).map(|i| r(i as u64)).collect();
            let mut q = vec![0.0; c * c];
            for i in 0..c {
                for j in 0..c {
                    q[i * c + j] = (0..c).map(|k| bm[i * c + k] * bm[j * c + k]).sum::<f64>()
                        + if i == j { 1e-3 } else { 0.0 };
                }
            }
            let b: Vec<f64> = (0..c).map(|i| r(100 + i as u64)).collect();
            let f = |w: &[f64]| {
                (0..c)
                    .map(|i| w[i] * ((0..c).map(|j| q[i * c + j] * w[j]).sum::<f64>() - 2.0 * b[i]))
                    .sum::<f64>()
            };
            let mut best = f64::INFINITY;
            for mask in 1..(1u32 << c) {
                let idx: Vec<usize> = (0..c).filter(|i| mask >> i & 1 == 1).collect();
                let m = idx.len();
                let a: Vec<f64> = idx
                    .iter()
                    .flat_map(|&i| idx.iter().map(move |&j| (i, j)))
                    .map(|(i, j)| q[i * c + j])
                    .collect();
                let rhs: Vec<f64> = idx.iter().map(|&i| b[i]).collect();
                if let Some(z) = constrained_kkt(&a, &rhs, m) {
                    if z.iter().all(|&x| x >= 0.0) {
                        let mut w = vec![0.0; c];
                        idx.iter().zip(&z).for_each(|(&i, &x)| w[i] = x);
                        best = best.min(f(&w));
                    }
                }
            }
            let mut sc = QpScratch::default();
            let w = simplex_qp(&q, &b, c, &[], &mut sc).to_vec();
            // Any start reaches the same optimum.
            let warm = simplex_qp(
                &q,
                &b,
                c,
                &[seed as usize % c, (seed as usize + 3) % c],
                &mut sc,
            );
            assert!(f(warm) <= best + 1e-9 * best.abs().max(1.0));
            assert!(w.iter().all(|&x| x >= 0.0), "negative weight: {w:?}");
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert!(
                f(&w) <= best + 1e-9 * best.abs().max(1.0),
                "{} against {best}",
                f(&w)
            );
        }
    }

    #[test]
    fn simplex_qp_respects_constraints() {
        // Unconstrained optimum (2, -1) -> constrained to the simplex: (1, 0).
        let q = [1.0, 0.0, 0.0, 1.0];
        let mut sc = QpScratch::default();
        let w = simplex_qp(&q, &[2.0, -1.0], 2, &[], &mut sc);
        assert!((w[0] - 1.0).abs() < 1e-12 && w[1].abs() < 1e-12);
        let w = simplex_qp(&q, &[0.7, 0.3], 2, &[1], &mut sc);
        assert!((w[0] - 0.7).abs() < 1e-12 && (w[1] - 0.3).abs() < 1e-12);
    }

    #[test]
    fn segment_distance_cases() {
        let (a, b) = (DVec3::ZERO, DVec3::X * 2.0);
        assert!((segment_distance(DVec3::new(1.0, 1.0, 0.0), a, b) - 1.0).abs() < 1e-12);
        assert!((segment_distance(DVec3::new(3.0, 0.0, 0.0), a, b) - 1.0).abs() < 1e-12);
        assert!((segment_distance(DVec3::Y, a, a) - 1.0).abs() < 1e-12);
    }
}
