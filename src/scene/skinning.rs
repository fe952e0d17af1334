use super::SceneError;

/// Sparse skinning weights: `k` (joint, weight) slots per element, weights summing to 1.
/// Unused slots hold joint 0 with weight 0.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseWeights {
    /// Influences per element.
    pub k: usize,
    /// joints[i * k + s] is slot s of element i.
    pub joints: Vec<u32>,
    /// weights[i * k + s] is the weight of that slot.
    pub weights: Vec<f32>,
}

impl SparseWeights {
    /// Keeps the `k` largest of each dense row (`dense[i * joints + j]`) and renormalises.
    pub fn from_dense(dense: &[f32], joints: usize, k: usize) -> Self {
        let n = dense.len().checked_div(joints).unwrap_or(0);
        let mut out = SparseWeights {
            k,
            joints: vec![0; n * k],
            weights: vec![0.0; n * k],
        };
        let mut idx: Vec<usize> = Vec::with_capacity(joints);
        for i in 0..n {
            let row = &dense[i * joints..(i + 1) * joints];
            idx.clear();
            idx.extend(0..joints);
            idx.sort_by(|&a, &b| row[b].total_cmp(&row[a]));
            let kept = &idx[..k.min(joints)];
            let sum: f32 = kept.iter().map(|&j| row[j].max(0.0)).sum();
            for (s, &j) in kept.iter().enumerate() {
                let w = row[j].max(0.0);
                if w > 0.0 && sum > 0.0 {
                    out.joints[i * k + s] = j as u32;
                    out.weights[i * k + s] = w / sum;
                }
            }
            if sum <= 0.0 {
                // No influence at all: bind to the root so the element still moves rigidly.
                out.weights[i * k] = 1.0;
            }
        }
        out
    }
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.weights.len().checked_div(self.k).unwrap_or(0)
    }
    /// True when there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The (joint, weight) slots of element `i`.
    pub fn slots(&self, i: usize) -> impl Iterator<Item = (usize, f32)> + '_ {
        (0..self.k).map(move |s| {
            (
                self.joints[i * self.k + s] as usize,
                self.weights[i * self.k + s],
            )
        })
    }
    /// Dense row-major [n x joints] matrix.
    pub fn to_dense(&self, joints: usize) -> Vec<f32> {
        let mut d = vec![0.0; self.len() * joints];
        for i in 0..self.len() {
            for (j, w) in self.slots(i) {
                d[i * joints + j] += w;
            }
        }
        d
    }
    /// Checks sizes, joint range, signs and sums.
    pub fn validate(&self, joints: usize) -> Result<(), SceneError> {
        if self.joints.len() != self.weights.len()
            || (self.k > 0 && !self.weights.len().is_multiple_of(self.k))
        {
            return Err(SceneError::Invalid(
                "skinning joint and weight arrays disagree".into(),
            ));
        }
        for i in 0..self.len() {
            let mut sum = 0.0f64;
            for (j, w) in self.slots(i) {
                if j >= joints {
                    return Err(SceneError::Invalid(format!(
                        "element {i} refers to joint {j} of {joints}"
                    )));
                }
                if !(w >= 0.0) || !w.is_finite() {
                    return Err(SceneError::Invalid(format!("element {i} has weight {w}")));
                }
                sum += w as f64;
            }
            if (sum - 1.0).abs() > 1e-4 {
                return Err(SceneError::Invalid(format!(
                    "element {i} weights sum to {sum}"
                )));
            }
        }
        Ok(())
    }
}
