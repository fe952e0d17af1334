use super::SceneError;

/// Per-frame pose of a skeleton: local joint rotations relative to the rest pose
/// (unit quaternions, (x, y, z, w)) and a root translation, at frame times in seconds.
#[derive(Clone, Debug, PartialEq)]
pub struct Animation {
    /// Frame times in seconds, strictly increasing.
    pub times: Vec<f32>,
    /// Joints per frame.
    pub joints: usize,
    /// rotations[t * joints + j]: rotation of joint j about its rest position at frame t.
    pub rotations: Vec<[f32; 4]>,
    /// Root translation per frame.
    pub root_translation: Vec<[f32; 3]>,
    /// slides[t * joints + j]: translation of joint j in its parent's frame at frame t, after
    /// its rotation (a prismatic joint); empty when no joint slides.
    pub slides: Vec<[f32; 3]>,
}

impl Animation {
    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.times.len()
    }
    /// Rotations of all joints at frame t.
    pub fn frame(&self, t: usize) -> &[[f32; 4]] {
        &self.rotations[t * self.joints..(t + 1) * self.joints]
    }
    /// Joints that slide in some frame.
    pub fn sliding(&self) -> Vec<bool> {
        let mut s = vec![false; self.joints];
        for (k, x) in self.slides.iter().enumerate() {
            if *x != [0.0; 3] && self.joints > 0 {
                s[k % self.joints] = true;
            }
        }
        s
    }
    /// Slide of joint j at frame t (zero when none is stored).
    pub fn slide(&self, t: usize, j: usize) -> [f32; 3] {
        self.slides
            .get(t * self.joints + j)
            .copied()
            .unwrap_or([0.0; 3])
    }
    /// Checks sizes, time order, finite slides and that rotations are unit quaternions.
    pub fn validate(&self) -> Result<(), SceneError> {
        let t = self.times.len();
        if self.rotations.len() != t * self.joints
            || self.root_translation.len() != t
            || !(self.slides.is_empty() || self.slides.len() == t * self.joints)
        {
            return Err(SceneError::Invalid(
                "animation arrays are not frames x joints".into(),
            ));
        }
        if let Some(k) = self
            .slides
            .iter()
            .position(|x| x.iter().any(|v| !v.is_finite()))
        {
            return Err(SceneError::Invalid(format!(
                "slide of joint {} at frame {} is NaN or infinite",
                k % self.joints,
                k / self.joints
            )));
        }
        if self.times.windows(2).any(|w| !(w[1] > w[0])) {
            return Err(SceneError::Invalid(
                "animation times not strictly increasing".into(),
            ));
        }
        for (k, q) in self.rotations.iter().enumerate() {
            let n = q.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
            if !n.is_finite() || (n - 1.0).abs() > 1e-3 {
                return Err(SceneError::Invalid(format!(
                    "rotation of joint {} at frame {} is not a unit quaternion (norm {n})",
                    k % self.joints.max(1),
                    k / self.joints.max(1)
                )));
            }
        }
        Ok(())
    }
}
