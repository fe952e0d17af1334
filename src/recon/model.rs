//! The dynamic scene: canonical isotropic Gaussians, control nodes and the motion MLP
//! F(gamma(p_k), gamma(t)) -> (T_k, quaternion residual on identity).

use super::mlp::{encode, encode_backward, encoded_dim, Mlp, MlpConfig, Tape};
use super::nodes::{self, Binding, Motion, Nodes};
use crate::render::{LogScales, Params};
use crate::scene::{Gaussians, Sequence};

/// MLP outputs per node: translation (3) and quaternion residual (4).
pub const MOTION_OUT: usize = 7;

/// Everything that is learnt.
#[derive(Clone, Debug)]
pub struct Model {
    /// Canonical Gaussians (isotropic, identity rotations).
    pub gaussians: Params<f32>,
    /// Control nodes.
    pub nodes: Nodes,
    /// Motion network.
    pub mlp: Mlp,
    /// Positional-encoding frequencies of node positions.
    pub pos_freqs: usize,
    /// Positional-encoding frequencies of time.
    pub time_freqs: usize,
    /// Which nodes drive each Gaussian.
    pub binding: Binding,
    /// ARAP neighbours of each node.
    pub neighbours: Vec<Vec<u32>>,
}

/// The motion of all nodes at a batch of times, with what backward needs.
pub struct MotionBatch {
    /// Times, in batch order.
    pub times: Vec<f32>,
    /// Per time: node motion.
    pub motions: Vec<Motion>,
    /// Raw quaternions per time per node.
    pub quats: Vec<Vec<[f32; 4]>>,
    /// MLP inputs (rows: time-major, then node).
    input: Vec<f32>,
    tape: Tape,
}

/// Gradients of a loss with respect to a [`MotionBatch`]'s translations and rotations.
pub struct MotionGrads {
    /// Per time per node: dL/dT.
    pub t: Vec<Vec<[f32; 3]>>,
    /// Per time per node: dL/dR.
    pub r: Vec<Vec<nodes::Mat3>>,
}

impl MotionGrads {
    /// Zero gradients for a batch.
    pub fn zeros(b: &MotionBatch) -> Self {
        let m = b.motions.first().map_or(0, |m| m.translation.len());
        MotionGrads {
            t: vec![vec![[0.0; 3]; m]; b.times.len()],
            r: vec![vec![[[0.0; 3]; 3]; m]; b.times.len()],
        }
    }
}

/// MLP shape for the given encodings.
pub fn mlp_config(pos_freqs: usize, time_freqs: usize, width: usize, depth: usize) -> MlpConfig {
    MlpConfig {
        input: encoded_dim(3, pos_freqs) + encoded_dim(1, time_freqs),
        width,
        depth,
        output: MOTION_OUT,
        skip: (depth >= 4).then_some(depth / 2),
        out_scale: 1e-2,
    }
}

impl Model {
    /// Rebinds Gaussians to their nearest nodes and recomputes ARAP neighbours.
    pub fn rebind(&mut self) {
        self.binding = nodes::knn(&self.gaussians.means, &self.nodes.positions, nodes::K);
        self.neighbours = nodes::node_neighbours(&self.nodes.positions, 10);
    }

    /// Runs the MLP for every node at each of `times`.
    pub fn motion(&self, times: &[f32]) -> MotionBatch {
        let m = self.nodes.len();
        let din = self.mlp.config.input;
        let mut input = Vec::with_capacity(times.len() * m * din);
        let mut tenc = Vec::new();
        for &t in times {
            tenc.clear();
            encode(&[2.0 * t - 1.0], self.time_freqs, &mut tenc);
            for p in &self.nodes.positions {
                encode(p, self.pos_freqs, &mut input);
                input.extend_from_slice(&tenc);
            }
        }
        let mut tape = Tape::default();
        let y = self.mlp.forward(&input, times.len() * m, &mut tape);
        let mut motions = Vec::with_capacity(times.len());
        let mut quats = Vec::with_capacity(times.len());
        for ti in 0..times.len() {
            let mut tr = Vec::with_capacity(m);
            let mut rot = Vec::with_capacity(m);
            let mut qs = Vec::with_capacity(m);
            for k in 0..m {
                let o = &y[(ti * m + k) * MOTION_OUT..(ti * m + k + 1) * MOTION_OUT];
                tr.push([o[0], o[1], o[2]]);
                let q = [1.0 + o[3], o[4], o[5], o[6]];
                rot.push(nodes::quat_to_mat(q));
                qs.push(q);
            }
            motions.push(Motion {
                translation: tr,
                rotation: rot,
            });
            quats.push(qs);
        }
        MotionBatch {
            times: times.to_vec(),
            motions,
            quats,
            input,
            tape,
        }
    }

    /// Backpropagates motion gradients into the MLP (accumulated into `mlp_grad`) and the
    /// node positions (added to `node_grad`).
    pub fn motion_backward(
        &self,
        b: &MotionBatch,
        g: &MotionGrads,
        mlp_grad: &mut [f32],
        node_grad: &mut [[f32; 3]],
    ) {
        let m = self.nodes.len();
        let mut dy = vec![0.0f32; b.times.len() * m * MOTION_OUT];
        for ti in 0..b.times.len() {
            for k in 0..m {
                let o = &mut dy[(ti * m + k) * MOTION_OUT..(ti * m + k + 1) * MOTION_OUT];
                o[..3].copy_from_slice(&g.t[ti][k]);
                let dq = nodes::quat_to_mat_backward(b.quats[ti][k], &g.r[ti][k]);
                o[3..].copy_from_slice(&dq);
            }
        }
        let dx = self.mlp.backward(&b.tape, &dy, mlp_grad);
        let din = self.mlp.config.input;
        let pe = encoded_dim(3, self.pos_freqs);
        for row in 0..b.times.len() * m {
            let k = row % m;
            let x = &b.input[row * din..row * din + 3];
            let mut d = [0.0f32; 3];
            encode_backward(x, self.pos_freqs, &dx[row * din..row * din + pe], &mut d);
            for a in 0..3 {
                node_grad[k][a] += d[a];
            }
        }
    }

    /// Deformed node positions p_k + T_k for one motion.
    pub fn deformed_nodes(&self, motion: &Motion) -> Vec<[f32; 3]> {
        self.nodes
            .positions
            .iter()
            .zip(&motion.translation)
            .map(|(p, t)| [p[0] + t[0], p[1] + t[1], p[2] + t[2]])
            .collect()
    }

    /// Gaussians warped by one motion (means replaced, everything else shared).
    pub fn deformed_gaussians(&self, motion: &Motion) -> Params<f32> {
        let w = nodes::weights(&self.gaussians.means, &self.nodes, &self.binding);
        let means = nodes::warp(
            &self.gaussians.means,
            &self.nodes,
            &self.binding,
            &w,
            motion,
        );
        Params {
            means,
            ..self.gaussians.clone()
        }
    }

    /// The hand-off to rigging: deformed Gaussian centres and deformed nodes at `times`
    /// (the skeleton candidates), and the canonical Gaussians (the elements).
    pub fn trajectories(&self, times: &[f32]) -> (Sequence, Sequence) {
        let mut gs = Vec::with_capacity(times.len());
        let mut ns = Vec::with_capacity(times.len());
        for chunk in times.chunks(8) {
            let b = self.motion(chunk);
            for m in &b.motions {
                gs.push(self.deformed_gaussians(m).means);
                ns.push(self.deformed_nodes(m));
            }
        }
        let seq = |frames: Vec<Vec<[f32; 3]>>| Sequence {
            times: times.to_vec(),
            n: frames.first().map_or(0, |f| f.len()),
            positions: frames.into_iter().flatten().collect(),
            faces: Vec::new(),
        };
        (seq(gs), seq(ns))
    }

    /// The canonical Gaussians as the scene type.
    pub fn canonical(&self) -> Gaussians {
        Gaussians::from(&self.gaussians)
    }

    /// Isotropic log-scales (the model never holds anisotropic ones).
    pub fn log_scales(&self) -> &[f32] {
        match &self.gaussians.log_scales {
            LogScales::Isotropic(s) => s,
            LogScales::Anisotropic(_) => &[],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Model {
        let mut rng = crate::recon::rng::Rng::new(3);
        let n = 20;
        let gaussians = Params {
            means: (0..n)
                .map(|_| [rng.normal(), rng.normal(), rng.normal()])
                .collect(),
            log_scales: LogScales::Isotropic(vec![-2.0; n]),
            rotations: vec![[1.0, 0.0, 0.0, 0.0]; n],
            opacity_logits: vec![0.0; n],
            sh_degree: 0,
            sh: vec![[0.0; 3]; n],
        };
        let nodes = Nodes::new(
            (0..6)
                .map(|_| [rng.normal(), rng.normal(), rng.normal()])
                .collect(),
            0.7,
        );
        let mut cfg = mlp_config(3, 2, 16, 3);
        cfg.out_scale = 0.5;
        let mut m = Model {
            gaussians,
            nodes,
            mlp: Mlp::new(cfg, 1),
            pos_freqs: 3,
            time_freqs: 2,
            binding: Binding {
                k: 0,
                idx: Vec::new(),
            },
            neighbours: Vec::new(),
        };
        m.rebind();
        m
    }

    /// Loss = sum of g . deformed nodes at two times; checks the MLP + node-position chain.
    #[test]
    fn motion_backward_matches_finite_differences() {
        let m = tiny();
        let times = [0.2f32, 0.7];
        let gt: Vec<[f32; 3]> = (0..6).map(|k| [0.3 * k as f32, -0.5, 0.2]).collect();
        let gr: nodes::Mat3 = [[0.1, -0.2, 0.3], [0.0, 0.4, -0.1], [0.2, 0.1, 0.5]];
        let loss = |m: &Model| -> f64 {
            let b = m.motion(&times);
            let mut l = 0.0f64;
            for mo in &b.motions {
                for (k, p) in m.deformed_nodes(mo).iter().enumerate() {
                    l += (0..3).map(|a| p[a] as f64 * gt[k][a] as f64).sum::<f64>();
                    let r = &mo.rotation[k];
                    l += (0..3)
                        .flat_map(|a| (0..3).map(move |c| (a, c)))
                        .map(|(a, c)| r[a][c] as f64 * gr[a][c] as f64)
                        .sum::<f64>();
                }
            }
            l
        };
        let b = m.motion(&times);
        let mut g = MotionGrads::zeros(&b);
        for ti in 0..2 {
            for k in 0..6 {
                g.t[ti][k] = gt[k];
                g.r[ti][k] = gr;
            }
        }
        let mut mlp_grad = vec![0.0; m.mlp.num_params()];
        let mut node_grad = vec![[0.0f32; 3]; 6];
        m.motion_backward(&b, &g, &mut mlp_grad, &mut node_grad);
        // Deformed node = p + T: the direct term adds g.t per time.
        for k in 0..6 {
            for a in 0..3 {
                node_grad[k][a] += 2.0 * gt[k][a];
            }
        }
        // Small steps: ReLU kinks of the MLP sit within 1e-3 of some inputs.
        let eps = 2e-4f32;
        for k in [0usize, 3, 5] {
            for a in 0..3 {
                let mut p = m.clone();
                p.nodes.positions[k][a] += eps;
                let mut q = m.clone();
                q.nodes.positions[k][a] -= eps;
                let fd = (loss(&p) - loss(&q)) / (2.0 * eps as f64);
                assert!(
                    (fd - node_grad[k][a] as f64).abs() < 3e-2 * (1.0 + fd.abs()),
                    "node {k}.{a}: {fd} vs {}",
                    node_grad[k][a]
                );
            }
        }
        for i in (0..m.mlp.num_params()).step_by(37) {
            let mut p = m.clone();
            p.mlp.params[i] += eps;
            let mut q = m.clone();
            q.mlp.params[i] -= eps;
            let fd = (loss(&p) - loss(&q)) / (2.0 * eps as f64);
            assert!(
                (fd - mlp_grad[i] as f64).abs() < 3e-2 * (1.0 + fd.abs()),
                "param {i}: {fd} vs {}",
                mlp_grad[i]
            );
        }
    }

    #[test]
    fn trajectories_have_one_frame_per_time() {
        let m = tiny();
        let (g, n) = m.trajectories(&[0.0, 0.5, 1.0]);
        assert_eq!((g.frames(), g.n, n.frames(), n.n), (3, 20, 3, 6));
        assert!(g.validate().is_ok() && n.validate().is_ok());
    }
}
