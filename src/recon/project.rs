//! Fast pinhole projection with a cached world-to-camera matrix and its Jacobian, in the
//! convention of `riggs::scene::Camera::project` (looks down -Z, +Y up, pixel v downwards).

use crate::scene::Camera;

/// A camera prepared for many projections.
#[derive(Clone, Debug)]
pub struct Projector {
    /// World-to-camera rotation rows and translation, f32.
    r: [[f32; 3]; 3],
    t: [f32; 3],
    /// Intrinsics.
    pub fx: f32,
    /// Focal length y.
    pub fy: f32,
    /// Principal point x.
    pub cx: f32,
    /// Principal point y.
    pub cy: f32,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
}

impl Projector {
    /// Caches the inverse of the camera's pose (computed in f64 for accuracy).
    pub fn new(cam: &Camera) -> Self {
        let m = cam.cam_to_world.as_dmat4().inverse();
        let c = m.to_cols_array_2d();
        Projector {
            r: [
                [c[0][0] as f32, c[1][0] as f32, c[2][0] as f32],
                [c[0][1] as f32, c[1][1] as f32, c[2][1] as f32],
                [c[0][2] as f32, c[1][2] as f32, c[2][2] as f32],
            ],
            t: [c[3][0] as f32, c[3][1] as f32, c[3][2] as f32],
            fx: cam.fx,
            fy: cam.fy,
            cx: cam.cx,
            cy: cam.cy,
            width: cam.width,
            height: cam.height,
        }
    }

    /// Camera-space coordinates of a world point.
    pub fn to_cam(&self, p: [f32; 3]) -> [f32; 3] {
        let r = &self.r;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.t[2],
        ]
    }

    /// Pixel coordinates and depth (positive in front) of a world point.
    pub fn project(&self, p: [f32; 3]) -> ([f32; 2], f32) {
        let c = self.to_cam(p);
        let depth = -c[2];
        (
            [
                self.cx + self.fx * c[0] / depth,
                self.cy - self.fy * c[1] / depth,
            ],
            depth,
        )
    }

    /// Pixel coordinates and the 2x3 Jacobian d(u, v)/d(world point); None behind the camera.
    pub fn project_with_jacobian(&self, p: [f32; 3]) -> Option<([f32; 2], [[f32; 3]; 2])> {
        let c = self.to_cam(p);
        let depth = -c[2];
        if !(depth > 1e-6) {
            return None;
        }
        let inv = 1.0 / depth;
        let uv = [
            self.cx + self.fx * c[0] * inv,
            self.cy - self.fy * c[1] * inv,
        ];
        // u = cx + fx x / (-z): du/dc = fx [1/d, 0, x/d^2]; v = cy - fy y / (-z): dv/dc = -fy [0, 1/d, y/d^2].
        let du = [self.fx * inv, 0.0, self.fx * c[0] * inv * inv];
        let dv = [0.0, -self.fy * inv, -self.fy * c[1] * inv * inv];
        let mut j = [[0.0f32; 3]; 2];
        for a in 0..3 {
            j[0][a] = du[0] * self.r[0][a] + du[1] * self.r[1][a] + du[2] * self.r[2][a];
            j[1][a] = dv[0] * self.r[0][a] + dv[1] * self.r[1][a] + dv[2] * self.r[2][a];
        }
        Some((uv, j))
    }

    /// Whether pixel coordinates fall inside the image.
    pub fn inside(&self, uv: [f32; 2]) -> bool {
        uv[0] >= 0.0 && uv[1] >= 0.0 && uv[0] < self.width as f32 && uv[1] < self.height as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn cam() -> Camera {
        Camera::look_at(
            64,
            48,
            0.9,
            Vec3::new(2.0, 1.0, 3.0),
            Vec3::new(0.1, 0.0, -0.2),
            Vec3::Y,
        )
    }

    #[test]
    fn matches_camera_project() {
        let c = cam();
        let p = Projector::new(&c);
        for q in [[0.0f32, 0.0, 0.0], [0.3, -0.2, 0.5], [-0.4, 0.6, 0.1]] {
            let (a, da) = c.project(Vec3::from(q));
            let (b, db) = p.project(q);
            assert!(
                (a.x - b[0]).abs() < 1e-3 && (a.y - b[1]).abs() < 1e-3,
                "{a} {b:?}"
            );
            assert!((da - db).abs() < 1e-4);
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let p = Projector::new(&cam());
        let q = [0.3f32, -0.2, 0.5];
        let (_, j) = p.project_with_jacobian(q).unwrap();
        let eps = 1e-3;
        for a in 0..3 {
            let mut x = q;
            let mut y = q;
            x[a] += eps;
            y[a] -= eps;
            let (u1, _) = p.project(x);
            let (u0, _) = p.project(y);
            for r in 0..2 {
                let fd = (u1[r] - u0[r]) / (2.0 * eps);
                assert!(
                    (fd - j[r][a]).abs() < 1e-2 * (1.0 + fd.abs()),
                    "{fd} vs {}",
                    j[r][a]
                );
            }
        }
        // Behind the camera there is no projection.
        assert!(p.project_with_jacobian([4.0, 2.0, 6.0]).is_none());
    }
}
