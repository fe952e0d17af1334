/// A pinhole camera in the D-NeRF/OpenGL convention: it looks down its local -Z,
/// +Y is image up, +X image right; `cam_to_world` is column-major 4x4.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal lengths in pixels.
    pub fx: f32,
    /// Focal length along y in pixels.
    pub fy: f32,
    /// Principal point in pixels (from the top-left corner).
    pub cx: f32,
    /// Principal point y in pixels.
    pub cy: f32,
    /// Camera-to-world transform.
    pub cam_to_world: glam::Mat4,
}

impl Camera {
    /// A camera from a horizontal field of view in radians, principal point at the centre.
    pub fn from_fov_x(width: u32, height: u32, fov_x: f32, cam_to_world: glam::Mat4) -> Self {
        let f = 0.5 * width as f32 / (0.5 * fov_x).tan();
        Camera {
            width,
            height,
            fx: f,
            fy: f,
            cx: width as f32 * 0.5,
            cy: height as f32 * 0.5,
            cam_to_world,
        }
    }
    /// A camera at `eye` looking at `target` with world `up`.
    pub fn look_at(
        width: u32,
        height: u32,
        fov_x: f32,
        eye: glam::Vec3,
        target: glam::Vec3,
        up: glam::Vec3,
    ) -> Self {
        // look_at_rh builds world-to-camera with the camera looking down -Z: exactly our convention.
        let w2c = glam::Mat4::look_at_rh(eye, target, up);
        let mut c2w = w2c.inverse();
        // The inverse leaves rounding noise in the last row; the convention wants it exact.
        c2w.x_axis.w = 0.0;
        c2w.y_axis.w = 0.0;
        c2w.z_axis.w = 0.0;
        c2w.w_axis.w = 1.0;
        Self::from_fov_x(width, height, fov_x, c2w)
    }
    /// World-to-camera transform.
    pub fn world_to_cam(&self) -> glam::Mat4 {
        self.cam_to_world.inverse()
    }
    /// Camera centre in world space.
    pub fn position(&self) -> glam::Vec3 {
        self.cam_to_world.w_axis.truncate()
    }
    /// Projects a world point to pixel coordinates and its depth along the view axis
    /// (positive in front of the camera).
    pub fn project(&self, p: glam::Vec3) -> (glam::Vec2, f32) {
        let c = self.world_to_cam().transform_point3(p);
        let depth = -c.z;
        let u = self.cx + self.fx * c.x / depth;
        let v = self.cy - self.fy * c.y / depth;
        (glam::Vec2::new(u, v), depth)
    }
}
