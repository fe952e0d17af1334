//! A UV atlas for a proxy mesh: faces grouped into charts by the axis their normal points
//! along (a box projection), each connected chart projected flat onto its axis' plane,
//! charts whose projection folds over split into single faces, then every chart packed into
//! one square texture on shelves, with a gutter around each so filtering never reads a
//! neighbour's texels.
//!
//! A box projection keeps each chart's texel density uniform (texels per scene unit are the
//! same everywhere), which is what a texture baked from the capture wants, and it cannot
//! stretch a face by more than sqrt(3) (the normal is within 55 degrees of the axis).

use glam::Vec3;

/// Texels left empty around each chart.
pub const GUTTER: u32 = 2;

/// A mesh with one UV per vertex: the input's vertices split where charts meet.
#[derive(Clone, Debug, PartialEq)]
pub struct Atlas {
    /// For each output vertex, the input vertex it copies.
    pub source: Vec<u32>,
    /// UV of each output vertex, in [0, 1], v down (glTF's convention).
    pub uvs: Vec<[f32; 2]>,
    /// Triangles over the output vertices, in the input's order.
    pub faces: Vec<[u32; 3]>,
    /// Texture side in texels the atlas was packed for.
    pub size: u32,
    /// Texels per scene unit.
    pub density: f32,
    /// Charts packed.
    pub charts: usize,
}

/// One chart: its faces, projected flat.
struct Chart {
    faces: Vec<usize>,
    /// Chart-space corners per face (scene units), before packing.
    uv: Vec<[[f32; 2]; 3]>,
    lo: [f32; 2],
    hi: [f32; 2],
}

/// The two in-plane axes of a projection along axis `a` (0..6: +x, -x, +y, -y, +z, -z),
/// ordered so the projection keeps the face's winding.
fn plane(a: usize, p: Vec3) -> [f32; 2] {
    match a {
        0 => [-p.z, -p.y],
        1 => [p.z, -p.y],
        2 => [p.x, p.z],
        3 => [p.x, -p.z],
        4 => [p.x, -p.y],
        _ => [-p.x, -p.y],
    }
}

fn dominant_axis(n: Vec3) -> usize {
    let a = n.abs();
    if a.x >= a.y && a.x >= a.z {
        if n.x >= 0.0 {
            0
        } else {
            1
        }
    } else if a.y >= a.z {
        if n.y >= 0.0 {
            2
        } else {
            3
        }
    } else if n.z >= 0.0 {
        4
    } else {
        5
    }
}

/// Packs `faces` over `positions` into a `size` x `size` atlas.
pub fn build(positions: &[[f32; 3]], faces: &[[u32; 3]], size: u32) -> Atlas {
    let p = |i: u32| Vec3::from(positions[i as usize]);
    let normals: Vec<Vec3> = faces
        .iter()
        .map(|f| (p(f[1]) - p(f[0])).cross(p(f[2]) - p(f[0])))
        .collect();
    let axes: Vec<usize> = normals.iter().map(|n| dominant_axis(*n)).collect();
    let charts = split_folds(connected_charts(faces, &axes), faces, positions);
    // Gutters take texels from every chart: when they would take most of the texture (many
    // small charts on a small texture), a larger texture keeps the asked density.
    let area: f32 = charts
        .iter()
        .map(|c| (c.hi[0] - c.lo[0]) * (c.hi[1] - c.lo[1]))
        .sum::<f32>()
        .max(1e-30);
    let mut size = size.max(1);
    loop {
        let a = pack(&charts, area, faces, positions.len(), size);
        let ideal = size as f32 / area.sqrt();
        if a.density >= 0.5 * ideal || size >= MAX_SIZE {
            return a;
        }
        size *= 2;
    }
}

/// The largest texture [`build`] grows to.
pub const MAX_SIZE: u32 = 4096;

/// Connected components of faces sharing an edge and an axis.
fn connected_charts(faces: &[[u32; 3]], axes: &[usize]) -> Vec<(Vec<usize>, usize)> {
    use std::collections::HashMap;
    let mut by_edge: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (fi, f) in faces.iter().enumerate() {
        for e in 0..3 {
            let (a, b) = (f[e], f[(e + 1) % 3]);
            by_edge.entry((a.min(b), a.max(b))).or_default().push(fi);
        }
    }
    let mut chart = vec![usize::MAX; faces.len()];
    let mut out = Vec::new();
    for start in 0..faces.len() {
        if chart[start] != usize::MAX {
            continue;
        }
        let id = out.len();
        let mut members = vec![start];
        chart[start] = id;
        let mut i = 0;
        while i < members.len() {
            let f = faces[members[i]];
            for e in 0..3 {
                let (a, b) = (f[e], f[(e + 1) % 3]);
                for &g in &by_edge[&(a.min(b), a.max(b))] {
                    if chart[g] == usize::MAX && axes[g] == axes[start] {
                        chart[g] = id;
                        members.push(g);
                    }
                }
            }
            i += 1;
        }
        out.push((members, axes[start]));
    }
    out
}

/// Projects each chart; a chart whose projected faces overlap (a fold) becomes one chart per
/// face, which cannot overlap.
fn split_folds(
    charts: Vec<(Vec<usize>, usize)>,
    faces: &[[u32; 3]],
    positions: &[[f32; 3]],
) -> Vec<Chart> {
    let project = |members: Vec<usize>, axis: usize| {
        let uv: Vec<[[f32; 2]; 3]> = members
            .iter()
            .map(|&f| faces[f].map(|v| plane(axis, Vec3::from(positions[v as usize]))))
            .collect();
        let mut lo = [f32::INFINITY; 2];
        let mut hi = [f32::NEG_INFINITY; 2];
        for c in uv.iter().flatten() {
            for a in 0..2 {
                lo[a] = lo[a].min(c[a]);
                hi[a] = hi[a].max(c[a]);
            }
        }
        Chart {
            faces: members,
            uv,
            lo,
            hi,
        }
    };
    let mut out = Vec::new();
    for (members, axis) in charts {
        let c = project(members, axis);
        if c.faces.len() > 1 && folds(&c) {
            // Layers: each takes, in the chart's order, every face that overlaps none it
            // already holds. A fold has a few layers, so this keeps the charts few (one chart
            // per face would leave more gutter than texture on a noisy surface).
            let mut rest = c.faces;
            while !rest.is_empty() {
                let layer = fold_free(&project(rest.clone(), axis));
                let (mut keep, mut left) = (Vec::new(), Vec::new());
                for (f, free) in rest.into_iter().zip(layer) {
                    if free {
                        keep.push(f);
                    } else {
                        left.push(f);
                    }
                }
                out.push(project(keep, axis));
                rest = left;
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// Which faces of a projected chart, taken in order, overlap none of those taken before them
/// (the first face always does).
fn fold_free(c: &Chart) -> Vec<bool> {
    let (cell, w, h) = grid(c);
    let mut owner = vec![u32::MAX; w * h];
    c.uv.iter()
        .enumerate()
        .map(|(fi, t)| {
            let mut cells = Vec::new();
            let mut clash = false;
            raster(t, c.lo, cell, w, h, |x, y| {
                clash |= owner[y * w + x] != u32::MAX;
                cells.push(y * w + x);
            });
            if !clash || fi == 0 {
                for i in cells {
                    owner[i] = fi as u32;
                }
            }
            !clash || fi == 0
        })
        .collect()
}

/// The overlap grid of a projected chart: cell side and size, about 64 cells per face.
fn grid(c: &Chart) -> (f32, usize, usize) {
    let n = c.faces.len();
    let ext = [c.hi[0] - c.lo[0], c.hi[1] - c.lo[1]];
    let area = (ext[0] * ext[1]).max(1e-30);
    let cell = (area / (64.0 * n as f32)).sqrt().max(1e-12);
    (
        cell,
        ((ext[0] / cell) as usize + 1).min(4096),
        ((ext[1] / cell) as usize + 1).min(4096),
    )
}

/// Whether two faces of a projected chart cover the same point: faces are rasterised on a
/// grid of about 64 cells per face, and a cell centre inside two faces is a fold.
fn folds(c: &Chart) -> bool {
    let (cell, w, h) = grid(c);
    let mut owner = vec![u32::MAX; w * h];
    for (fi, t) in c.uv.iter().enumerate() {
        let mut fold = false;
        raster(t, c.lo, cell, w, h, |x, y| {
            let o = &mut owner[y * w + x];
            if *o != u32::MAX && *o != fi as u32 {
                fold = true;
            }
            *o = fi as u32;
        });
        if fold {
            return true;
        }
    }
    false
}

/// The columns and rows (half-open) of a `w` x `h` grid that triangle `t`'s bounding box
/// touches, in grid units.
pub(super) fn cell_range(t: &[[f32; 2]; 3], w: usize, h: usize) -> ([usize; 2], [usize; 2]) {
    let lo = |k: usize| t[0][k].min(t[1][k]).min(t[2][k]).floor().max(0.0) as usize;
    let hi = |k: usize, n: usize| (t[0][k].max(t[1][k]).max(t[2][k]).ceil() as usize).min(n);
    ([lo(0), hi(0, w)], [lo(1), hi(1, h)])
}

/// Calls `f(x, y)` for every cell of a `w` x `h` grid (origin `lo`, spacing `cell`) whose
/// centre lies strictly inside triangle `t`.
fn raster(
    t: &[[f32; 2]; 3],
    lo: [f32; 2],
    cell: f32,
    w: usize,
    h: usize,
    mut f: impl FnMut(usize, usize),
) {
    let g = |p: [f32; 2]| [(p[0] - lo[0]) / cell, (p[1] - lo[1]) / cell];
    let (a, b, c) = (g(t[0]), g(t[1]), g(t[2]));
    let edge = |p: [f32; 2], q: [f32; 2], x: f32, y: f32| {
        (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0])
    };
    let area = edge(a, b, c[0], c[1]);
    if area.abs() < 1e-12 {
        return;
    }
    let ([x0, x1], [y0, y1]) = cell_range(&[a, b, c], w, h);
    for y in y0..y1 {
        for x in x0..x1 {
            let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
            let s = area.signum();
            let (e0, e1, e2) = (
                edge(a, b, px, py) * s,
                edge(b, c, px, py) * s,
                edge(c, a, px, py) * s,
            );
            // Strictly inside, with a small margin so faces sharing an edge do not collide.
            let m = 1e-3 * area.abs();
            if e0 > m && e1 > m && e2 > m {
                f(x, y);
            }
        }
    }
}

/// Shelf packing at the largest density that fits `size`: charts sorted by height, placed
/// left to right with the gutter on every side, a new shelf when a row is full.
/// `area` is the charts' total bounding area in scene units, where the density search starts.
fn pack(charts: &[Chart], area: f32, faces: &[[u32; 3]], vertices: usize, size: u32) -> Atlas {
    let fits = |density: f32| -> bool { place(charts, density, size).is_some() };
    // Largest density that fits: grow until it fails, then bisect.
    let mut lo = 0.0f32;
    let mut hi = (size as f32 * size as f32 / area).sqrt();
    while fits(hi) && hi < 1e12 {
        lo = hi;
        hi *= 2.0;
    }
    for _ in 0..24 {
        let mid = 0.5 * (lo + hi);
        if fits(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let density = lo;
    let origins = place(charts, density, size).unwrap_or_else(|| vec![[0.0; 2]; charts.len()]);
    // Split vertices: one output vertex per (input vertex, chart).
    let mut source = Vec::new();
    let mut uvs = Vec::new();
    let mut out_faces = vec![[0u32; 3]; faces.len()];
    // The latest output vertex of each input vertex, and the chart of each output vertex.
    let mut map = vec![u32::MAX; vertices];
    let mut chart_of: Vec<u32> = Vec::new();
    let s = size as f32;
    for (ci, (c, o)) in charts.iter().zip(&origins).enumerate() {
        for (k, &f) in c.faces.iter().enumerate() {
            for corner in 0..3 {
                let v = faces[f][corner];
                let m = map[v as usize];
                let id = if m != u32::MAX && chart_of[m as usize] == ci as u32 {
                    m
                } else {
                    let id = source.len() as u32;
                    let q = c.uv[k][corner];
                    let t = [
                        o[0] + (q[0] - c.lo[0]) * density,
                        o[1] + (q[1] - c.lo[1]) * density,
                    ];
                    source.push(v);
                    uvs.push([t[0] / s, t[1] / s]);
                    map[v as usize] = id;
                    chart_of.push(ci as u32);
                    id
                };
                out_faces[f][corner] = id;
            }
        }
    }
    Atlas {
        source,
        uvs,
        faces: out_faces,
        size,
        density,
        charts: charts.len(),
    }
}

/// Texel origin of each chart at `density`, or None when they do not fit.
fn place(charts: &[Chart], density: f32, size: u32) -> Option<Vec<[f32; 2]>> {
    let g = GUTTER as f32;
    let dims: Vec<[f32; 2]> = charts
        .iter()
        .map(|c| {
            [
                (c.hi[0] - c.lo[0]) * density + 2.0 * g,
                (c.hi[1] - c.lo[1]) * density + 2.0 * g,
            ]
        })
        .collect();
    let mut order: Vec<usize> = (0..charts.len()).collect();
    order.sort_by(|&a, &b| dims[b][1].total_cmp(&dims[a][1]).then(a.cmp(&b)));
    let s = size as f32;
    let mut out = vec![[0.0; 2]; charts.len()];
    let (mut x, mut y, mut row) = (0.0f32, 0.0f32, 0.0f32);
    for i in order {
        let [w, h] = dims[i].map(f32::ceil);
        if w > s || h > s {
            return None;
        }
        if x + w > s {
            x = 0.0;
            y += row;
            row = 0.0;
        }
        if y + h > s {
            return None;
        }
        out[i] = [x + g, y + g];
        x += w;
        row = row.max(h);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed box of 12 triangles, outward facing.
    fn cube() -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let p: Vec<[f32; 3]> = (0..8)
            .map(|i| [(i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32])
            .collect();
        let quads = [
            [0, 2, 3, 1], // -z
            [4, 5, 7, 6], // +z
            [0, 1, 5, 4], // -y
            [2, 6, 7, 3], // +y
            [0, 4, 6, 2], // -x
            [1, 3, 7, 5], // +x
        ];
        let f = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        (p, f)
    }

    /// Every texel of the atlas belongs to at most one face, and every UV is in [0, 1].
    fn assert_no_overlap(a: &Atlas) {
        let n = a.size as usize;
        let mut owner = vec![u32::MAX; n * n];
        for (fi, f) in a.faces.iter().enumerate() {
            let t = f.map(|v| {
                let uv = a.uvs[v as usize];
                [uv[0] * a.size as f32, uv[1] * a.size as f32]
            });
            raster(&t, [0.0, 0.0], 1.0, n, n, |x, y| {
                assert!(
                    owner[y * n + x] == u32::MAX,
                    "texel ({x}, {y}) of faces {} and {fi}",
                    owner[y * n + x]
                );
                owner[y * n + x] = fi as u32;
            });
        }
        assert!(a.uvs.iter().flatten().all(|c| (0.0..=1.0).contains(c)));
    }

    #[test]
    fn a_cube_gets_six_charts_that_do_not_overlap() {
        let (p, f) = cube();
        let a = build(&p, &f, 64);
        assert_eq!(a.charts, 6);
        // Each corner of the cube is in three charts.
        assert_eq!(a.source.len(), 24);
        assert_eq!(a.faces.len(), 12);
        assert_no_overlap(&a);
        // The faces keep their positions through `source`.
        for (f, g) in a.faces.iter().zip(&f) {
            for c in 0..3 {
                assert_eq!(a.source[f[c] as usize], g[c]);
            }
        }
        // Six unit squares with gutters fill a good part of the texture.
        let per_face = a.density * a.density;
        assert!(6.0 * per_face > 0.25 * 64.0 * 64.0, "density {}", a.density);
    }

    #[test]
    fn a_folded_chart_is_split_and_still_packs() {
        // Two triangles facing +z that overlap in projection (one above the other).
        let p = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 0.5],
            [1.0, 0.0, 0.5],
            [0.0, 1.0, 0.5],
        ];
        // The first two share edge 0-1 and face +z, so they start as one chart, but the
        // second lies over the first in projection.
        let f = vec![[0, 1, 2], [0, 1, 5], [3, 4, 5]];
        let a = build(&p, &f, 32);
        assert_no_overlap(&a);
        assert!(a.charts >= 2);
    }

    #[test]
    fn a_spiral_ramp_folds_into_a_few_layers_not_one_chart_per_face() {
        // Three turns of a ramp facing mostly +y: one connected +y chart whose turns lie over
        // each other in projection.
        let (turns, steps, rings) = (3usize, 40usize, 4usize);
        let mut p = Vec::new();
        for s in 0..=turns * steps {
            let a = s as f32 / steps as f32 * std::f32::consts::TAU;
            for r in 0..=rings {
                let rad = 1.0 + r as f32 * 0.25;
                p.push([rad * a.cos(), 0.02 * s as f32, rad * a.sin()]);
            }
        }
        let id = |s: usize, r: usize| (s * (rings + 1) + r) as u32;
        let mut f = Vec::new();
        for s in 0..turns * steps {
            for r in 0..rings {
                f.push([id(s, r), id(s, r + 1), id(s + 1, r + 1)]);
                f.push([id(s, r), id(s + 1, r + 1), id(s + 1, r)]);
            }
        }
        let a = build(&p, &f, 128);
        assert_no_overlap(&a);
        assert!(
            a.charts <= 4 * turns,
            "{} charts for {} faces",
            a.charts,
            f.len()
        );
        // Thousands of single-face charts would leave no room but gutters.
        assert!(a.density > 10.0, "density {}", a.density);
    }

    #[test]
    fn many_small_charts_get_a_larger_texture_instead_of_no_density() {
        // 600 separate tiny triangles facing every way, on a 16-texel texture.
        let mut p = Vec::new();
        let mut f = Vec::new();
        for i in 0..600u32 {
            let o = [(i % 10) as f32, (i / 10 % 10) as f32, (i / 100) as f32];
            let d = 0.3;
            p.extend([
                o,
                [o[0] + d, o[1], o[2]],
                [o[0], o[1] + d, o[2] + d * (i % 3) as f32],
            ]);
            f.push([3 * i, 3 * i + 1, 3 * i + 2]);
        }
        let a = build(&p, &f, 16);
        assert_no_overlap(&a);
        assert!(a.size > 16, "the texture stayed at {}", a.size);
        assert!(a.density > 1.0, "density {}", a.density);
    }

    #[test]
    fn a_finer_texture_gets_a_higher_density() {
        let (p, f) = cube();
        let small = build(&p, &f, 64);
        let large = build(&p, &f, 512);
        assert_eq!((small.size, large.size), (64, 512));
        assert!(
            large.density > 6.0 * small.density,
            "{} vs {}",
            large.density,
            small.density
        );
        assert_no_overlap(&large);
    }
}
