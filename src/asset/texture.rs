//! The capture's colour baked onto a proxy mesh: a base-colour texture over its UV atlas and a
//! colour per vertex, both read from the rig's Gaussians at rest.
//!
//! A surface point takes the opacity- and kernel-weighted mean colour of the Gaussians near
//! the point just inside the surface (the proxy bounds the splats, so those are the splats a
//! camera sees there). Reading the Gaussians directly needs no renders and no visibility
//! test, and is the same from every side; the Gaussians' view-dependent colour is dropped
//! (degree-0 SH only), as a diffuse texture cannot hold it.

use super::atlas::{Atlas, GUTTER};
use super::proxy::PointGrid;
use crate::scene::Gaussians;
use glam::Vec3;
use rayon::prelude::*;

/// SH degree-0 basis constant: colour = 0.5 + C0 * coefficient.
const SH_C0: f32 = 0.282_094_8;
/// Gaussians read per surface point.
const NEIGHBOURS: usize = 16;

/// A baked base colour. glTF multiplies a primitive's base-colour texture by its COLOR_0
/// (Blender's importer builds exactly that node tree), so a mesh with both needs a texture
/// of colour over vertex colour: the vertex colours are an upper envelope of the colour over
/// the faces around each vertex (a tool without textures shows them, a little light), and
/// the texture for glTF holds the ratio, which then never exceeds 1. USD wires texture and
/// vertex colours separately and takes the true colour.
#[derive(Clone, Debug, PartialEq)]
pub struct Baked {
    /// Texture side in texels.
    pub size: u32,
    /// size x size RGBA8 texels of the colour (sRGB-encoded), row-major from the top (v = 0).
    pub rgba: Vec<u8>,
    /// The same texels as colour over the interpolated vertex colour (sRGB-encoded): the
    /// texture to multiply by `vertex_linear`.
    pub rgba_over_vertex: Vec<u8>,
    /// Vertex colour per input vertex, linear, in [0, 1].
    pub vertex_linear: Vec<[f32; 3]>,
    /// Share of the texture's texels covered by faces (before the gutter fill).
    pub coverage: f32,
}

/// sRGB-encoded to linear.
pub(crate) fn to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear to sRGB-encoded.
pub(crate) fn to_srgb(c: f32) -> f32 {
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// The diffuse colour of each Gaussian (sRGB-encoded, clamped to [0, 1]).
fn colours(g: &Gaussians) -> Vec<Vec3> {
    (0..g.len())
        .map(|i| {
            let dc = g.sh_of(i)[0];
            Vec3::from(dc.map(|c| (0.5 + SH_C0 * c).clamp(0.0, 1.0)))
        })
        .collect()
}

/// Colour at `p` from the Gaussians near it.
fn colour_at(p: Vec3, g: &Gaussians, cols: &[Vec3], index: &PointGrid) -> Vec3 {
    let near = index.nearest(p, NEIGHBOURS);
    let (mut acc, mut wsum) = (Vec3::ZERO, 0.0f32);
    for &(i, d2) in &near {
        let s = Vec3::from(g.linear_scale(i)).max_element().max(1e-9);
        let w = g.opacity(i) * (-0.5 * d2 / (s * s)).exp();
        acc += w * cols[i];
        wsum += w;
    }
    if wsum > 1e-12 {
        acc / wsum
    } else {
        near.first().map_or(Vec3::splat(0.5), |&(i, _)| cols[i])
    }
}

/// Area-weighted unit vertex normals, shared by vertices at the same position (an atlas
/// splits vertices at chart seams; the surface stays smooth across them). A vertex with no
/// area around it gets +Y, so every normal is unit length as glTF requires.
pub fn vertex_normals(positions: &[[f32; 3]], faces: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut weld = std::collections::HashMap::new();
    let slot: Vec<usize> = positions
        .iter()
        .map(|p| {
            let n = weld.len();
            *weld.entry(p.map(f32::to_bits)).or_insert(n)
        })
        .collect();
    let mut n = vec![Vec3::ZERO; weld.len()];
    for f in faces {
        let p = f.map(|v| Vec3::from(positions[v as usize]));
        let c = (p[1] - p[0]).cross(p[2] - p[0]);
        for v in f {
            n[slot[*v as usize]] += c;
        }
    }
    slot.iter()
        .map(|&s| n[s].try_normalize().unwrap_or(Vec3::Y).to_array())
        .collect()
}

/// Bakes the Gaussians' colour onto the mesh `positions`/`faces` through `atlas` (built from
/// the same mesh). `inset` is how far inside the surface the colour is read.
pub fn bake(
    g: &Gaussians,
    positions: &[[f32; 3]],
    faces: &[[u32; 3]],
    atlas: &Atlas,
    inset: f32,
) -> Baked {
    let cols = colours(g);
    let index = PointGrid::new(&g.positions);
    let normals = vertex_normals(positions, faces);
    let read = |p: Vec3, n: Vec3| colour_at(p - inset * n, g, &cols, &index);
    let size = atlas.size as usize;
    // Texels each face covers: (texel, barycentrics, linear colour).
    type Texel = (usize, [f32; 3], Vec3);
    let texels: Vec<Vec<Texel>> = atlas
        .faces
        .par_iter()
        .enumerate()
        .map(|(fi, f)| {
            let uv = f.map(|v| {
                let t = atlas.uvs[v as usize];
                [t[0] * size as f32, t[1] * size as f32]
            });
            let src = faces[fi];
            let p = src.map(|v| Vec3::from(positions[v as usize]));
            let nrm = src.map(|v| Vec3::from(normals[v as usize]));
            let mut out = Vec::new();
            covered(&uv, size, |x, y, b| {
                let point = b[0] * p[0] + b[1] * p[1] + b[2] * p[2];
                let normal = (b[0] * nrm[0] + b[1] * nrm[1] + b[2] * nrm[2]).normalize_or_zero();
                let c = read(point, normal);
                out.push((
                    y * size + x,
                    b,
                    Vec3::new(to_linear(c.x), to_linear(c.y), to_linear(c.z)),
                ));
            });
            out
        })
        .collect();
    // The envelope: each vertex at least as bright, per channel, as every texel and corner of
    // the faces around it, so any colour interpolated over a face bounds that face's texels.
    let corner: Vec<Vec3> = positions
        .par_iter()
        .zip(&normals)
        .map(|(p, n)| {
            read(Vec3::from(*p), Vec3::from(*n))
                .to_array()
                .map(to_linear)
                .into()
        })
        .collect();
    let mut envelope: Vec<Vec3> = corner.clone();
    for (fi, list) in texels.iter().enumerate() {
        let mut top = faces[fi]
            .iter()
            .fold(Vec3::ZERO, |m, &v| m.max(corner[v as usize]));
        for t in list {
            top = top.max(t.2);
        }
        for &v in &faces[fi] {
            envelope[v as usize] = envelope[v as usize].max(top);
        }
    }
    let floor = Vec3::splat(1.0 / 255.0);
    let vertex_linear: Vec<[f32; 3]> = envelope
        .iter()
        .map(|c| c.max(floor).min(Vec3::ONE).to_array())
        .collect();
    let mut rgb = vec![Vec3::ZERO; size * size];
    let mut ratio = vec![Vec3::ZERO; size * size];
    let mut set = vec![false; size * size];
    for (fi, list) in texels.iter().enumerate() {
        let v = faces[fi].map(|k| Vec3::from(vertex_linear[k as usize]));
        for &(i, b, c) in list {
            let under = b[0] * v[0] + b[1] * v[1] + b[2] * v[2];
            rgb[i] = c;
            ratio[i] = (c / under.max(floor)).min(Vec3::ONE);
            set[i] = true;
        }
    }
    let coverage = set.iter().filter(|s| **s).count() as f32 / (size * size) as f32;
    fill_gutter(&mut [&mut rgb, &mut ratio], &mut set, size);
    let encode = |img: &[Vec3]| -> Vec<u8> {
        img.iter()
            .flat_map(|c| {
                let q = |v: f32| (to_srgb(v.clamp(0.0, 1.0)) * 255.0 + 0.5) as u8;
                [q(c.x), q(c.y), q(c.z), 255]
            })
            .collect()
    };
    Baked {
        size: atlas.size,
        rgba: encode(&rgb),
        rgba_over_vertex: encode(&ratio),
        vertex_linear,
        coverage,
    }
}

/// The gutter and a little beyond take their neighbours' values, so filtering at a chart's
/// edge reads the chart.
fn fill_gutter(images: &mut [&mut Vec<Vec3>], set: &mut [bool], size: usize) {
    for _ in 0..(2 * GUTTER + 2) {
        let prev = set.to_vec();
        let src: Vec<Vec<Vec3>> = images.iter().map(|i| i.to_vec()).collect();
        for y in 0..size {
            for x in 0..size {
                let i = y * size + x;
                if prev[i] {
                    continue;
                }
                let mut acc = vec![Vec3::ZERO; images.len()];
                let mut n = 0.0;
                for (dx, dy) in [
                    (-1i64, 0i64),
                    (1, 0),
                    (0, -1),
                    (0, 1),
                    (-1, -1),
                    (1, 1),
                    (-1, 1),
                    (1, -1),
                ] {
                    let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                    if xx >= 0 && yy >= 0 && (xx as usize) < size && (yy as usize) < size {
                        let j = yy as usize * size + xx as usize;
                        if prev[j] {
                            for (a, s) in acc.iter_mut().zip(&src) {
                                *a += s[j];
                            }
                            n += 1.0;
                        }
                    }
                }
                if n > 0.0 {
                    for (img, a) in images.iter_mut().zip(&acc) {
                        img[i] = *a / n;
                    }
                    set[i] = true;
                }
            }
        }
    }
}

/// Calls `f(x, y, barycentrics)` for each texel whose centre the texture-space triangle `t`
/// covers, plus the texels its edges touch (so thin faces leave no holes).
fn covered(t: &[[f32; 2]; 3], size: usize, mut f: impl FnMut(usize, usize, [f32; 3])) {
    let [a, b, c] = *t;
    let det = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
    if det.abs() < 1e-12 {
        return;
    }
    let ([x0, x1], [y0, y1]) = super::atlas::cell_range(t, size, size);
    // Half a texel's diagonal in barycentric terms, per edge.
    let slack = 0.75;
    let edge_len = |p: [f32; 2], q: [f32; 2]| {
        ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2))
            .sqrt()
            .max(1e-9)
    };
    let (lbc, lca, lab) = (edge_len(b, c), edge_len(c, a), edge_len(a, b));
    for y in y0..y1 {
        for x in x0..x1 {
            let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
            let w1 = ((px - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (py - a[1])) / det;
            let w2 = ((b[0] - a[0]) * (py - a[1]) - (px - a[0]) * (b[1] - a[1])) / det;
            let w0 = 1.0 - w1 - w2;
            // Distance outside each edge in texels: barycentric times twice the area / edge.
            let area2 = det.abs();
            let out0 = -w0 * area2 / lbc;
            let out1 = -w1 * area2 / lca;
            let out2 = -w2 * area2 / lab;
            if out0 <= slack && out1 <= slack && out2 <= slack {
                let clamp = |v: f32| v.clamp(0.0, 1.0);
                let (c0, c1, c2) = (clamp(w0), clamp(w1), clamp(w2));
                let s = (c0 + c1 + c2).max(1e-9);
                f(x, y, [c0 / s, c1 / s, c2 / s]);
            }
        }
    }
}

/// The texture side (a power of two in 256..=4096) that gives about one texel per pixel of
/// the object as the training views see it: the surface is about three times the largest
/// silhouette, and the atlas fills about half the texture.
pub fn texture_size_for(silhouette_px: f64) -> u32 {
    let texels = 3.0 * silhouette_px.max(1.0) / 0.5;
    (texels.sqrt().ceil() as u32)
        .next_power_of_two()
        .clamp(256, 4096)
}

/// Triangles that keep the proxy's facets near a pixel each in the training views (the
/// surface is about three times the silhouette).
pub fn triangle_budget_for(silhouette_px: f64) -> usize {
    ((3.0 * silhouette_px.max(1.0)) as usize).clamp(2_000, 100_000)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scales;

    /// Gaussians on a unit sphere, red above the equator, blue below.
    fn sphere(n: usize) -> Gaussians {
        let mut positions = Vec::new();
        let mut sh = Vec::new();
        for i in 0..n {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - z * z).sqrt();
            let phi = i as f32 * 2.399_963;
            positions.push([r * phi.cos(), r * phi.sin(), z]);
            let c = if z > 0.0 {
                [1.0, 0.0, 0.0]
            } else {
                [0.0, 0.0, 1.0]
            };
            sh.push(c.map(|v: f32| (v - 0.5) / SH_C0));
        }
        Gaussians {
            positions,
            scales: Scales::Isotropic(vec![(0.08f32).ln(); n]),
            rotations: vec![[1.0, 0.0, 0.0, 0.0]; n],
            opacity_logits: vec![4.0; n],
            sh_degree: 0,
            sh,
        }
    }

    #[test]
    fn a_two_coloured_sphere_bakes_into_its_texture_and_vertices() {
        let g = sphere(2000);
        // An octahedron around the sphere, subdivided once.
        let p: Vec<[f32; 3]> = vec![
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
        ];
        let f: Vec<[u32; 3]> = vec![
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ];
        let atlas = super::super::atlas::build(&p, &f, 64);
        let b = bake(&g, &p, &f, &atlas, 0.0);
        assert_eq!(b.rgba.len(), 64 * 64 * 4);
        assert_eq!(b.rgba_over_vertex.len(), 64 * 64 * 4);
        assert!(b.coverage > 0.2, "coverage {}", b.coverage);
        // The top vertex is red, the bottom one blue (their faces reach the equator, where the
        // other colour bleeds in); the equator's see both halves, so they are bright in both.
        assert!(
            b.vertex_linear[4][0] > 0.9 && b.vertex_linear[4][1] < 0.1,
            "{:?}",
            b.vertex_linear[4]
        );
        assert!(
            b.vertex_linear[5][2] > 0.9 && b.vertex_linear[5][1] < 0.1,
            "{:?}",
            b.vertex_linear[5]
        );
        assert!(
            b.vertex_linear[0][0] > 0.9 && b.vertex_linear[0][2] > 0.9,
            "{:?}",
            b.vertex_linear[0]
        );
        // A texel at each face's centroid has the face's colour.
        for (fi, face) in atlas.faces.iter().enumerate() {
            let uv = face.iter().fold([0.0; 2], |a, v| {
                let t = atlas.uvs[*v as usize];
                [a[0] + t[0] / 3.0, a[1] + t[1] / 3.0]
            });
            let (x, y) = ((uv[0] * 64.0) as usize, (uv[1] * 64.0) as usize);
            let at = (y * 64 + x) * 4;
            let px = &b.rgba[at..at + 3];
            let top = f[fi].contains(&4);
            if top {
                assert!(px[0] > 200 && px[2] < 60, "face {fi}: {px:?}");
            } else {
                assert!(px[2] > 200 && px[0] < 60, "face {fi}: {px:?}");
            }
            // Texture times interpolated vertex colour gives the colour back (glTF's rule).
            let bary = [1.0 / 3.0; 3];
            let under: Vec3 = atlas.faces[fi]
                .iter()
                .zip(bary)
                .map(|(v, w)| w * Vec3::from(b.vertex_linear[atlas.source[*v as usize] as usize]))
                .sum();
            let lin = |q: u8| to_linear(q as f32 / 255.0);
            let r = &b.rgba_over_vertex[at..at + 3];
            for c in 0..3 {
                let back = lin(r[c]) * under[c];
                assert!(
                    (back - lin(px[c])).abs() < 0.03,
                    "face {fi} channel {c}: {back} vs {}",
                    lin(px[c])
                );
            }
        }
    }

    #[test]
    fn sizes_follow_the_object_on_screen() {
        assert_eq!(texture_size_for(0.0), 256);
        assert_eq!(texture_size_for(12_000.0), 512);
        assert_eq!(texture_size_for(1e9), 4096);
        assert_eq!(triangle_budget_for(12_000.0), 36_000);
        assert_eq!(triangle_budget_for(10.0), 2_000);
    }
}
