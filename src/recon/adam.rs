//! Adam with one learning rate per parameter group; groups can shrink and grow so
//! densification and pruning keep the moments of the survivors.

/// One group's learning rate and moments.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Group {
    /// Name, for checkpoints and messages.
    pub name: String,
    /// Learning rate.
    pub lr: f32,
    /// Parameters per element (3 for a position); resizing works in whole elements.
    pub width: usize,
    /// First moments.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
    /// Steps taken.
    pub t: u32,
}

/// The optimiser: shared betas and epsilon, per-group state.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Adam {
    /// Decay of the first moment.
    pub beta1: f32,
    /// Decay of the second moment.
    pub beta2: f32,
    /// Added to the root of the second moment.
    pub eps: f32,
    /// The groups in creation order.
    pub groups: Vec<Group>,
}

impl Default for Adam {
    fn default() -> Self {
        Adam {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-15,
            groups: Vec::new(),
        }
    }
}

impl Adam {
    /// Adds a group of `len` parameters (`width` per element) and returns its index.
    pub fn add_group(&mut self, name: &str, len: usize, width: usize, lr: f32) -> usize {
        self.groups.push(Group {
            name: name.to_string(),
            lr,
            width: width.max(1),
            m: vec![0.0; len],
            v: vec![0.0; len],
            t: 0,
        });
        self.groups.len() - 1
    }

    /// One Adam step on group `g` whose parameters are 3-vectors (stepped in place).
    pub fn step3(&mut self, g: usize, params: &mut [[f32; 3]], grads: &[[f32; 3]]) {
        self.step(g, params.as_flattened_mut(), grads.as_flattened());
    }

    /// One Adam step on group `g`.
    pub fn step(&mut self, g: usize, params: &mut [f32], grads: &[f32]) {
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        let gr = &mut self.groups[g];
        assert_eq!(
            params.len(),
            gr.m.len(),
            "Adam group {} resized behind its back",
            gr.name
        );
        assert_eq!(
            grads.len(),
            gr.m.len(),
            "Adam group {} gradient length",
            gr.name
        );
        gr.t += 1;
        let c1 = 1.0 - b1.powi(gr.t as i32);
        let c2 = 1.0 - b2.powi(gr.t as i32);
        let step = gr.lr * c2.sqrt() / c1;
        for (((p, &d), m), v) in params.iter_mut().zip(grads).zip(&mut gr.m).zip(&mut gr.v) {
            if !d.is_finite() {
                continue;
            }
            *m = b1 * *m + (1.0 - b1) * d;
            *v = b2 * *v + (1.0 - b2) * d * d;
            *p -= step * *m / (v.sqrt() + eps);
        }
    }

    /// Keeps the elements of group `g` where `keep` is true (one flag per element).
    pub fn retain(&mut self, g: usize, keep: &[bool]) {
        let gr = &mut self.groups[g];
        let w = gr.width;
        for buf in [&mut gr.m, &mut gr.v] {
            let mut out = Vec::with_capacity(buf.len());
            for (e, k) in keep.iter().enumerate() {
                if *k {
                    out.extend_from_slice(&buf[e * w..(e + 1) * w]);
                }
            }
            *buf = out;
        }
    }

    /// Appends `elements` fresh elements (zero moments) to group `g`.
    pub fn grow(&mut self, g: usize, elements: usize) {
        let gr = &mut self.groups[g];
        let n = gr.m.len() + elements * gr.width;
        gr.m.resize(n, 0.0);
        gr.v.resize(n, 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimises_a_quadratic_with_per_group_rates() {
        let mut adam = Adam {
            eps: 1e-8,
            ..Adam::default()
        };
        let a = adam.add_group("a", 2, 1, 0.05);
        let b = adam.add_group("b", 1, 1, 0.0);
        let mut x = vec![3.0f32, -2.0];
        let mut y = vec![1.0f32];
        for _ in 0..500 {
            let g: Vec<f32> = x.iter().map(|v| 2.0 * (v - 1.0)).collect();
            adam.step(a, &mut x, &g);
            adam.step(b, &mut y, &[1.0]);
        }
        assert!(x.iter().all(|v| (v - 1.0).abs() < 1e-2), "{x:?}");
        assert_eq!(y[0], 1.0, "a zero learning rate must not move its group");
    }

    #[test]
    fn first_step_moves_by_the_learning_rate() {
        let mut adam = Adam::default();
        let g = adam.add_group("p", 1, 1, 0.1);
        let mut p = vec![0.0f32];
        adam.step(g, &mut p, &[123.0]);
        assert!((p[0] + 0.1).abs() < 1e-5, "{}", p[0]);
    }

    #[test]
    fn retain_and_grow_keep_survivor_moments() {
        let mut adam = Adam::default();
        let g = adam.add_group("pos", 9, 3, 0.1);
        let mut p = vec![0.0f32; 9];
        let grads: Vec<f32> = (0..9).map(|i| i as f32).collect();
        adam.step(g, &mut p, &grads);
        let m_last = adam.groups[g].m[6..9].to_vec();
        adam.retain(g, &[false, false, true]);
        assert_eq!(adam.groups[g].m, m_last);
        adam.grow(g, 2);
        assert_eq!(adam.groups[g].m.len(), 9);
        assert!(adam.groups[g].v[3..].iter().all(|v| *v == 0.0));
    }

    #[test]
    fn non_finite_gradients_are_skipped() {
        let mut adam = Adam::default();
        let g = adam.add_group("p", 2, 1, 0.1);
        let mut p = vec![1.0f32, 1.0];
        adam.step(g, &mut p, &[f32::NAN, 1.0]);
        assert_eq!(p[0], 1.0);
        assert!(p[1] < 1.0);
    }
}
