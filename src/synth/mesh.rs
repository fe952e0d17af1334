//! Triangulated capsules and ellipsoids assembled into one body mesh, each part bound to
//! a joint with ground-truth weights: rigid, or blended with the parent joint near the
//! part's own joint so bends stay smooth.

use glam::Vec3;

/// Longitude segments around every primitive.
const SEGMENTS: usize = 16;
/// Latitude rings per hemisphere.
const RINGS: usize = 6;

/// A mesh under construction: rest vertices, outward-wound triangles, colours and
/// per-vertex (joint, weight) pairs.
#[derive(Clone, Debug, Default)]
pub struct BodyMesh {
    /// Rest-pose vertex positions.
    pub vertices: Vec<Vec3>,
    /// Triangles, counter-clockwise seen from outside.
    pub faces: Vec<[u32; 3]>,
    /// Per-vertex albedo (linear RGB in [0, 1]).
    pub colors: Vec<[f32; 3]>,
    /// Per-vertex influences; weights sum to 1.
    pub influences: Vec<Vec<(usize, f32)>>,
}

/// How a part's vertices are weighted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Binding {
    /// Every vertex follows `joint` alone.
    Rigid {
        /// The joint.
        joint: usize,
    },
    /// Vertices near `from` (the joint's position, where the part meets its parent's part)
    /// blend smoothly from `parent` to `joint` over `width` along the part's axis.
    Blend {
        /// The joint the part belongs to.
        joint: usize,
        /// Its parent joint.
        parent: usize,
        /// Where the blend is centred (the joint's rest position).
        from: Vec3,
        /// Unit axis pointing into the part.
        axis: Vec3,
        /// Half width of the blend zone.
        width: f32,
    },
}

impl BodyMesh {
    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.vertices.len()
    }
    /// True when there are no vertices.
    pub fn is_empty(&self) -> bool {
        self.vertices.is_empty()
    }

    /// Adds a capsule with end centres `a`, `b` and radius `r` (a sphere when a == b).
    pub fn capsule(&mut self, a: Vec3, b: Vec3, r: f32, color: [f32; 3], bind: Binding) {
        let d = b - a;
        let len = d.length();
        let axis = if len > 1e-6 { d / len } else { Vec3::Y };
        let (u, v) = axis.any_orthonormal_pair();
        // Latitudes from the pole at `a` to the pole at `b`; the cylinder gets extra rings so
        // blended weights change gradually along it.
        let mid = ((len / r.max(1e-6)) as usize).min(8);
        let mut rings: Vec<(Vec3, f32, f32)> = Vec::new(); // (centre, radial scale, axial offset)
        let h = std::f32::consts::FRAC_PI_2 / RINGS as f32;
        for i in 1..=RINGS {
            let th = -std::f32::consts::FRAC_PI_2 + i as f32 * h;
            rings.push((a, th.cos(), th.sin()));
        }
        for m in 1..=mid {
            let c = a + d * (m as f32 / (mid + 1) as f32);
            rings.push((c, 1.0, 0.0));
        }
        for i in 0..RINGS {
            let th = i as f32 * h;
            rings.push((b, th.cos(), th.sin()));
        }
        let pole_a = a - axis * r;
        let pole_b = b + axis * r;
        let pts = rings.iter().flat_map(|&(c, rad, ax)| {
            (0..SEGMENTS).map(move |s| {
                let ph = s as f32 * std::f32::consts::TAU / SEGMENTS as f32;
                c + r * (rad * (ph.cos() * u + ph.sin() * v) + ax * axis)
            })
        });
        let verts: Vec<Vec3> = std::iter::once(pole_a)
            .chain(pts)
            .chain(std::iter::once(pole_b))
            .collect();
        self.push_lat_long(verts, rings.len(), color, bind);
    }

    /// Adds an ellipsoid at `centre` with semi-axes `radii` along the columns of `frame`.
    pub fn ellipsoid(
        &mut self,
        centre: Vec3,
        radii: Vec3,
        frame: glam::Mat3,
        color: [f32; 3],
        bind: Binding,
    ) {
        let n = 2 * RINGS - 1;
        let mut verts = Vec::with_capacity(n * SEGMENTS + 2);
        let at = |p: Vec3| centre + frame * (p * radii);
        verts.push(at(-Vec3::Y));
        for i in 1..=n {
            let th =
                -std::f32::consts::FRAC_PI_2 + i as f32 * std::f32::consts::PI / (n + 1) as f32;
            for s in 0..SEGMENTS {
                let ph = s as f32 * std::f32::consts::TAU / SEGMENTS as f32;
                // Longitude runs from +Z towards +X so triangles wind outward like the capsule.
                verts.push(at(Vec3::new(
                    th.cos() * ph.sin(),
                    th.sin(),
                    th.cos() * ph.cos(),
                )));
            }
        }
        verts.push(at(Vec3::Y));
        self.push_lat_long(verts, n, color, bind);
    }

    /// Appends a pole, `rings` x SEGMENTS ring vertices and a pole, stitched into triangles.
    fn push_lat_long(&mut self, verts: Vec<Vec3>, rings: usize, color: [f32; 3], bind: Binding) {
        let base = self.vertices.len() as u32;
        let last = (verts.len() - 1) as u32;
        let ring = |r: usize, s: usize| base + 1 + (r * SEGMENTS + s % SEGMENTS) as u32;
        for s in 0..SEGMENTS {
            self.faces.push([base, ring(0, s + 1), ring(0, s)]);
            for r in 0..rings - 1 {
                self.faces
                    .push([ring(r, s), ring(r, s + 1), ring(r + 1, s + 1)]);
                self.faces
                    .push([ring(r, s), ring(r + 1, s + 1), ring(r + 1, s)]);
            }
            self.faces
                .push([base + last, ring(rings - 1, s), ring(rings - 1, s + 1)]);
        }
        for p in verts {
            self.influences.push(weigh(bind, p));
            self.vertices.push(p);
            self.colors.push(color);
        }
    }
}

/// The (joint, weight) pairs of a vertex at `p` under `bind`.
fn weigh(bind: Binding, p: Vec3) -> Vec<(usize, f32)> {
    match bind {
        Binding::Rigid { joint } => vec![(joint, 1.0)],
        Binding::Blend {
            joint,
            parent,
            from,
            axis,
            width,
        } => {
            let s = (p - from).dot(axis);
            let x = ((s + width) / (2.0 * width.max(1e-6))).clamp(0.0, 1.0);
            let w = x * x * (3.0 - 2.0 * x);
            if w >= 1.0 {
                vec![(joint, 1.0)]
            } else if w <= 0.0 {
                vec![(parent, 1.0)]
            } else {
                vec![(joint, w), (parent, 1.0 - w)]
            }
        }
    }
}

/// Area-weighted vertex normals of a triangle mesh (zero for unused vertices).
pub fn vertex_normals(vertices: &[Vec3], faces: &[[u32; 3]]) -> Vec<Vec3> {
    let mut n = vec![Vec3::ZERO; vertices.len()];
    for f in faces {
        let [a, b, c] = f.map(|i| vertices[i as usize]);
        let fn_ = (b - a).cross(c - a);
        for &i in f {
            n[i as usize] += fn_;
        }
    }
    n.iter().map(|v| v.normalize_or_zero()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn closed_and_outward(m: &BodyMesh, inside: impl Fn(Vec3) -> Vec3) {
        // Every edge is shared by exactly two triangles in opposite directions.
        let mut edges = std::collections::HashMap::new();
        for f in &m.faces {
            for k in 0..3 {
                *edges.entry((f[k], f[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        for (&(a, b), &c) in &edges {
            assert_eq!(c, 1, "edge {a}-{b} used {c} times one way");
            assert_eq!(edges.get(&(b, a)), Some(&1), "edge {a}-{b} has no twin");
        }
        for f in &m.faces {
            let [a, b, c] = f.map(|i| m.vertices[i as usize]);
            let centroid = (a + b + c) / 3.0;
            assert!((b - a).cross(c - a).dot(centroid - inside(centroid)) > 0.0);
        }
    }

    #[test]
    fn capsule_is_closed_outward_and_round() {
        let mut m = BodyMesh::default();
        let (a, b, r) = (Vec3::ZERO, Vec3::new(1.0, 0.5, 0.0), 0.2);
        m.capsule(a, b, r, [1.0; 3], Binding::Rigid { joint: 0 });
        let axis_point = |p: Vec3| {
            let d = b - a;
            a + d * ((p - a).dot(d) / d.length_squared()).clamp(0.0, 1.0)
        };
        closed_and_outward(&m, axis_point);
        for &p in &m.vertices {
            assert!(((p - axis_point(p)).length() - r).abs() < 1e-5);
        }
    }

    #[test]
    fn ellipsoid_is_closed_and_outward() {
        let mut m = BodyMesh::default();
        let c = Vec3::new(0.0, 1.0, 0.0);
        let frame = glam::Mat3::from_rotation_z(0.3);
        m.ellipsoid(
            c,
            Vec3::new(0.3, 0.1, 0.2),
            frame,
            [1.0; 3],
            Binding::Rigid { joint: 2 },
        );
        closed_and_outward(&m, |_| c);
        assert!(m.influences.iter().all(|i| i == &vec![(2, 1.0)]));
    }

    #[test]
    fn blend_goes_from_parent_to_joint_and_sums_to_one() {
        let mut m = BodyMesh::default();
        let bind = Binding::Blend {
            joint: 1,
            parent: 0,
            from: Vec3::ZERO,
            axis: Vec3::X,
            width: 0.1,
        };
        m.capsule(Vec3::ZERO, Vec3::X, 0.1, [1.0; 3], bind);
        for (p, inf) in m.vertices.iter().zip(&m.influences) {
            let sum: f32 = inf.iter().map(|x| x.1).sum();
            assert!((sum - 1.0).abs() < 1e-6);
            let w1: f32 = inf.iter().filter(|x| x.0 == 1).map(|x| x.1).sum();
            if p.x >= 0.1 {
                assert_eq!(w1, 1.0);
            }
            if p.x <= -0.1 + 1e-6 {
                assert!(w1 < 1e-6);
            }
        }
    }
}
