use super::SceneError;

/// N elements tracked over T frames: `positions[t][i]`, with frame times in seconds.
#[derive(Clone, Debug, PartialEq)]
pub struct Sequence {
    /// Frame times in seconds, strictly increasing.
    pub times: Vec<f32>,
    /// positions[t * n + i] is element i at frame t.
    pub positions: Vec<[f32; 3]>,
    /// Number of elements per frame.
    pub n: usize,
    /// Triangles over the elements when they form a mesh (rest topology).
    pub faces: Vec<[u32; 3]>,
}

impl Sequence {
    /// Builds a sequence from per-frame position lists, checking counts, times and values.
    pub fn from_frames(
        times: Vec<f32>,
        frames: Vec<Vec<[f32; 3]>>,
        faces: Vec<[u32; 3]>,
    ) -> Result<Self, SceneError> {
        if frames.len() != times.len() {
            return Err(SceneError::Invalid(format!(
                "{} frames but {} times",
                frames.len(),
                times.len()
            )));
        }
        let n = frames.first().map_or(0, |f| f.len());
        let mut positions = Vec::with_capacity(n * frames.len());
        for (t, f) in frames.into_iter().enumerate() {
            if f.len() != n {
                return Err(SceneError::Invalid(format!(
                    "frame {t} has {} elements, frame 0 has {n}",
                    f.len()
                )));
            }
            positions.extend(f);
        }
        let s = Sequence {
            times,
            positions,
            n,
            faces,
        };
        s.validate()?;
        Ok(s)
    }
    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.times.len()
    }
    /// Positions of all elements at frame `t`.
    pub fn frame(&self, t: usize) -> &[[f32; 3]] {
        &self.positions[t * self.n..(t + 1) * self.n]
    }
    /// Checks sizes, time order, finiteness and face indices.
    pub fn validate(&self) -> Result<(), SceneError> {
        if self.positions.len() != self.n * self.times.len() {
            return Err(SceneError::Invalid(
                "position count is not elements x frames".into(),
            ));
        }
        if let Some(w) = self.times.windows(2).position(|w| !(w[1] > w[0])) {
            return Err(SceneError::Invalid(format!(
                "frame times not strictly increasing at frame {}",
                w + 1
            )));
        }
        if self.times.iter().any(|t| !t.is_finite()) {
            return Err(SceneError::Invalid("frame time is NaN or infinite".into()));
        }
        if let Some(k) = self
            .positions
            .iter()
            .position(|p| p.iter().any(|v| !v.is_finite()))
        {
            return Err(SceneError::Invalid(format!(
                "element {} at frame {} is NaN or infinite",
                k % self.n.max(1),
                k / self.n.max(1)
            )));
        }
        if let Some(f) = self
            .faces
            .iter()
            .position(|f| f.iter().any(|&v| v as usize >= self.n))
        {
            return Err(SceneError::Invalid(format!(
                "face {f} refers to a vertex past {}",
                self.n
            )));
        }
        Ok(())
    }
}
