//! A small CPU triangle rasterizer for ground-truth images: z-buffer, perspective-correct
//! Gouraud shading (Lambert + ambient), per-vertex colours, an alpha mask and optional
//! supersampling. It shares nothing with the Gaussian renderer, so evaluating a
//! reconstruction against these images is never circular.

use super::mesh::vertex_normals;
use crate::io::dnerf::RgbaImage;
use crate::scene::Camera;
use glam::{Vec2, Vec3};

/// Shading and sampling settings.
#[derive(Clone, Debug, PartialEq)]
pub struct RasterOptions {
    /// Samples per pixel along each axis (1 = no anti-aliasing, 3 = 9 samples per pixel).
    pub samples: u32,
    /// RGB written where nothing is drawn (alpha 0).
    pub background: [f32; 3],
    /// Direction towards the key light, world space.
    pub light: Vec3,
    /// Ambient share of the lighting in [0, 1].
    pub ambient: f32,
}

impl Default for RasterOptions {
    fn default() -> Self {
        RasterOptions {
            samples: 3,
            background: [1.0; 3],
            light: Vec3::new(0.35, 0.85, 0.4),
            ambient: 0.35,
        }
    }
}

/// Nearest depth drawn; triangles with a vertex closer than this are skipped (the
/// dataset cameras keep every creature far in front).
const NEAR: f32 = 1e-3;

/// Renders a triangle mesh through `cam`. Colours are straight (not premultiplied):
/// an edge pixel holds the mean colour of its covered samples and alpha = coverage.
pub fn render(
    cam: &Camera,
    vertices: &[Vec3],
    faces: &[[u32; 3]],
    colors: &[[f32; 3]],
    opt: &RasterOptions,
) -> RgbaImage {
    let ss = opt.samples.max(1);
    let (w, h) = (cam.width * ss, cam.height * ss);
    let normals = vertex_normals(vertices, faces);
    let eye = cam.position();
    let light = opt.light.normalize_or_zero();
    // Shade per vertex; normals facing away from the eye are flipped (two-sided lighting).
    let shaded: Vec<Vec3> = vertices
        .iter()
        .zip(&normals)
        .zip(colors)
        .map(|((&p, &n), &c)| {
            let n = if n.dot(eye - p) < 0.0 { -n } else { n };
            let diffuse = n.dot(light).max(0.0);
            Vec3::from(c) * (opt.ambient + (1.0 - opt.ambient) * diffuse)
        })
        .collect();
    let projected: Vec<(Vec2, f32)> = vertices
        .iter()
        .map(|&p| {
            let (uv, d) = cam.project(p);
            (uv * ss as f32, d)
        })
        .collect();
    let mut depth = vec![f32::INFINITY; (w * h) as usize];
    let mut color = vec![Vec3::ZERO; (w * h) as usize];
    for f in faces {
        let [a, b, c] = f.map(|i| projected[i as usize]);
        if a.1 <= NEAR || b.1 <= NEAR || c.1 <= NEAR {
            continue;
        }
        let area = edge(a.0, b.0, c.0);
        // Degenerate (or NaN) triangles cover nothing.
        if area.is_nan() || area.abs() <= 1e-12 {
            continue;
        }
        let lo = a.0.min(b.0).min(c.0).floor().max(Vec2::ZERO);
        let hi =
            a.0.max(b.0)
                .max(c.0)
                .ceil()
                .min(Vec2::new(w as f32, h as f32));
        if lo.x >= hi.x || lo.y >= hi.y {
            continue;
        }
        let inv = [1.0 / a.1, 1.0 / b.1, 1.0 / c.1];
        let col = f.map(|i| shaded[i as usize]);
        for y in lo.y as u32..hi.y as u32 {
            for x in lo.x as u32..hi.x as u32 {
                let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                let b0 = edge(b.0, c.0, p) / area;
                let b1 = edge(c.0, a.0, p) / area;
                let b2 = 1.0 - b0 - b1;
                if b0 < 0.0 || b1 < 0.0 || b2 < 0.0 {
                    continue;
                }
                // 1/depth is affine in screen space: interpolate it, then recover depth.
                let iz = b0 * inv[0] + b1 * inv[1] + b2 * inv[2];
                let z = 1.0 / iz;
                let k = (y * w + x) as usize;
                if z < depth[k] {
                    depth[k] = z;
                    color[k] =
                        (col[0] * (b0 * inv[0]) + col[1] * (b1 * inv[1]) + col[2] * (b2 * inv[2]))
                            * z;
                }
            }
        }
    }
    let (ow, oh) = (cam.width, cam.height);
    let mut pixels = Vec::with_capacity((ow * oh) as usize);
    let bg = Vec3::from(opt.background);
    for y in 0..oh {
        for x in 0..ow {
            let mut sum = Vec3::ZERO;
            let mut n = 0u32;
            for sy in 0..ss {
                for sx in 0..ss {
                    let k = ((y * ss + sy) * w + x * ss + sx) as usize;
                    if depth[k].is_finite() {
                        sum += color[k];
                        n += 1;
                    }
                }
            }
            let rgb = if n > 0 { sum / n as f32 } else { bg };
            let rgb = rgb.clamp(Vec3::ZERO, Vec3::ONE);
            pixels.push([rgb.x, rgb.y, rgb.z, n as f32 / (ss * ss) as f32]);
        }
    }
    RgbaImage {
        width: ow,
        height: oh,
        pixels,
    }
}

/// Twice the signed area of (a, b, p).
fn edge(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(size: u32) -> Camera {
        Camera::look_at(
            size,
            size,
            0.7,
            Vec3::new(0.0, 0.0, 3.0),
            Vec3::ZERO,
            Vec3::Y,
        )
    }

    fn quad(z: f32, half: f32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
        let v = vec![
            Vec3::new(-half, -half, z),
            Vec3::new(half, -half, z),
            Vec3::new(half, half, z),
            Vec3::new(-half, half, z),
        ];
        (v, vec![[0, 1, 2], [0, 2, 3]])
    }

    #[test]
    fn nearer_surface_wins_and_background_is_kept() {
        let (mut v, mut f) = quad(0.0, 0.5);
        let (v2, f2) = quad(0.5, 0.2);
        f.extend(f2.iter().map(|t| t.map(|i| i + 4)));
        v.extend(v2);
        let colors = [[1.0, 0.0, 0.0]; 4]
            .into_iter()
            .chain([[0.0, 0.0, 1.0]; 4])
            .collect::<Vec<_>>();
        let opt = RasterOptions {
            samples: 1,
            background: [0.0; 3],
            light: Vec3::Z,
            ambient: 0.0,
        };
        let img = render(&cam(64), &v, &f, &colors, &opt);
        let px = |x: u32, y: u32| img.pixels[(y * 64 + x) as usize];
        let mid = px(32, 32);
        assert!(mid[0] == 0.0 && mid[2] > 0.999 && mid[3] == 1.0, "{mid:?}");
        let side = px(32, 18);
        assert!(
            side[0] > 0.99 && side[2] == 0.0 && side[3] == 1.0,
            "{side:?}"
        );
        assert_eq!(px(1, 1), [0.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn supersampling_gives_fractional_edges_with_straight_colour() {
        // A quad edge through the middle of a pixel column.
        let v = vec![
            Vec3::new(-5.0, -5.0, 0.0),
            Vec3::new(0.0, -5.0, 0.0),
            Vec3::new(0.0, 5.0, 0.0),
            Vec3::new(-5.0, 5.0, 0.0),
        ];
        let f = [[0, 1, 2], [0, 2, 3]];
        let opt = RasterOptions {
            samples: 4,
            light: Vec3::Z,
            ambient: 1.0,
            ..RasterOptions::default()
        };
        // 63 pixels wide: x = 0 falls in the middle of pixel 31.
        let img = render(&cam(63), &v, &f, &[[0.2, 0.4, 0.6]; 4], &opt);
        let p = img.pixels[(31 * 63 + 31) as usize];
        assert!((p[3] - 0.5).abs() < 1e-6, "{p:?}");
        assert!((p[0] - 0.2).abs() < 1e-5 && (p[2] - 0.6).abs() < 1e-5);
        assert_eq!(img.pixels[(31 * 63 + 20) as usize][3], 1.0);
        assert_eq!(img.pixels[(31 * 63 + 40) as usize], [1.0, 1.0, 1.0, 0.0]);
    }

    #[test]
    fn behind_camera_and_degenerate_triangles_draw_nothing() {
        let v = vec![
            Vec3::new(0.0, 0.0, 4.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(2.0, 2.0, 0.0),
        ];
        let f = [[0, 1, 2], [1, 1, 3]];
        let img = render(&cam(16), &v, &f, &[[1.0; 3]; 4], &RasterOptions::default());
        assert!(img.pixels.iter().all(|p| p[3] == 0.0));
    }
}
