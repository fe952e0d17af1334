//! The standard skinned asset: what every exporter writes and what riggs' own
//! skinning evaluates. Matrices are column-major `[f32; 16]` as in glTF.

use glam::{DMat4, DQuat, DVec3};

/// A local transform: translation, rotation (unit quaternion x, y, z, w), scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trs {
    /// Translation.
    pub translation: [f32; 3],
    /// Rotation quaternion (x, y, z, w).
    pub rotation: [f32; 4],
    /// Scale per axis.
    pub scale: [f32; 3],
}

impl Default for Trs {
    fn default() -> Self {
        Trs {
            translation: [0.0; 3],
            rotation: [0.0, 0.0, 0.0, 1.0],
            scale: [1.0; 3],
        }
    }
}

impl Trs {
    /// The matrix T * R * S in f64.
    pub fn matrix(&self) -> DMat4 {
        DMat4::from_scale_rotation_translation(
            v3(self.scale),
            quat(self.rotation),
            v3(self.translation),
        )
    }
}

/// One joint of the skin: a node in the joint tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Unique name.
    pub name: String,
    /// Parent joint; None for the single root. Parents come before children.
    pub parent: Option<usize>,
    /// Rest-pose local transform relative to the parent (world for the root).
    pub rest: Trs,
}

/// Sparse influences: `k` (joint, weight) slots per element, unused slots (0, 0.0).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Influences {
    /// Slots per element.
    pub k: usize,
    /// joints[i * k + s].
    pub joints: Vec<u16>,
    /// weights[i * k + s], each element's weights summing to 1.
    pub weights: Vec<f32>,
}

impl Influences {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.weights.len().checked_div(self.k).unwrap_or(0)
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A triangle mesh bound to the skin (the proxy mesh, or the input's own rest mesh).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ProxyMesh {
    /// Rest (bind-pose) positions, world space.
    pub positions: Vec<[f32; 3]>,
    /// Triangle corner indices.
    pub indices: Vec<u32>,
    /// Skin influences per vertex.
    pub influences: Influences,
    /// Morph target displacements (applied before skinning), one list per target.
    pub morph_targets: Vec<Vec<[f32; 3]>>,
    /// Unit vertex normals at rest (empty: none written; viewers compute their own).
    pub normals: Vec<[f32; 3]>,
    /// Texture coordinates per vertex, v down as in glTF (empty: none).
    pub uvs: Vec<[f32; 2]>,
    /// Vertex colours, linear RGB (empty: none): the fallback for tools without textures.
    pub colors: Vec<[f32; 3]>,
    /// The surface's material (None: the viewer's default).
    pub material: Option<Material>,
}

/// A PBR material with a base-colour texture (glTF metallic-roughness, USD PreviewSurface).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Material {
    /// Name of the material.
    pub name: String,
    /// PNG bytes of the base-colour texture (sRGB), or empty for none: what USD shows.
    pub base_color_png: Vec<u8>,
    /// The same texture divided by the mesh's interpolated vertex colours, for glTF, which
    /// multiplies a base-colour texture by COLOR_0 (empty: the mesh has no vertex colours).
    pub base_color_over_vertex_png: Vec<u8>,
    /// Texture side in texels (for checks and reports).
    pub texture_size: u32,
    /// Perceptual roughness in [0, 1].
    pub roughness: f32,
    /// Metalness in [0, 1].
    pub metallic: f32,
}

/// Gaussian splats in the KHR_gaussian_splatting convention (linear scale and opacity).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Splats {
    /// Rest positions, world space.
    pub positions: Vec<[f32; 3]>,
    /// Unit quaternions (x, y, z, w).
    pub rotations: Vec<[f32; 4]>,
    /// Linear scales per axis.
    pub scales: Vec<[f32; 3]>,
    /// Linear opacity in [0, 1].
    pub opacities: Vec<f32>,
    /// SH degree 0..=3.
    pub sh_degree: u8,
    /// `(sh_degree + 1)^2` RGB coefficients per splat, DC first.
    pub sh: Vec<[f32; 3]>,
    /// Skin influences per splat.
    pub influences: Influences,
}

/// Keyframe values of one animated property.
#[derive(Clone, Debug, PartialEq)]
pub enum ChannelValues {
    /// Local translations.
    Translation(Vec<[f32; 3]>),
    /// Local rotations (x, y, z, w), consecutive keys in one hemisphere.
    Rotation(Vec<[f32; 4]>),
    /// Local scales.
    Scale(Vec<[f32; 3]>),
}

impl ChannelValues {
    /// Number of keys.
    pub fn len(&self) -> usize {
        match self {
            ChannelValues::Translation(v) | ChannelValues::Scale(v) => v.len(),
            ChannelValues::Rotation(v) => v.len(),
        }
    }
    /// True when there are no keys.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A LINEAR-interpolated channel on one joint's local transform.
#[derive(Clone, Debug, PartialEq)]
pub struct Channel {
    /// Target joint.
    pub joint: usize,
    /// Key times in seconds, strictly increasing.
    pub times: Vec<f32>,
    /// Key values, one per time.
    pub values: ChannelValues,
}

/// Animated morph-target weights.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct MorphWeights {
    /// Key times in seconds.
    pub times: Vec<f32>,
    /// weights[key * targets + target].
    pub weights: Vec<f32>,
}

/// An animation clip.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Clip {
    /// Clip name.
    pub name: String,
    /// Joint channels; a joint without a channel keeps its rest transform.
    pub channels: Vec<Channel>,
    /// Morph weights of the proxy mesh, if it has targets.
    pub morph_weights: Option<MorphWeights>,
}

impl Clip {
    /// (first, last) key time over all channels, or None without keys.
    pub fn range(&self) -> Option<(f32, f32)> {
        let mut r: Option<(f32, f32)> = None;
        let times = self
            .channels
            .iter()
            .map(|c| &c.times)
            .chain(self.morph_weights.iter().map(|m| &m.times));
        for t in times {
            if let (Some(a), Some(b)) = (t.first(), t.last()) {
                r = Some(r.map_or((*a, *b), |(lo, hi)| (lo.min(*a), hi.max(*b))));
            }
        }
        r
    }
}

/// A rigged, animated asset: joint tree, inverse binds, skinned mesh and splats, clips.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct SkinnedAsset {
    /// Asset name (used for the scene and prims).
    pub name: String,
    /// Joints, parents before children, one root.
    pub joints: Vec<Joint>,
    /// Inverse bind matrix per joint (column-major); the inverse of its rest world matrix.
    pub inverse_binds: Vec<[f32; 16]>,
    /// Skinned triangle mesh.
    pub mesh: Option<ProxyMesh>,
    /// Gaussian splats.
    pub splats: Option<Splats>,
    /// Animation clips.
    pub clips: Vec<Clip>,
}

impl SkinnedAsset {
    /// Rest-pose world matrix of every joint.
    pub fn rest_world(&self) -> Vec<DMat4> {
        self.world_from_locals(
            &self
                .joints
                .iter()
                .map(|j| j.rest.matrix())
                .collect::<Vec<_>>(),
        )
    }

    /// Inverse binds computed from the rest pose, column-major f32, last row exactly (0,0,0,1).
    pub fn inverse_binds_from_rest(&self) -> Vec<[f32; 16]> {
        self.rest_world()
            .iter()
            .map(|m| exact_affine(&m.inverse()))
            .collect()
    }

    /// Local transform of every joint in `clip` at time `t` (clamped to the keys).
    pub fn local_at(&self, clip: &Clip, t: f32) -> Vec<Trs> {
        let mut locals: Vec<Trs> = self.joints.iter().map(|j| j.rest).collect();
        for c in &clip.channels {
            let Some(l) = locals.get_mut(c.joint) else {
                continue;
            };
            let (i, a) = key_segment(&c.times, t);
            match &c.values {
                ChannelValues::Translation(v) => {
                    l.translation = lerp3(v[i], v[(i + 1).min(v.len() - 1)], a)
                }
                ChannelValues::Scale(v) => l.scale = lerp3(v[i], v[(i + 1).min(v.len() - 1)], a),
                ChannelValues::Rotation(v) => {
                    let q = quat(v[i])
                        .slerp(quat(v[(i + 1).min(v.len() - 1)]), a as f64)
                        .normalize();
                    l.rotation = [q.x as f32, q.y as f32, q.z as f32, q.w as f32];
                }
            }
        }
        locals
    }

    /// World matrix of every joint in `clip` at time `t`.
    pub fn world_at(&self, clip: &Clip, t: f32) -> Vec<DMat4> {
        self.world_from_locals(
            &self
                .local_at(clip, t)
                .iter()
                .map(|l| l.matrix())
                .collect::<Vec<_>>(),
        )
    }

    /// Skinning matrix (world x inverse bind) of every joint in `clip` at time `t`.
    pub fn skin_matrices(&self, clip: &Clip, t: f32) -> Vec<DMat4> {
        self.world_at(clip, t)
            .iter()
            .zip(&self.inverse_binds)
            .map(|(w, ib)| *w * DMat4::from_cols_array(&ib.map(|v| v as f64)))
            .collect()
    }

    /// Morph weights of `clip` at time `t` (zeros without an animation).
    pub fn morph_weights_at(&self, clip: &Clip, t: f32) -> Vec<f32> {
        let targets = self.mesh.as_ref().map_or(0, |m| m.morph_targets.len());
        let mut w = vec![0.0; targets];
        if let Some(mw) = clip
            .morph_weights
            .as_ref()
            .filter(|m| !m.times.is_empty() && targets > 0)
        {
            let (i, a) = key_segment(&mw.times, t);
            let j = (i + 1).min(mw.times.len() - 1);
            for (k, wk) in w.iter_mut().enumerate() {
                let (x, y) = (mw.weights[i * targets + k], mw.weights[j * targets + k]);
                *wk = x + (y - x) * a;
            }
        }
        w
    }

    /// The proxy mesh's skinned vertex positions (morphs applied first) at time `t`.
    pub fn skinned_mesh(&self, clip: &Clip, t: f32) -> Vec<[f32; 3]> {
        let Some(m) = &self.mesh else {
            return Vec::new();
        };
        let mw = self.morph_weights_at(clip, t);
        let rest: Vec<[f32; 3]> = (0..m.positions.len())
            .map(|i| {
                let mut p = m.positions[i];
                for (target, w) in m.morph_targets.iter().zip(&mw) {
                    for a in 0..3 {
                        p[a] += w * target[i][a];
                    }
                }
                p
            })
            .collect();
        skin_points(&self.skin_matrices(clip, t), &rest, &m.influences)
    }

    /// The splats posed at time `t`: centres skinned like the mesh, each splat turned and
    /// scaled by its heaviest joint's skinning matrix. That is exact for splats bound to
    /// one joint (riggs' rigid layout) and the usual approximation for blended ones;
    /// higher SH degrees are not rotated.
    pub fn posed_splats(&self, clip: &Clip, t: f32) -> Option<Splats> {
        let s = self.splats.as_ref()?;
        let skin = self.skin_matrices(clip, t);
        let parts: Vec<(DVec3, DQuat)> = skin
            .iter()
            .map(|m| {
                let (scale, rot, _) = m.to_scale_rotation_translation();
                (scale, rot)
            })
            .collect();
        let inf = &s.influences;
        let heaviest = |i: usize| {
            (0..inf.k)
                .max_by(|&a, &b| inf.weights[i * inf.k + a].total_cmp(&inf.weights[i * inf.k + b]))
                .map_or(0, |slot| inf.joints[i * inf.k + slot] as usize)
        };
        let mut out = s.clone();
        out.positions = skin_points(&skin, &s.positions, inf);
        for i in 0..s.positions.len() {
            let Some((scale, rot)) = parts.get(heaviest(i)) else {
                continue;
            };
            let q = (*rot * DQuat::from_array(s.rotations[i].map(f64::from))).normalize();
            out.rotations[i] = q.as_quat().to_array();
            out.scales[i] = [
                (s.scales[i][0] as f64 * scale.x) as f32,
                (s.scales[i][1] as f64 * scale.y) as f32,
                (s.scales[i][2] as f64 * scale.z) as f32,
            ];
        }
        Some(out)
    }

    fn world_from_locals(&self, locals: &[DMat4]) -> Vec<DMat4> {
        let mut world: Vec<DMat4> = Vec::with_capacity(locals.len());
        for (j, l) in locals.iter().enumerate() {
            let w = match self.joints[j].parent {
                Some(p) if p < j => world[p] * *l,
                _ => *l,
            };
            world.push(w);
        }
        world
    }
}

/// Linear blend skinning of `points` with per-joint skinning matrices.
pub fn skin_points(skin: &[DMat4], points: &[[f32; 3]], inf: &Influences) -> Vec<[f32; 3]> {
    points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let p = v3(*p);
            let mut acc = DVec3::ZERO;
            for s in 0..inf.k {
                let w = inf.weights[i * inf.k + s] as f64;
                if w != 0.0 {
                    acc += w * skin[inf.joints[i * inf.k + s] as usize].transform_point3(p);
                }
            }
            [acc.x as f32, acc.y as f32, acc.z as f32]
        })
        .collect()
}

/// A column-major f32 copy of an affine matrix with the last row exactly (0, 0, 0, 1).
pub fn exact_affine(m: &DMat4) -> [f32; 16] {
    let mut a = m.to_cols_array().map(|v| v as f32);
    a[3] = 0.0;
    a[7] = 0.0;
    a[11] = 0.0;
    a[15] = 1.0;
    a
}

/// Key index i and blend factor in [0, 1] between keys i and i+1 for time t (clamped).
pub fn key_segment(times: &[f32], t: f32) -> (usize, f32) {
    let n = times.len();
    if n <= 1 || t <= times[0] {
        return (0, 0.0);
    }
    if t >= times[n - 1] {
        return (n - 1, 0.0);
    }
    let i = times.partition_point(|&k| k <= t) - 1;
    let a = (t - times[i]) / (times[i + 1] - times[i]);
    (i, a.clamp(0.0, 1.0))
}

fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn v3(v: [f32; 3]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

fn quat(q: [f32; 4]) -> DQuat {
    DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64).normalize()
}
