use super::SceneError;

/// Per-Gaussian scales: one radius each (isotropic, the default) or three axes.
#[derive(Clone, Debug, PartialEq)]
pub enum Scales {
    /// Natural-log radius per Gaussian.
    Isotropic(Vec<f32>),
    /// Natural-log scale per axis per Gaussian.
    Anisotropic(Vec<[f32; 3]>),
}

/// A set of 3D Gaussians in the common 3DGS parameterisation (log scales, opacity logits).
#[derive(Clone, Debug, PartialEq)]
pub struct Gaussians {
    /// Centres.
    pub positions: Vec<[f32; 3]>,
    /// Log scales.
    pub scales: Scales,
    /// Unit quaternions, (w, x, y, z); identity for isotropic Gaussians.
    pub rotations: Vec<[f32; 4]>,
    /// Opacity before the sigmoid.
    pub opacity_logits: Vec<f32>,
    /// SH degree, 0..=3.
    pub sh_degree: u8,
    /// SH coefficients per Gaussian: `(sh_degree+1)^2` RGB triples, DC first.
    pub sh: Vec<[f32; 3]>,
}

impl Gaussians {
    /// Number of Gaussians.
    pub fn len(&self) -> usize {
        self.positions.len()
    }
    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
    /// SH coefficients (RGB triples) per Gaussian for a degree.
    pub fn coeffs_per_gaussian(degree: u8) -> usize {
        (degree as usize + 1).pow(2)
    }
    /// The SH coefficients of Gaussian `i`.
    pub fn sh_of(&self, i: usize) -> &[[f32; 3]] {
        let c = Self::coeffs_per_gaussian(self.sh_degree);
        &self.sh[i * c..(i + 1) * c]
    }
    /// Linear per-axis scale of Gaussian `i`.
    pub fn linear_scale(&self, i: usize) -> [f32; 3] {
        match &self.scales {
            Scales::Isotropic(s) => [s[i].exp(); 3],
            Scales::Anisotropic(s) => [s[i][0].exp(), s[i][1].exp(), s[i][2].exp()],
        }
    }
    /// Opacity after the sigmoid.
    pub fn opacity(&self, i: usize) -> f32 {
        1.0 / (1.0 + (-self.opacity_logits[i]).exp())
    }
    /// Checks sizes, degree and finiteness.
    pub fn validate(&self) -> Result<(), SceneError> {
        let n = self.len();
        if self.sh_degree > 3 {
            return Err(SceneError::Invalid(format!(
                "SH degree {} > 3",
                self.sh_degree
            )));
        }
        let ns = match &self.scales {
            Scales::Isotropic(s) => s.len(),
            Scales::Anisotropic(s) => s.len(),
        };
        let c = Self::coeffs_per_gaussian(self.sh_degree);
        if ns != n
            || self.rotations.len() != n
            || self.opacity_logits.len() != n
            || self.sh.len() != n * c
        {
            return Err(SceneError::Invalid(format!(
                "Gaussian arrays disagree: {n} positions, {ns} scales, {} rotations, {} opacities, {} SH triples (want {})",
                self.rotations.len(),
                self.opacity_logits.len(),
                self.sh.len(),
                n * c
            )));
        }
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        for i in 0..n {
            let scale_ok = match &self.scales {
                Scales::Isotropic(s) => s[i].is_finite(),
                Scales::Anisotropic(s) => finite(&s[i]),
            };
            // An opacity logit of +-inf is a valid fully opaque / transparent Gaussian.
            let bad = [
                ("position", !finite(&self.positions[i])),
                ("scale", !scale_ok),
                ("rotation", !finite(&self.rotations[i])),
                ("opacity", self.opacity_logits[i].is_nan()),
                (
                    "colour (SH)",
                    !finite(self.sh[i * c..(i + 1) * c].as_flattened()),
                ),
            ]
            .into_iter()
            .find(|(_, b)| *b);
            if let Some((what, _)) = bad {
                return Err(SceneError::Invalid(format!(
                    "Gaussian {i}: {what} is NaN or infinite"
                )));
            }
        }
        Ok(())
    }
}
