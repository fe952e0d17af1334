//! Which way is up in an input's world, and the rotation that turns that world into riggs'
//! own, where +Y is up as in glTF.
//!
//! D-NeRF datasets are Blender scenes (Z up) with OpenGL cameras, the synthetic zoo is
//! written Y up, and captures from phones have any up at all, so the axis is read off the
//! cameras: their image-up vectors point roughly up. Every reader with cameras turns the
//! world upright on load, so reconstruction, rigging, pictures and export all see +Y up;
//! inputs without cameras keep their own convention.

use glam::{DMat3, DMat4, DVec3, Mat3, Mat4};
use std::fmt;
use std::str::FromStr;

/// Mean image-up vectors within this angle of a world axis are taken as that axis.
pub const SNAP_DEGREES: f64 = 25.0;

/// A signed world axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// +X.
    PosX,
    /// -X.
    NegX,
    /// +Y.
    PosY,
    /// -Y.
    NegY,
    /// +Z.
    PosZ,
    /// -Z.
    NegZ,
}

impl Axis {
    /// Every axis, in the order x, -x, y, -y, z, -z.
    pub const ALL: [Axis; 6] = [
        Axis::PosX,
        Axis::NegX,
        Axis::PosY,
        Axis::NegY,
        Axis::PosZ,
        Axis::NegZ,
    ];

    /// The unit vector.
    pub fn vector(self) -> DVec3 {
        match self {
            Axis::PosX => DVec3::X,
            Axis::NegX => -DVec3::X,
            Axis::PosY => DVec3::Y,
            Axis::NegY => -DVec3::Y,
            Axis::PosZ => DVec3::Z,
            Axis::NegZ => -DVec3::Z,
        }
    }

    /// The rotation taking this axis to +Y, written out so that its entries are exactly
    /// 0 and +-1: turning a world by it only moves and negates coordinates, so a dataset
    /// written Z up reads bit for bit as the same dataset written Y up. For +-Z and +-X it
    /// is the smallest such rotation (for +Z the one Blender's glTF exporter applies); for
    /// -Y a half turn about X.
    pub fn to_y(self) -> DMat3 {
        let rows = |r: [[f64; 3]; 3]| DMat3::from_cols_array_2d(&r).transpose();
        match self {
            Axis::PosY => DMat3::IDENTITY,
            Axis::NegY => rows([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]),
            Axis::PosZ => rows([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
            Axis::NegZ => rows([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
            Axis::PosX => rows([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
            Axis::NegX => rows([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
        }
    }

    /// The axis within `degrees` of the unit vector `v`, if any.
    pub fn near(v: DVec3, degrees: f64) -> Option<Axis> {
        let cos = degrees.to_radians().cos();
        Axis::ALL.into_iter().find(|a| a.vector().dot(v) >= cos)
    }
}

impl fmt::Display for Axis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Axis::PosX => "+x",
            Axis::NegX => "-x",
            Axis::PosY => "+y",
            Axis::NegY => "-y",
            Axis::PosZ => "+z",
            Axis::NegZ => "-z",
        })
    }
}

impl FromStr for Axis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s.trim().to_ascii_lowercase().as_str() {
            "x" | "+x" => Axis::PosX,
            "-x" => Axis::NegX,
            "y" | "+y" => Axis::PosY,
            "-y" => Axis::NegY,
            "z" | "+z" => Axis::PosZ,
            "-z" => Axis::NegZ,
            _ => return Err(format!("{s:?} is not an axis (x, y, z, -x, -y or -z)")),
        })
    }
}

/// How the up axis is chosen: read off the cameras, or given.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum UpChoice {
    /// From the cameras (inputs without cameras keep their own axes).
    #[default]
    Auto,
    /// This axis, whatever the cameras say.
    Axis(Axis),
}

impl FromStr for UpChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.trim().eq_ignore_ascii_case("auto") {
            Ok(UpChoice::Auto)
        } else {
            s.parse().map(UpChoice::Axis)
        }
    }
}

/// Where the up direction came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum UpSource {
    /// The normal of the plane the cameras' image-right vectors lie in.
    CameraHorizon,
    /// The mean of the cameras' image-up vectors (cameras that do not turn enough to fix a
    /// horizon).
    Cameras,
    /// `--up`.
    Flag,
    /// The input has no cameras: its own axes are kept.
    NoCameras,
}

/// The input world's up direction and the rotation that makes it riggs' +Y.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldUp {
    /// The up direction in the input's world (unit).
    pub up: DVec3,
    /// The world axis it was snapped to, when it is one.
    pub axis: Option<Axis>,
    /// How it was found.
    pub source: UpSource,
    /// Input world -> riggs' world (+Y up).
    pub rotation: DMat3,
}

impl WorldUp {
    /// The world as it is (+Y up), for inputs without cameras.
    pub fn unchanged() -> Self {
        WorldUp {
            up: DVec3::Y,
            axis: Some(Axis::PosY),
            source: UpSource::NoCameras,
            rotation: DMat3::IDENTITY,
        }
    }

    /// A given axis (`--up`).
    pub fn from_axis(axis: Axis) -> Self {
        WorldUp {
            up: axis.vector(),
            axis: Some(axis),
            source: UpSource::Flag,
            rotation: axis.to_y(),
        }
    }

    /// The up axis of a world seen by cameras with these camera-to-world transforms
    /// (OpenGL convention: +Y of a camera is image up, +X image right), snapped to the
    /// nearest world axis when within [`SNAP_DEGREES`] of one and `snap` is set (files whose
    /// axes mean something: Blender's, an app's; a COLMAP world's axes are arbitrary). None
    /// without cameras.
    ///
    /// Cameras without roll have their image-right vectors in the horizontal plane whatever
    /// their pitch, so when those span a plane its normal is the up direction (signed by the
    /// image-up vectors). The mean of the image-up vectors is the fallback (cameras that never
    /// turn, such as a dolly): it is biased, since cameras looking down on the object tip their
    /// up vectors towards it and unless the path goes round whole turns the tips do not cancel.
    /// On the zoo's path (1.5 turns, 10-45 degrees elevation) tilted by 30 degrees the mean is
    /// 7.5 degrees off and would snap to the untilted axis.
    pub fn from_cameras(cam_to_world: &[DMat4], snap: bool) -> Option<Self> {
        let col = |m: &DMat4, i: usize| m.col(i).truncate().normalize_or_zero();
        let mut mean = DVec3::ZERO;
        for m in cam_to_world {
            mean += col(m, 1);
        }
        let mean = mean.normalize_or_zero();
        if mean == DVec3::ZERO {
            return None;
        }
        let (up, source) = match horizon_normal(cam_to_world.iter().map(|m| col(m, 0))) {
            Some(n) => (
                if n.dot(mean) < 0.0 { -n } else { n },
                UpSource::CameraHorizon,
            ),
            None => (mean, UpSource::Cameras),
        };
        Some(match Axis::near(up, SNAP_DEGREES).filter(|_| snap) {
            Some(axis) => WorldUp {
                up: axis.vector(),
                axis: Some(axis),
                source,
                rotation: axis.to_y(),
            },
            None => WorldUp {
                up,
                axis: None,
                source,
                rotation: rotation_to_y(up),
            },
        })
    }

    /// A world whose up is the unit vector `up`: exactly [`Axis::to_y`] when `up` is an
    /// axis, else the smallest rotation ([`rotation_to_y`]).
    pub fn from_direction(up: DVec3, source: UpSource) -> Self {
        let up = up.normalize();
        let axis = Axis::ALL.into_iter().find(|a| a.vector() == up);
        WorldUp {
            up,
            axis,
            source,
            rotation: axis.map_or_else(|| rotation_to_y(up), Axis::to_y),
        }
    }

    /// The up axis of `choice` for cameras `cam_to_world` (`snap`: see
    /// [`WorldUp::from_cameras`]).
    pub fn choose(choice: UpChoice, cam_to_world: &[DMat4], snap: bool) -> Self {
        match choice {
            UpChoice::Axis(a) => WorldUp::from_axis(a),
            UpChoice::Auto => {
                WorldUp::from_cameras(cam_to_world, snap).unwrap_or_else(WorldUp::unchanged)
            }
        }
    }

    /// Whether the world is kept as it is.
    pub fn is_identity(&self) -> bool {
        self.rotation == DMat3::IDENTITY
    }

    /// The rotation in f32, for bulk data.
    pub fn rotation_f32(&self) -> Mat3 {
        self.rotation.as_mat3()
    }

    /// A world point turned upright.
    pub fn point(&self, p: [f32; 3]) -> [f32; 3] {
        (self.rotation * glam::Vec3::from(p).as_dvec3())
            .as_vec3()
            .to_array()
    }

    /// A camera-to-world transform of the input world as one of riggs' world: `R * M`.
    pub fn camera(&self, cam_to_world: DMat4) -> DMat4 {
        if self.is_identity() {
            return cam_to_world;
        }
        self.affine() * cam_to_world
    }

    /// A map of the input world onto itself (a skinning matrix) in riggs' world: `R M R^T`.
    pub fn world_map(&self, m: Mat4) -> Mat4 {
        if self.is_identity() {
            return m;
        }
        let r = self.affine();
        (r * m.as_dmat4() * r.transpose()).as_mat4()
    }

    /// The opposite turn: riggs' world back into the input's (the synthetic zoo writes
    /// datasets in other worlds with it).
    pub fn inverse(&self) -> Self {
        WorldUp {
            rotation: self.rotation.transpose(),
            ..*self
        }
    }

    fn affine(&self) -> glam::DMat4 {
        glam::DMat4::from_mat3(self.rotation)
    }

    /// The angle in degrees between the up direction and the nearest world axis.
    pub fn tilt_degrees(&self) -> f64 {
        Axis::ALL
            .into_iter()
            .map(|a| a.vector().dot(self.up).clamp(-1.0, 1.0).acos().to_degrees())
            .fold(f64::INFINITY, f64::min)
    }

    /// A one-line description: "+z (cameras)", "(0.00, 0.50, 0.87) (camera horizon)".
    pub fn describe(&self) -> String {
        let how = match self.source {
            UpSource::CameraHorizon => "from the cameras: the plane of their image-right vectors",
            UpSource::Cameras => "from the cameras: their mean image-up",
            UpSource::Flag => "from --up",
            UpSource::NoCameras => "no cameras: the input's own axes",
        };
        match self.axis {
            Some(a) => format!("{a} ({how})"),
            None => format!(
                "({:.4}, {:.4}, {:.4}), {:.1} degrees from the nearest axis ({how})",
                self.up.x,
                self.up.y,
                self.up.z,
                self.tilt_degrees()
            ),
        }
    }

    /// What reports record: axis (or null), direction, source and the rotation's rows.
    pub fn to_json(&self) -> serde_json::Value {
        let r = self.rotation.transpose();
        serde_json::json!({
            "axis": self.axis.map(|a| a.to_string()),
            "direction": self.up.to_array(),
            "source": self.source,
            "rotation_rows": [r.x_axis.to_array(), r.y_axis.to_array(), r.z_axis.to_array()],
        })
    }
}

/// The normal of the plane that unit vectors `v` lie in, when they span one: the
/// eigenvector of the smallest eigenvalue of their second moment, kept only when the middle
/// eigenvalue is clearly larger (the vectors turn enough about the normal to fix it).
fn horizon_normal(v: impl Iterator<Item = DVec3>) -> Option<DVec3> {
    let (mut m, mut n) = (DMat3::ZERO, 0usize);
    for x in v.filter(|x| *x != DVec3::ZERO) {
        m += DMat3::from_cols(x * x.x, x * x.y, x * x.z);
        n += 1;
    }
    if n < 2 {
        return None;
    }
    let m = m * (1.0 / n as f64);
    // Largest first: values[2] is the smallest.
    let (values, vectors) = crate::rig::math::sym_eigen3(m);
    (values[1] > 0.01 && values[1] > 20.0 * values[2].max(0.0)).then(|| vectors[2].normalize())
}

/// The smallest rotation taking the unit vector `u` to +Y (a half turn about X for -Y).
pub fn rotation_to_y(u: DVec3) -> DMat3 {
    let u = u.normalize();
    let c = u.dot(DVec3::Y);
    if c < -1.0 + 1e-12 {
        return Axis::NegY.to_y();
    }
    // Rodrigues with k = u x Y unnormalised: R = I + [k]x + [k]x^2 / (1 + c).
    let k = u.cross(DVec3::Y);
    let kx = DMat3::from_cols(
        DVec3::new(0.0, k.z, -k.y),
        DVec3::new(-k.z, 0.0, k.x),
        DVec3::new(k.y, -k.x, 0.0),
    );
    DMat3::IDENTITY + kx + kx * kx * (1.0 / (1.0 + c))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Camera;
    use glam::Vec3;

    /// Cameras on an orbit of `turns` about `up` through `centre`, looking at it, elevations
    /// bobbing 10-45 degrees, as the zoo and the CesiumMan video place them.
    fn orbit(up: DVec3, turns: f64, n: usize) -> Vec<DMat4> {
        let r = rotation_to_y(up).transpose(); // riggs' world -> the input world
        (0..n)
            .map(|i| {
                let az = turns * std::f64::consts::TAU * i as f64 / n as f64;
                let el = (27.5 - 17.5 * (2.0 * az).cos()).to_radians();
                let eye = DVec3::new(el.cos() * az.cos(), el.sin(), el.cos() * az.sin()) * 3.0;
                let c = Camera::look_at(
                    64,
                    64,
                    0.7,
                    (r * eye).as_vec3(),
                    Vec3::ZERO,
                    (r * DVec3::Y).as_vec3(),
                );
                c.cam_to_world.as_dmat4()
            })
            .collect()
    }

    #[test]
    fn axis_rotations_are_exact_and_take_their_axis_to_y() {
        for a in Axis::ALL {
            let r = a.to_y();
            assert_eq!(r * a.vector(), DVec3::Y, "{a}");
            assert!((r.determinant() - 1.0).abs() == 0.0, "{a} is a rotation");
            assert!(r
                .to_cols_array()
                .iter()
                .all(|x| [0.0, 1.0, -1.0].contains(x)));
            assert_eq!(a.to_string().parse::<Axis>().unwrap(), a);
        }
        // +Z up is Blender's world: its (x, y, z) is glTF's (x, z, -y).
        assert_eq!(
            Axis::PosZ.to_y() * DVec3::new(1.0, 2.0, 3.0),
            DVec3::new(1.0, 3.0, -2.0)
        );
        assert!("w".parse::<Axis>().is_err());
        assert_eq!("auto".parse::<UpChoice>(), Ok(UpChoice::Auto));
        assert_eq!("-Z".parse::<UpChoice>(), Ok(UpChoice::Axis(Axis::NegZ)));
    }

    #[test]
    fn orbits_around_each_axis_give_that_axis() {
        for a in Axis::ALL {
            let w = WorldUp::from_cameras(&orbit(a.vector(), 1.5, 60), true).unwrap();
            assert_eq!(w.axis, Some(a), "{}", w.describe());
            assert_eq!(w.source, UpSource::CameraHorizon);
            assert_eq!(w.rotation, a.to_y());
        }
        assert!(WorldUp::from_cameras(&[], true).is_none());
        assert!(WorldUp::choose(UpChoice::Auto, &[], true).is_identity());
        let flag = WorldUp::choose(UpChoice::Axis(Axis::PosZ), &orbit(DVec3::Y, 1.0, 8), true);
        assert_eq!((flag.axis, flag.source), (Some(Axis::PosZ), UpSource::Flag));
    }

    #[test]
    fn a_tilted_orbit_is_turned_upright_exactly() {
        // 30 degrees about X: away from every axis. The mean up of 1.5 turns is biased by the
        // elevations (enough to snap it to +Y); the horizon of the right vectors is not.
        let up = DVec3::new(0.0, 30f64.to_radians().cos(), 30f64.to_radians().sin());
        let cams = orbit(up, 1.5, 60);
        let mut mean = DVec3::ZERO;
        for m in &cams {
            mean += m.col(1).truncate();
        }
        let bias = mean.normalize().angle_between(up).to_degrees();
        assert!(bias > 5.0, "the mean up is off by {bias} degrees");
        assert_eq!(Axis::near(mean.normalize(), SNAP_DEGREES), Some(Axis::PosY));
        let w = WorldUp::from_cameras(&cams, true).unwrap();
        assert_eq!((w.axis, w.source), (None, UpSource::CameraHorizon));
        assert!(w.up.angle_between(up) < 1e-6, "{}", w.describe());
        assert!((w.rotation * up - DVec3::Y).length() < 1e-6);
        assert!((w.tilt_degrees() - 30.0).abs() < 1e-4);
        // The minimal rotation back is the inverse of the tilt.
        let tilt = DMat3::from_rotation_x(30f64.to_radians());
        assert!((w.rotation * tilt - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .all(|x| x.abs() < 1e-6));
    }

    #[test]
    fn cameras_that_never_turn_fall_back_to_the_mean() {
        // A dolly: one orientation, tilted, so no horizon plane is fixed.
        let up = DVec3::new(0.5, 0.8, 0.3).normalize();
        let c = orbit(up, 1.0, 4)[0];
        let w = WorldUp::from_cameras(&[c; 5], true).unwrap();
        assert_eq!(w.source, UpSource::Cameras);
        assert!(w.up.angle_between(c.col(1).truncate()) < 1e-6);
    }

    #[test]
    fn rolled_cameras_still_snap() {
        // Up to +-15 degrees of roll about each view axis (a handheld phone), Z up.
        let cams: Vec<DMat4> = orbit(DVec3::Z, 0.6, 40)
            .into_iter()
            .enumerate()
            .map(|(i, m)| m * DMat4::from_rotation_z(((i * 7919 % 31) as f64 - 15.0).to_radians()))
            .collect();
        assert_eq!(
            WorldUp::from_cameras(&cams, true).unwrap().axis,
            Some(Axis::PosZ)
        );
        // A COLMAP world's axes mean nothing: its up is the cameras' own, 13 degrees off +Z.
        let tilt = DMat4::from_rotation_x(13f64.to_radians());
        let tilted: Vec<DMat4> = orbit(DVec3::Z, 1.5, 40)
            .into_iter()
            .map(|m| tilt * m)
            .collect();
        let want = tilt.transform_vector3(DVec3::Z);
        let free = WorldUp::from_cameras(&tilted, false).unwrap();
        assert_eq!(free.axis, None);
        assert!(free.up.angle_between(want) < 1e-6, "{}", free.describe());
        assert_eq!(
            WorldUp::from_cameras(&tilted, true).unwrap().axis,
            Some(Axis::PosZ)
        );
    }

    #[test]
    fn minimal_rotations_take_any_direction_to_y() {
        for u in [
            DVec3::new(0.3, -0.2, 0.9),
            DVec3::new(-1.0, 1e-9, 0.0),
            DVec3::new(0.0, -1.0, 1e-14),
            DVec3::Y,
        ] {
            let r = rotation_to_y(u);
            assert!((r * u.normalize() - DVec3::Y).length() < 1e-9, "{u}");
            assert!((r.determinant() - 1.0).abs() < 1e-9);
            assert!((r * r.transpose() - DMat3::IDENTITY)
                .to_cols_array()
                .iter()
                .all(|x| x.abs() < 1e-9));
        }
    }

    #[test]
    fn cameras_and_world_maps_turn_with_the_world() {
        let w = WorldUp::from_axis(Axis::PosZ);
        let cam = orbit(DVec3::Z, 1.0, 5)[2];
        let turned = w.camera(cam);
        // The turned camera's up is near +Y and it sees a turned point where it saw the point.
        assert!(turned.col(1).truncate().y > 0.5);
        let p = Vec3::new(0.1, 0.2, 0.3);
        let seen = cam.inverse().transform_point3(p.as_dvec3());
        let p_turned = Vec3::from(w.point(p.to_array())).as_dvec3();
        let seen_turned = turned.inverse().transform_point3(p_turned);
        assert!((seen - seen_turned).length() < 1e-6);
        // A map of the world onto itself: turn, map, turn back.
        let m = Mat4::from_rotation_translation(
            glam::Quat::from_rotation_x(0.4),
            Vec3::new(1.0, 0.0, 0.0),
        );
        let q = Vec3::from(w.point(m.transform_point3(p).to_array()));
        let q2 = w
            .world_map(m)
            .transform_point3(Vec3::from(w.point(p.to_array())));
        assert!((q - q2).length() < 1e-6);
    }
}
