//! Where a capture's object is and how big: the similarity that moves a reconstructed world
//! (COLMAP's arbitrary scale and origin, or an app's metres) into the frame the presets
//! assume, origin at the object and its radius [`OBJECT_RADIUS`].

use super::dnerf::Frame;
use super::IoError;
use glam::{DMat3, DMat4, DVec3};

/// Frames whose masks place and size the object.
const PLACE_FRAMES: usize = 32;
/// The radius (of the disc with the masks' area, at the object's distance) of the objects the
/// presets were tuned on: the synthetic zoo's and CesiumMan's lie between 0.24 and 0.41 units.
/// Training is scaled by the scene's extent, but the motion field's encoding of positions and
/// the rig's thresholds are not, so a capture is brought to this size (at a radius of one,
/// three times larger, the CesiumMan video's rig had 16 joints for 23).
pub const OBJECT_RADIUS: f64 = 0.35;

/// A uniform scale about a centre: world points p become `(p - centre) * scale`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    /// The object's centre in the file's world.
    pub centre: DVec3,
    /// riggs units per file unit.
    pub scale: f64,
}

impl Default for Similarity {
    fn default() -> Self {
        Similarity::IDENTITY
    }
}

impl Similarity {
    /// Leaves the world as it is.
    pub const IDENTITY: Similarity = Similarity {
        centre: DVec3::ZERO,
        scale: 1.0,
    };

    /// A camera-to-world moved into the normalised world.
    pub fn camera(&self, m: DMat4) -> DMat4 {
        let mut out = m;
        out.w_axis = self.point(m.w_axis.truncate()).extend(1.0);
        out
    }

    /// A point moved into the normalised world.
    pub fn point(&self, p: DVec3) -> DVec3 {
        (p - self.centre) * self.scale
    }

    /// A map of the file's world onto itself (a skinning matrix) in the normalised world:
    /// `S M S^-1`, computed in f64.
    pub fn world_map(&self, m: glam::Mat4) -> glam::Mat4 {
        let s = DMat4::from_scale(DVec3::splat(self.scale)) * DMat4::from_translation(-self.centre);
        (s * m.as_dmat4() * s.inverse()).as_mat4()
    }

    /// A point in f32 moved into the normalised world.
    pub fn point_f32(&self, p: [f32; 3]) -> [f32; 3] {
        self.point(DVec3::from(p.map(f64::from)))
            .as_vec3()
            .to_array()
    }

    /// Whether it leaves the world as it is.
    pub fn is_identity(&self) -> bool {
        *self == Similarity::IDENTITY
    }
}

/// The object's centre (nearest point to the rays through the masks' centroids) and the
/// scale that makes its radius [`OBJECT_RADIUS`], from up to [`PLACE_FRAMES`] frames spread
/// over the capture. `frames` carry their camera-to-world in the file's world.
pub fn normalisation(frames: &[&(Frame, DMat4)]) -> Result<Similarity, IoError> {
    let Some(first) = frames.first() else {
        return Ok(Similarity::IDENTITY);
    };
    let step = frames.len().div_ceil(PLACE_FRAMES).max(1);
    let mut rays = Vec::new();
    for (f, m) in frames.iter().step_by(step).copied() {
        let img = super::dnerf::load_frame(f)?;
        let (mut sx, mut sy, mut sw) = (0.0f64, 0.0f64, 0.0f64);
        for (k, p) in img.pixels.iter().enumerate() {
            if p[3] > 0.5 {
                sx += (k as u32 % img.width) as f64 + 0.5;
                sy += (k as u32 / img.width) as f64 + 0.5;
                sw += 1.0;
            }
        }
        if sw < 1.0 {
            continue;
        }
        let c = &f.camera;
        let (u, v) = (sx / sw, sy / sw);
        // The mask's radius in pixels, from its area, as an angle at the camera.
        let radius_px = (sw / std::f64::consts::PI).sqrt();
        let dir_cam = DVec3::new(
            (u - c.cx as f64) / c.fx as f64,
            -(v - c.cy as f64) / c.fy as f64,
            -1.0,
        );
        let origin = m.w_axis.truncate();
        let dir = m.transform_vector3(dir_cam).normalize();
        rays.push((origin, dir, radius_px / c.fx as f64));
    }
    let image = &first.0.image;
    if rays.len() < 2 {
        return Err(IoError::format(
            image,
            "masks",
            "fewer than two frames show the object in their masks: riggs cannot place it",
        ));
    }
    // Least squares: sum of (I - d d^T)(x - o) = 0.
    let (mut a, mut b) = (DMat3::ZERO, DVec3::ZERO);
    for (o, d, _) in &rays {
        let p = DMat3::IDENTITY - DMat3::from_cols(*d * d.x, *d * d.y, *d * d.z);
        a += p;
        b += p * *o;
    }
    // A sum of projections: its determinant depends on the rays' directions, not the scale.
    if a.determinant().abs() < 1e-9 {
        return Err(IoError::format(
            image,
            "cameras",
            "the cameras' rays to the object are parallel (the camera did not move around it): riggs cannot place it",
        ));
    }
    let centre = a.inverse() * b;
    let mut radii: Vec<f64> = rays
        .iter()
        .map(|(o, _, ang)| o.distance(centre) * ang)
        .collect();
    radii.sort_by(f64::total_cmp);
    let radius = radii[radii.len() / 2];
    if !(radius.is_finite() && radius > 0.0 && centre.is_finite()) {
        return Err(IoError::format(
            image,
            "masks",
            "the object's size could not be measured from its masks",
        ));
    }
    Ok(Similarity {
        centre,
        scale: OBJECT_RADIUS / radius,
    })
}
