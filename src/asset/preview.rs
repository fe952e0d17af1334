//! A picture of a skinned asset: its mesh in its own colours (vertex colours times the
//! base-colour texture), skinned at two times, drawn side by side by the synthetic zoo's CPU
//! rasterizer with the skeleton over it. Given the asset re-read from
//! a written file, it shows what a user of that file gets.

use crate::io::dnerf::RgbaImage;
use crate::scene::Camera;
use crate::synth::raster::{render, RasterOptions};
use glam::{Vec2, Vec3};
use riggs_exporters::SkinnedAsset;

/// Width of each preview panel unless asked otherwise.
pub const DEFAULT_WIDTH: u32 = 480;

/// Why no preview could be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PreviewError {
    /// The asset has no triangle mesh.
    #[error("the asset has no triangle mesh to draw")]
    NoMesh,
    /// The panel size is out of range.
    #[error("preview panels of {0}x{1} pixels: give 16..=4096")]
    Size(u32, u32),
    /// Reading the asset or writing the picture failed.
    #[error(transparent)]
    Io(#[from] crate::io::IoError),
}

/// Re-reads the written `glb` (so the picture shows what a user gets) and saves its preview
/// at its first clip's start and its most different pose to `png`, each panel `width` x 3/4
/// `width`.
pub fn preview_file(
    glb: &std::path::Path,
    png: &std::path::Path,
    width: u32,
) -> Result<(), PreviewError> {
    let back = crate::io::gltf::read(glb)?;
    let img = render_preview(
        &back.asset,
        preview_times(&back.asset),
        width,
        panel_height(width),
    )?;
    crate::io::dnerf::save_image(png, &img)?;
    Ok(())
}

/// Mesh colour (straight RGB) of a mesh without colours or texture.
const SKIN: [f32; 3] = [0.62, 0.7, 0.82];
/// Bone colour.
const BONE: [f32; 4] = [0.85, 0.15, 0.1, 1.0];

/// The times a preview shows: the first clip's start and, of 32 times over the clip, the
/// pose whose skinned mesh lies farthest from the start's (so a periodic motion, whose middle often
/// repeats its start, still shows two different poses).
pub fn preview_times(a: &SkinnedAsset) -> [f32; 2] {
    let Some((clip, (lo, hi))) = a.clips.first().and_then(|c| Some((c, c.range()?))) else {
        return [0.0, 0.0];
    };
    let start = a.skinned_mesh(clip, lo);
    let spread = |t: f32| -> f64 {
        let pose = a.skinned_mesh(clip, t);
        pose.iter()
            .zip(&start)
            .map(|(p, q)| (0..3).map(|i| ((p[i] - q[i]) as f64).powi(2)).sum::<f64>())
            .sum()
    };
    // A still clip (or one without a mesh) shows its middle, as before.
    let far = (1..=32)
        .map(|k| lo + (hi - lo) * k as f32 / 32.0)
        .map(|t| (t, spread(t)))
        .fold(
            (0.5 * (lo + hi), 0.0),
            |best, x| if x.1 > best.1 { x } else { best },
        );
    [lo, far.0]
}

/// The height of a [`preview_file`] panel `width` wide (3/4 of it).
pub fn panel_height(width: u32) -> u32 {
    width.saturating_mul(3) / 4
}

/// Checks a preview panel size (16..=4096 on each side) before anything is drawn or written.
pub fn check_size(width: u32, height: u32) -> Result<(), PreviewError> {
    if !(16..=4096).contains(&width) || !(16..=4096).contains(&height) {
        return Err(PreviewError::Size(width, height));
    }
    Ok(())
}

/// Draws `a`'s mesh at `times` side by side (each panel `width` x `height`), shaded, with
/// bones (joint to parent) on top. One camera frames both poses.
pub fn render_preview(
    a: &SkinnedAsset,
    times: [f32; 2],
    width: u32,
    height: u32,
) -> Result<RgbaImage, PreviewError> {
    check_size(width, height)?;
    let mesh = a.mesh.as_ref().ok_or(PreviewError::NoMesh)?;
    if mesh.indices.len() < 3 {
        return Err(PreviewError::NoMesh);
    }
    let clip = a.clips.first().cloned().unwrap_or_default();
    let faces: Vec<[u32; 3]> = mesh
        .indices
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let poses: Vec<(Vec<Vec3>, Vec<Vec3>)> = times
        .iter()
        .map(|&t| {
            let verts = a
                .skinned_mesh(&clip, t)
                .into_iter()
                .map(Vec3::from)
                .collect();
            let joints = a
                .world_at(&clip, t)
                .iter()
                .map(|m| m.w_axis.truncate().as_vec3())
                .collect();
            (verts, joints)
        })
        .collect();
    let all: Vec<[f32; 3]> = poses
        .iter()
        .flat_map(|(v, _)| v.iter().map(|p| p.to_array()))
        .collect();
    let (lo, hi) = crate::scene::bbox(&all);
    let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
    let centre = 0.5 * (lo + hi);
    let radius = (0.5 * (hi - lo).length()).max(1e-6);
    let fov = 40f32.to_radians();
    let aspect = width as f32 / height as f32;
    let fit = (0.5 * fov).tan() * aspect.min(1.0);
    let dist = 1.15 * radius / fit.max(1e-3) + radius;
    // Three-quarter view from the front, a little above, in glTF's Y-up frame.
    let dir = Vec3::new(0.55, 0.35, 1.0).normalize();
    let cam = Camera::look_at(width, height, fov, centre + dist * dir, centre, Vec3::Y);
    let colors = looks(mesh).unwrap_or_else(|| vec![SKIN; mesh.positions.len()]);
    let opt = RasterOptions {
        light: dir + Vec3::new(0.0, 0.6, 0.0),
        ..RasterOptions::default()
    };
    let mut out = RgbaImage {
        width: 2 * width,
        height,
        pixels: vec![[1.0; 4]; (2 * width * height) as usize],
    };
    for (panel, (verts, joints)) in poses.iter().enumerate() {
        let img = render(&cam, verts, &faces, &colors, &opt);
        let x0 = panel as u32 * width;
        for y in 0..height {
            for x in 0..width {
                let p = img.pixels[(y * width + x) as usize];
                // Composite over white: the rasterizer's colours are straight.
                let rgb = [0, 1, 2].map(|c| p[c] * p[3] + (1.0 - p[3]));
                out.pixels[(y * 2 * width + x0 + x) as usize] = [rgb[0], rgb[1], rgb[2], 1.0];
            }
        }
        let px = |p: Vec3| {
            let (uv, d) = cam.project(p);
            (d > 0.0).then_some(uv + Vec2::new(x0 as f32, 0.0))
        };
        let lo_x = x0 as f32;
        let hi_x = (x0 + width) as f32;
        for (j, joint) in a.joints.iter().enumerate() {
            if let Some(p) = joint.parent {
                if let (Some(a2), Some(b2)) = (px(joints[j]), px(joints[p])) {
                    line(&mut out, a2, b2, lo_x, hi_x);
                }
            }
            if let Some(c) = px(joints[j]) {
                dot(&mut out, c, 2.5, lo_x, hi_x);
            }
        }
    }
    Ok(out)
}

/// The mesh's own colour at each vertex (sRGB-encoded), as a glTF viewer computes it there:
/// COLOR_0 times the base-colour texture at the vertex's UV. None for a mesh with neither.
/// Triangles are finer than the texels they cover, so per-vertex colours show the texture.
fn looks(mesh: &riggs_exporters::ProxyMesh) -> Option<Vec<[f32; 3]>> {
    use super::texture::{to_linear, to_srgb};
    let n = mesh.positions.len();
    let tex = mesh.material.as_ref().and_then(|m| {
        let png = if mesh.colors.is_empty() {
            &m.base_color_png
        } else {
            &m.base_color_over_vertex_png
        };
        image::load_from_memory(png).ok().map(|i| i.to_rgb8())
    });
    let tex = tex.filter(|_| mesh.uvs.len() == n);
    if mesh.colors.len() != n && tex.is_none() {
        return None;
    }
    Some(
        (0..n)
            .map(|v| {
                let base = mesh.colors.get(v).copied().unwrap_or([1.0; 3]);
                let t = tex.as_ref().map_or([1.0; 3], |img| {
                    let [u, w] = mesh.uvs[v];
                    let x = (u.clamp(0.0, 1.0) * (img.width() - 1) as f32).round() as u32;
                    let y = (w.clamp(0.0, 1.0) * (img.height() - 1) as f32).round() as u32;
                    img.get_pixel(x, y).0.map(|c| to_linear(c as f32 / 255.0))
                });
                [0, 1, 2].map(|c| to_srgb((base[c] * t[c]).clamp(0.0, 1.0)))
            })
            .collect(),
    )
}

/// A 2-pixel-wide line from `a` to `b`, clipped to the panel's columns [lo_x, hi_x).
fn line(img: &mut RgbaImage, a: Vec2, b: Vec2, lo_x: f32, hi_x: f32) {
    let steps = (b - a).length().ceil().max(1.0) as usize;
    for s in 0..=steps {
        let p = a + (b - a) * (s as f32 / steps as f32);
        dot(img, p, 1.0, lo_x, hi_x);
    }
}

/// A filled disc of radius `r` at `c`, clipped to the panel's columns.
fn dot(img: &mut RgbaImage, c: Vec2, r: f32, lo_x: f32, hi_x: f32) {
    let ri = r.ceil() as i64;
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            if (dx * dx + dy * dy) as f32 > r * r + 0.5 {
                continue;
            }
            let (x, y) = (c.x.floor() as i64 + dx, c.y.floor() as i64 + dy);
            if (x as f32) < lo_x || (x as f32) >= hi_x || y < 0 || y >= img.height as i64 {
                continue;
            }
            img.pixels[(y as u32 * img.width + x as u32) as usize] = BONE;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use riggs_exporters::{Channel, ChannelValues, Clip, Influences, Joint, ProxyMesh, Trs};

    /// A box on a two-joint chain whose second joint swings over one second.
    fn bent_box() -> SkinnedAsset {
        let mut positions = Vec::new();
        for z in [0.0f32, 2.0] {
            for (x, y) in [(-0.2, -0.2), (0.2, -0.2), (0.2, 0.2), (-0.2, 0.2)] {
                positions.push([x, y, z]);
            }
        }
        let quads = [
            [0, 1, 2, 3],
            [4, 7, 6, 5],
            [0, 4, 5, 1],
            [1, 5, 6, 2],
            [2, 6, 7, 3],
            [3, 7, 4, 0],
        ];
        let indices = quads
            .iter()
            .flat_map(|q| [q[0], q[1], q[2], q[0], q[2], q[3]])
            .collect();
        let influences = Influences {
            k: 1,
            joints: (0..8).map(|i| u16::from(i >= 4)).collect(),
            weights: vec![1.0; 8],
        };
        let joints = vec![
            Joint {
                name: "a".into(),
                parent: None,
                rest: Trs::default(),
            },
            Joint {
                name: "b".into(),
                parent: Some(0),
                rest: Trs {
                    translation: [0.0, 0.0, 1.0],
                    ..Trs::default()
                },
            },
        ];
        let (s, c) = (0.5f32.sin(), 0.5f32.cos());
        let mut a = SkinnedAsset {
            name: "box".into(),
            joints,
            inverse_binds: Vec::new(),
            mesh: Some(ProxyMesh {
                positions,
                indices,
                influences,
                ..ProxyMesh::default()
            }),
            splats: None,
            clips: vec![Clip {
                name: "swing".into(),
                channels: vec![Channel {
                    joint: 1,
                    times: vec![0.0, 1.0],
                    values: ChannelValues::Rotation(vec![[0.0, 0.0, 0.0, 1.0], [s, 0.0, 0.0, c]]),
                }],
                morph_weights: None,
            }],
        };
        a.inverse_binds = a.inverse_binds_from_rest();
        a
    }

    #[test]
    fn a_periodic_clip_previews_a_different_pose_than_its_start() {
        // Two swings in one clip: the middle repeats the start, the quarter is bent.
        let mut a = bent_box();
        let (s, c) = (0.5f32.sin(), 0.5f32.cos());
        let (id, bent) = ([0.0, 0.0, 0.0, 1.0], [s, 0.0, 0.0, c]);
        a.clips[0].channels[0].times = vec![0.0, 0.25, 0.5, 0.75, 1.0];
        a.clips[0].channels[0].values = ChannelValues::Rotation(vec![id, bent, id, bent, id]);
        assert_eq!(preview_times(&a), [0.0, 0.25]);
    }

    #[test]
    fn two_panels_differ_and_show_bones_and_mesh() {
        let a = bent_box();
        // The swing grows over the clip, so the pose farthest from the start is its end.
        assert_eq!(preview_times(&a), [0.0, 1.0]);
        let img = render_preview(&a, [0.0, 1.0], 64, 48).unwrap();
        assert_eq!((img.width, img.height), (128, 48));
        let panel = |k: u32| -> Vec<[f32; 4]> {
            (0..48)
                .flat_map(|y| (0..64).map(move |x| (y, x)))
                .map(|(y, x)| img.pixels[(y * 128 + k * 64 + x) as usize])
                .collect()
        };
        let (left, right) = (panel(0), panel(1));
        let count =
            |p: &[[f32; 4]], f: &dyn Fn(&[f32; 4]) -> bool| p.iter().filter(|c| f(c)).count();
        let is_bone = |c: &[f32; 4]| *c == BONE;
        let is_mesh = |c: &[f32; 4]| *c != BONE && c[0] < 0.95;
        assert!(count(&left, &is_bone) > 0 && count(&right, &is_bone) > 0);
        assert!(
            count(&left, &is_mesh) > 50,
            "the mesh should cover part of the panel"
        );
        let diff = left.iter().zip(&right).filter(|(a, b)| a != b).count();
        assert!(
            diff > 20,
            "the two poses should look different ({diff} pixels differ)"
        );
    }

    #[test]
    fn the_mesh_is_drawn_in_its_colours_times_its_texture() {
        let mut a = bent_box();
        let mesh = a.mesh.as_mut().unwrap();
        mesh.colors = vec![[1.0, 0.0, 0.0]; 8];
        let red = render_preview(&a, [0.0, 1.0], 64, 48).unwrap();
        let reddish = |img: &RgbaImage| {
            img.pixels
                .iter()
                .filter(|c| **c != BONE && c[0] > 0.2 && c[1] < 0.05 && c[2] < 0.05)
                .count()
        };
        assert!(reddish(&red) > 50, "red vertex colours should show");
        // A white-to-black texture over the same colours: half the mesh goes dark.
        let mesh = a.mesh.as_mut().unwrap();
        mesh.uvs = (0..8)
            .map(|v| [if v < 4 { 0.0 } else { 1.0 }, 0.5])
            .collect();
        let mut png = Vec::new();
        let img = image::RgbImage::from_fn(2, 1, |x, _| image::Rgb([255 * (1 - x as u8); 3]));
        image::DynamicImage::ImageRgb8(img)
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        mesh.material = Some(riggs_exporters::Material {
            base_color_over_vertex_png: png,
            ..Default::default()
        });
        let textured = render_preview(&a, [0.0, 1.0], 64, 48).unwrap();
        assert!(reddish(&textured) < reddish(&red));
        assert!(reddish(&textured) > 0);
    }

    #[test]
    fn no_mesh_or_bad_size_is_refused() {
        let mut a = bent_box();
        assert!(matches!(
            render_preview(&a, [0.0, 1.0], 8, 48),
            Err(PreviewError::Size(8, 48))
        ));
        a.mesh = None;
        assert!(matches!(
            render_preview(&a, [0.0, 1.0], 64, 48),
            Err(PreviewError::NoMesh)
        ));
    }
}
