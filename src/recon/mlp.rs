//! A small fully connected network with a hand-written backward pass on `sgemm`.
//!
//! Rows are samples. Hidden layers use ReLU, the output is linear, and one optional skip
//! connection concatenates the network input to a hidden layer's input (NeRF style).
//! All parameters live in one flat vector so a single Adam group can update them.

use super::rng::Rng;

/// Shape of an [`Mlp`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MlpConfig {
    /// Input features per sample.
    pub input: usize,
    /// Hidden width.
    pub width: usize,
    /// Number of hidden layers (at least 1).
    pub depth: usize,
    /// Output features per sample.
    pub output: usize,
    /// Hidden layer index (1..depth) whose input also receives the network input.
    pub skip: Option<usize>,
    /// Scale of the output layer's initial weights: small values start the network near zero.
    pub out_scale: f32,
}

/// A multilayer perceptron with flat parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    /// Its shape.
    pub config: MlpConfig,
    /// Weights (row-major [in x out]) then biases, layer by layer.
    pub params: Vec<f32>,
    layers: Vec<Layer>,
}

#[derive(Clone, Debug, PartialEq)]
struct Layer {
    din: usize,
    dout: usize,
    w: usize,
    b: usize,
}

/// Activations kept by [`Mlp::forward`] for [`Mlp::backward`].
#[derive(Debug, Default)]
pub struct Tape {
    n: usize,
    /// inputs[l]: the [n x din_l] input of layer l (ReLU outputs, with the skip columns).
    inputs: Vec<Vec<f32>>,
}

fn layout(c: &MlpConfig) -> (Vec<Layer>, usize) {
    let mut layers = Vec::with_capacity(c.depth + 1);
    let mut off = 0;
    for l in 0..=c.depth {
        let mut din = if l == 0 { c.input } else { c.width };
        if l > 0 && c.skip == Some(l) {
            din += c.input;
        }
        let dout = if l == c.depth { c.output } else { c.width };
        layers.push(Layer {
            din,
            dout,
            w: off,
            b: off + din * dout,
        });
        off += din * dout + dout;
    }
    (layers, off)
}

/// C = alpha * A B + beta * C with explicit strides (row stride, column stride).
#[allow(clippy::too_many_arguments)]
fn gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    (rsa, csa): (usize, usize),
    b: &[f32],
    (rsb, csb): (usize, usize),
    beta: f32,
    c: &mut [f32],
    rsc: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    // Bounds the raw-pointer access below: the last element each operand touches.
    assert!(k == 0 || a.len() > (m - 1) * rsa + (k - 1) * csa);
    assert!(k == 0 || b.len() > (k - 1) * rsb + (n - 1) * csb);
    assert!(c.len() > (m - 1) * rsc + (n - 1));
    // SAFETY: the asserts above keep every index inside the slices; c does not alias a or b
    // because it is borrowed mutably.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            rsa as isize,
            csa as isize,
            b.as_ptr(),
            rsb as isize,
            csb as isize,
            beta,
            c.as_mut_ptr(),
            rsc as isize,
            1,
        );
    }
}

impl Mlp {
    /// A network with He-uniform hidden weights, zero biases and a scaled output layer.
    pub fn new(config: MlpConfig, seed: u64) -> Self {
        let (layers, len) = layout(&config);
        let mut params = vec![0.0; len];
        let mut rng = Rng::new(seed);
        for (l, ly) in layers.iter().enumerate() {
            let bound = (6.0 / ly.din.max(1) as f32).sqrt();
            let s = if l == config.depth {
                config.out_scale
            } else {
                1.0
            };
            for w in &mut params[ly.w..ly.b] {
                *w = s * bound * (2.0 * rng.uniform() - 1.0);
            }
        }
        Mlp {
            config,
            params,
            layers,
        }
    }

    /// Rebuilds a network from its shape and saved parameters; None when the count is wrong.
    pub fn from_params(config: MlpConfig, params: Vec<f32>) -> Option<Self> {
        let (layers, len) = layout(&config);
        (params.len() == len).then_some(Mlp {
            config,
            params,
            layers,
        })
    }

    /// Number of parameters.
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    /// Output for `n` rows of `x` ([n x input]); the tape keeps what backward needs.
    pub fn forward(&self, x: &[f32], n: usize, tape: &mut Tape) -> Vec<f32> {
        let c = &self.config;
        assert_eq!(x.len(), n * c.input, "MLP input is not n x input");
        tape.n = n;
        tape.inputs.resize_with(self.layers.len(), Vec::new);
        {
            let i0 = &mut tape.inputs[0];
            i0.clear();
            i0.extend_from_slice(x);
        }
        let mut out = Vec::new();
        for (l, ly) in self.layers.iter().enumerate() {
            let last = l + 1 == self.layers.len();
            let (before, after) = tape.inputs.split_at_mut(l + 1);
            let input = &before[l];
            let (z, stride) = if last {
                out = vec![0.0; n * ly.dout];
                (&mut out, ly.dout)
            } else {
                let next = &mut after[0];
                let dnext = self.layers[l + 1].din;
                next.clear();
                next.resize(n * dnext, 0.0);
                (next, dnext)
            };
            let bias = &self.params[ly.b..ly.b + ly.dout];
            for r in 0..n {
                z[r * stride..r * stride + ly.dout].copy_from_slice(bias);
            }
            gemm(
                n,
                ly.din,
                ly.dout,
                input,
                (ly.din, 1),
                &self.params[ly.w..ly.b],
                (ly.dout, 1),
                1.0,
                z,
                stride,
            );
            if !last {
                for r in 0..n {
                    for v in &mut z[r * stride..r * stride + ly.dout] {
                        *v = v.max(0.0);
                    }
                    if stride > ly.dout {
                        z[r * stride + ly.dout..(r + 1) * stride]
                            .copy_from_slice(&x[r * c.input..(r + 1) * c.input]);
                    }
                }
            }
        }
        out
    }

    /// Accumulates parameter gradients into `grad` (same layout as `params`) from the output
    /// gradient `dy` ([n x output]); returns the input gradient [n x input].
    pub fn backward(&self, tape: &Tape, dy: &[f32], grad: &mut [f32]) -> Vec<f32> {
        let n = tape.n;
        let c = &self.config;
        assert_eq!(
            dy.len(),
            n * c.output,
            "MLP output gradient is not n x output"
        );
        assert_eq!(
            grad.len(),
            self.params.len(),
            "MLP gradient has the wrong length"
        );
        let mut dx = vec![0.0; n * c.input];
        // dz: gradient w.r.t. the current layer's pre-activation, [n x dout] dense.
        let mut dz = dy.to_vec();
        for l in (0..self.layers.len()).rev() {
            let ly = &self.layers[l];
            let input = &tape.inputs[l];
            // dW += input^T dz
            gemm(
                ly.din,
                n,
                ly.dout,
                input,
                (1, ly.din),
                &dz,
                (ly.dout, 1),
                1.0,
                &mut grad[ly.w..ly.b],
                ly.dout,
            );
            let db = &mut grad[ly.b..ly.b + ly.dout];
            for r in 0..n {
                for (g, d) in db.iter_mut().zip(&dz[r * ly.dout..(r + 1) * ly.dout]) {
                    *g += d;
                }
            }
            // din = dz W^T
            let mut din = vec![0.0; n * ly.din];
            gemm(
                n,
                ly.dout,
                ly.din,
                &dz,
                (ly.dout, 1),
                &self.params[ly.w..ly.b],
                (1, ly.dout),
                0.0,
                &mut din,
                ly.din,
            );
            if l == 0 {
                for (a, b) in dx.iter_mut().zip(&din) {
                    *a += b;
                }
                break;
            }
            let h = self.layers[l - 1].dout;
            let mut next = vec![0.0; n * h];
            for r in 0..n {
                let row = &din[r * ly.din..(r + 1) * ly.din];
                let act = &input[r * ly.din..r * ly.din + h];
                // ReLU mask as a bit mask (g where a > 0, else +0.0): the branch-free form
                // vectorises; the branch was most of this function's time.
                for ((o, g), a) in next[r * h..(r + 1) * h].iter_mut().zip(row).zip(act) {
                    let keep = (-i32::from(*a > 0.0)) as u32;
                    *o = f32::from_bits(g.to_bits() & keep);
                }
                if ly.din > h {
                    for (o, g) in dx[r * c.input..(r + 1) * c.input].iter_mut().zip(&row[h..]) {
                        *o += g;
                    }
                }
            }
            dz = next;
        }
        dx
    }
}

/// Width of the encoding of `d` features with `freqs` frequencies: the input itself
/// plus a sine and a cosine per frequency.
pub fn encoded_dim(d: usize, freqs: usize) -> usize {
    d * (1 + 2 * freqs)
}

/// NeRF positional encoding gamma(x) = (x, sin(2^l pi x), cos(2^l pi x)) for l < freqs,
/// appended row by row to `out`.
pub fn encode(x: &[f32], freqs: usize, out: &mut Vec<f32>) {
    out.extend_from_slice(x);
    for l in 0..freqs {
        let f = std::f32::consts::PI * (1u64 << l) as f32;
        out.extend(x.iter().map(|v| (f * v).sin()));
        out.extend(x.iter().map(|v| (f * v).cos()));
    }
}

/// Gradient of one encoded row with respect to its input `x`, given `dg` = dL/dgamma(x).
pub fn encode_backward(x: &[f32], freqs: usize, dg: &[f32], dx: &mut [f32]) {
    let d = x.len();
    for (o, g) in dx.iter_mut().zip(&dg[..d]) {
        *o += g;
    }
    for l in 0..freqs {
        let f = std::f32::consts::PI * (1u64 << l) as f32;
        let s = &dg[d * (1 + 2 * l)..d * (2 + 2 * l)];
        let co = &dg[d * (2 + 2 * l)..d * (3 + 2 * l)];
        for i in 0..d {
            let a = f * x[i];
            dx[i] += f * (s[i] * a.cos() - co[i] * a.sin());
        }
    }
}

/// Milliseconds for one forward + backward of a `batch` x `input` batch, best of `reps`.
pub fn time_forward_backward(config: &MlpConfig, batch: usize, reps: usize) -> f64 {
    let mlp = Mlp::new(config.clone(), 1);
    let mut rng = Rng::new(2);
    let x: Vec<f32> = (0..batch * config.input).map(|_| rng.normal()).collect();
    let dy: Vec<f32> = (0..batch * config.output).map(|_| rng.normal()).collect();
    let mut grad = vec![0.0; mlp.num_params()];
    let mut tape = Tape::default();
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) {
        let t0 = std::time::Instant::now();
        let y = mlp.forward(&x, batch, &mut tape);
        let dx = mlp.backward(&tape, &dy, &mut grad);
        std::hint::black_box((y, dx));
        best = best.min(t0.elapsed().as_secs_f64() * 1e3);
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Slow, obvious f64 forward of the same network (the reference for both the f32 forward
    /// and the finite differences).
    fn reference(mlp: &Mlp, p: &[f64], x: &[f64], n: usize) -> Vec<f64> {
        let c = &mlp.config;
        let mut out = Vec::new();
        for r in 0..n {
            let xr = &x[r * c.input..(r + 1) * c.input];
            let mut h: Vec<f64> = xr.to_vec();
            for (l, ly) in mlp.layers.iter().enumerate() {
                if l > 0 && c.skip == Some(l) {
                    h.extend_from_slice(xr);
                }
                let mut z = p[ly.b..ly.b + ly.dout].to_vec();
                for i in 0..ly.din {
                    for j in 0..ly.dout {
                        z[j] += h[i] * p[ly.w + i * ly.dout + j];
                    }
                }
                if l + 1 < mlp.layers.len() {
                    z.iter_mut().for_each(|v| *v = v.max(0.0));
                }
                h = z;
            }
            out.extend(h);
        }
        out
    }

    fn small(skip: Option<usize>) -> (Mlp, Vec<f32>, Vec<f32>, usize) {
        let c = MlpConfig {
            input: 5,
            width: 7,
            depth: 3,
            output: 4,
            skip,
            out_scale: 1.0,
        };
        let mut mlp = Mlp::new(c, 3);
        let mut rng = Rng::new(9);
        // Non-zero biases so the test exercises them.
        for l in &mlp.layers {
            for b in &mut mlp.params[l.b..l.b + l.dout] {
                *b = 0.3 * rng.normal();
            }
        }
        let n = 6;
        let x: Vec<f32> = (0..n * 5).map(|_| rng.normal()).collect();
        let g: Vec<f32> = (0..n * 4).map(|_| rng.normal()).collect();
        (mlp, x, g, n)
    }

    fn check_gradients(skip: Option<usize>) {
        let (mlp, x, g, n) = small(skip);
        let mut tape = Tape::default();
        let y = mlp.forward(&x, n, &mut tape);
        let p64: Vec<f64> = mlp.params.iter().map(|&v| v as f64).collect();
        let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();
        let g64: Vec<f64> = g.iter().map(|&v| v as f64).collect();
        let y64 = reference(&mlp, &p64, &x64, n);
        for (a, b) in y.iter().zip(&y64) {
            assert!((*a as f64 - b).abs() < 1e-4, "forward {a} vs reference {b}");
        }
        let mut grad = vec![0.0; mlp.num_params()];
        let dx = mlp.backward(&tape, &g, &mut grad);
        let loss = |p: &[f64], x: &[f64]| -> f64 {
            reference(&mlp, p, x, n)
                .iter()
                .zip(&g64)
                .map(|(a, b)| a * b)
                .sum()
        };
        let eps = 1e-6;
        let mut worst = 0.0f64;
        for i in 0..p64.len() {
            let mut a = p64.clone();
            let mut b = p64.clone();
            a[i] += eps;
            b[i] -= eps;
            let fd = (loss(&a, &x64) - loss(&b, &x64)) / (2.0 * eps);
            worst = worst.max((fd - grad[i] as f64).abs() / (1.0 + fd.abs()));
        }
        for i in 0..x64.len() {
            let mut a = x64.clone();
            let mut b = x64.clone();
            a[i] += eps;
            b[i] -= eps;
            let fd = (loss(&p64, &a) - loss(&p64, &b)) / (2.0 * eps);
            worst = worst.max((fd - dx[i] as f64).abs() / (1.0 + fd.abs()));
        }
        assert!(worst < 1e-4, "worst relative gradient error {worst}");
    }

    #[test]
    fn backward_matches_finite_differences() {
        check_gradients(None);
    }

    #[test]
    fn backward_matches_finite_differences_with_skip() {
        check_gradients(Some(2));
    }

    #[test]
    fn backward_accumulates_into_existing_gradient() {
        let (mlp, x, g, n) = small(Some(2));
        let mut tape = Tape::default();
        mlp.forward(&x, n, &mut tape);
        let mut once = vec![0.0; mlp.num_params()];
        mlp.backward(&tape, &g, &mut once);
        let mut twice = once.clone();
        mlp.backward(&tape, &g, &mut twice);
        for (a, b) in once.iter().zip(&twice) {
            assert!((2.0 * a - b).abs() < 1e-5);
        }
    }

    #[test]
    fn empty_batch_gives_empty_output() {
        let (mlp, _, _, _) = small(None);
        let mut tape = Tape::default();
        let y = mlp.forward(&[], 0, &mut tape);
        assert!(y.is_empty());
        let mut grad = vec![0.0; mlp.num_params()];
        let dx = mlp.backward(&tape, &[], &mut grad);
        assert!(dx.is_empty());
        assert!(grad.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn from_params_rejects_wrong_count() {
        let (mlp, _, _, _) = small(None);
        assert!(Mlp::from_params(mlp.config.clone(), vec![0.0; 3]).is_none());
        let back = Mlp::from_params(mlp.config.clone(), mlp.params.clone()).unwrap();
        assert_eq!(back, mlp);
    }

    #[test]
    fn encoding_gradient_matches_finite_differences() {
        let x = [0.3f32, -0.7];
        let freqs = 4;
        let dg: Vec<f32> = (0..encoded_dim(2, freqs))
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        let f = |x: &[f32]| -> f64 {
            let mut e = Vec::new();
            encode(x, freqs, &mut e);
            e.iter()
                .zip(&dg)
                .map(|(a, b)| (*a as f64) * (*b as f64))
                .sum()
        };
        let mut dx = [0.0f32; 2];
        encode_backward(&x, freqs, &dg, &mut dx);
        for i in 0..2 {
            let eps = 1e-3;
            let mut a = x;
            let mut b = x;
            a[i] += eps;
            b[i] -= eps;
            let fd = (f(&a) - f(&b)) / (2.0 * eps as f64);
            assert!(
                (fd - dx[i] as f64).abs() < 2e-2 * (1.0 + fd.abs()),
                "{fd} vs {}",
                dx[i]
            );
        }
        let mut e = Vec::new();
        encode(&x, freqs, &mut e);
        assert_eq!(e.len(), encoded_dim(2, freqs));
    }
}
