//! Differentiable 3D Gaussian splatting: EWA projection, 16x16 tile binning, per-tile
//! depth order, front-to-back compositing, and the exact backward pass.
//!
//! The CPU kernels are generic over [`Real`] (f32 for speed, f64 for gradient checks);
//! for f32 the blend loops run as 8-pixel chunks that vectorise (AVX2 chosen at run
//! time). [`gpu`] runs the whole frame (projection, binning, per-tile depth sort, blend
//! and both backward stages) as WGSL compute shaders through wgpu.
//!
//! Rules shared by every backend (so that they agree to float rounding):
//! - camera space is D-NeRF/OpenGL (looks down -Z); pixel `(i, j)` has its centre at
//!   `(i + 0.5, j + 0.5)` in the coordinates of [`Camera::project`];
//! - a Gaussian is culled when its depth is below [`NEAR`], its 2D covariance is not
//!   positive definite or not finite, its opacity is below 1/255 (it cannot reach any
//!   pixel) or its footprint misses the image;
//! - the footprint is the box around the ellipse where `opacity * exp(-power)` reaches
//!   1/255 (at most 3.33 sigma), so restricting work to it never changes a pixel;
//! - `alpha = min(0.99, opacity * exp(-power))`, skipped below 1/255; a pixel stops
//!   when its transmittance would fall below 1e-4.

pub mod bench;
mod fast;
pub mod gpu;
pub mod loss;
pub mod png;
mod project;
mod raster;
mod real;
mod sh;

pub use raster::{TileStats, TILE};
pub use real::Real;

use crate::scene::{Camera, Gaussians, Scales};

/// Depth (along the view axis) below which a Gaussian is culled.
pub const NEAR: f64 = 0.01;
/// Screen-space dilation added to the 2D covariance's diagonal, in pixels squared.
pub const DILATION: f64 = 0.3;
/// Smallest alpha that contributes.
pub const ALPHA_MIN: f64 = 1.0 / 255.0;
/// Largest alpha of one Gaussian at one pixel.
pub const ALPHA_MAX: f64 = 0.99;
/// Transmittance below which a pixel stops.
pub const T_MIN: f64 = 1e-4;

/// Errors of the renderer: inputs that disagree with each other.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// Parameter arrays, gradients or images have inconsistent sizes or values.
    #[error("render: {0}")]
    Invalid(String),
}

/// Log-scales: one per Gaussian (isotropic, the fast path) or three.
#[derive(Clone, Debug, PartialEq)]
pub enum LogScales<R> {
    /// One natural-log radius per Gaussian.
    Isotropic(Vec<R>),
    /// Natural-log scale per axis per Gaussian.
    Anisotropic(Vec<[R; 3]>),
}

/// Raw trainable parameters of `N` Gaussians; [`Grads`] has the same layout.
#[derive(Clone, Debug, PartialEq)]
pub struct Params<R = f32> {
    /// Centres, world space.
    pub means: Vec<[R; 3]>,
    /// Log scales.
    pub log_scales: LogScales<R>,
    /// Rotations as quaternions (w, x, y, z), normalised inside the renderer.
    pub rotations: Vec<[R; 4]>,
    /// Opacity before the sigmoid.
    pub opacity_logits: Vec<R>,
    /// SH degree, 0..=3.
    pub sh_degree: u8,
    /// `(sh_degree + 1)^2` RGB triples per Gaussian, DC first.
    pub sh: Vec<[R; 3]>,
}

/// Gradients of a loss with respect to [`Params`], in the same layout.
pub type Grads<R = f32> = Params<R>;

impl<R: Real> Params<R> {
    /// Number of Gaussians.
    pub fn len(&self) -> usize {
        self.means.len()
    }
    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.means.is_empty()
    }
    /// SH triples per Gaussian.
    pub fn coeffs(&self) -> usize {
        (self.sh_degree as usize + 1).pow(2)
    }
    /// Zero-valued parameters with the layout of `self` (the start of a gradient).
    pub fn zeros_like(&self) -> Self {
        let z = R::c(0.0);
        Params {
            means: vec![[z; 3]; self.len()],
            log_scales: match &self.log_scales {
                LogScales::Isotropic(s) => LogScales::Isotropic(vec![z; s.len()]),
                LogScales::Anisotropic(s) => LogScales::Anisotropic(vec![[z; 3]; s.len()]),
            },
            rotations: vec![[z; 4]; self.len()],
            opacity_logits: vec![z; self.len()],
            sh_degree: self.sh_degree,
            sh: vec![[z; 3]; self.sh.len()],
        }
    }
    /// Checks that the arrays agree in size and the degree is at most 3.
    pub fn validate(&self) -> Result<(), RenderError> {
        let n = self.len();
        let ns = match &self.log_scales {
            LogScales::Isotropic(s) => s.len(),
            LogScales::Anisotropic(s) => s.len(),
        };
        if self.sh_degree > 3 {
            return Err(RenderError::Invalid(format!(
                "SH degree {} > 3",
                self.sh_degree
            )));
        }
        if ns != n
            || self.rotations.len() != n
            || self.opacity_logits.len() != n
            || self.sh.len() != n * self.coeffs()
        {
            return Err(RenderError::Invalid(format!(
                "parameter arrays disagree: {n} means, {ns} scales, {} rotations, {} opacities, {} SH triples (want {})",
                self.rotations.len(),
                self.opacity_logits.len(),
                self.sh.len(),
                n * self.coeffs()
            )));
        }
        Ok(())
    }
    /// Converts to another float type.
    pub fn cast<S: Real>(&self) -> Params<S> {
        let c = |v: R| S::c(v.to_f64());
        Params {
            means: self.means.iter().map(|m| m.map(c)).collect(),
            log_scales: match &self.log_scales {
                LogScales::Isotropic(s) => LogScales::Isotropic(s.iter().map(|&v| c(v)).collect()),
                LogScales::Anisotropic(s) => {
                    LogScales::Anisotropic(s.iter().map(|v| v.map(c)).collect())
                }
            },
            rotations: self.rotations.iter().map(|q| q.map(c)).collect(),
            opacity_logits: self.opacity_logits.iter().map(|&v| c(v)).collect(),
            sh_degree: self.sh_degree,
            sh: self.sh.iter().map(|s| s.map(c)).collect(),
        }
    }
}

impl From<&Gaussians> for Params<f32> {
    fn from(g: &Gaussians) -> Self {
        Params {
            means: g.positions.clone(),
            log_scales: match &g.scales {
                Scales::Isotropic(s) => LogScales::Isotropic(s.clone()),
                Scales::Anisotropic(s) => LogScales::Anisotropic(s.clone()),
            },
            rotations: g.rotations.clone(),
            opacity_logits: g.opacity_logits.clone(),
            sh_degree: g.sh_degree,
            sh: g.sh.clone(),
        }
    }
}

impl From<&Params<f32>> for Gaussians {
    fn from(p: &Params<f32>) -> Self {
        Gaussians {
            positions: p.means.clone(),
            scales: match &p.log_scales {
                LogScales::Isotropic(s) => Scales::Isotropic(s.clone()),
                LogScales::Anisotropic(s) => Scales::Anisotropic(s.clone()),
            },
            rotations: p.rotations.clone(),
            opacity_logits: p.opacity_logits.clone(),
            sh_degree: p.sh_degree,
            sh: p.sh.clone(),
        }
    }
}

/// A rendered image and what the backward pass needs from the forward pass.
#[derive(Clone, Debug)]
pub struct RenderOutput<R = f32> {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Colour per pixel, row-major from the top-left, background composited.
    pub rgb: Vec<[R; 3]>,
    /// Coverage `1 - T` per pixel.
    pub alpha: Vec<R>,
    /// Expected depth of the covered part (`sum(w z) / alpha`), 0 where nothing is.
    pub depth: Vec<R>,
    /// Background colour used.
    pub background: [R; 3],
    /// Binning and per-pixel state kept for the backward pass.
    pub(crate) state: raster::State<R>,
}

impl<R: Real> RenderOutput<R> {
    /// Counts of the binning (visible Gaussians, tile intersections).
    pub fn stats(&self) -> TileStats {
        self.state.stats()
    }
}

/// Renders `params` seen by `camera` over `background` (CPU, rayon over tiles).
pub fn forward<R: Real>(
    params: &Params<R>,
    camera: &Camera,
    background: [R; 3],
) -> Result<RenderOutput<R>, RenderError> {
    params.validate()?;
    let view = project::View::new(camera);
    let splats = project::project_all(params, &view);
    Ok(raster::forward(&view, splats, background))
}

/// Gradients of a loss with respect to `params`, from the loss's gradients with
/// respect to the rendered colour (`d_rgb`) and coverage (`d_alpha`) of `out`.
pub fn backward<R: Real>(
    params: &Params<R>,
    camera: &Camera,
    out: &RenderOutput<R>,
    d_rgb: &[[R; 3]],
    d_alpha: &[R],
) -> Result<Grads<R>, RenderError> {
    check_backward(params, camera, out, d_rgb, d_alpha)?;
    let view = project::View::new(camera);
    let d2 = raster::backward(&view, out, d_rgb, d_alpha);
    Ok(project::backward_all(params, &view, &d2))
}

/// Checks that the inputs of a backward pass agree with each other and with `out`.
pub(crate) fn check_backward<R: Real>(
    params: &Params<R>,
    camera: &Camera,
    out: &RenderOutput<R>,
    d_rgb: &[[R; 3]],
    d_alpha: &[R],
) -> Result<(), RenderError> {
    params.validate()?;
    let npix = out.width as usize * out.height as usize;
    if d_rgb.len() != npix || d_alpha.len() != npix {
        return Err(RenderError::Invalid(format!(
            "gradient images have {} and {} pixels, the render has {npix}",
            d_rgb.len(),
            d_alpha.len()
        )));
    }
    if out.state.gaussians() != params.len()
        || camera.width != out.width
        || camera.height != out.height
    {
        return Err(RenderError::Invalid(format!(
            "backward got {} Gaussians and a {}x{} camera, the forward pass had {} and {}x{}",
            params.len(),
            camera.width,
            camera.height,
            out.state.gaussians(),
            out.width,
            out.height
        )));
    }
    Ok(())
}
