//! `SkinnedAsset` -> GLB (glTF 2.0 binary) with a skin, a LINEAR clip per asset clip,
//! morph targets and KHR_gaussian_splatting splat primitives.
//!
//! The JSON is assembled as `serde_json` values: gltf-json's typed `Semantic` cannot
//! name the `KHR_gaussian_splatting:*` attributes (it prefixes custom names with `_`).
//! Node order: joint j is node j, then the splat nodes, the skinned node and the
//! optional root-transform node (Z-up rotation and scale).

use crate::asset::{ChannelValues, Influences, SkinnedAsset};
use crate::check::{check, CheckError};
use crate::{as_written, ExportOptions, SplatLayout, UpAxis, WeightFormat};
use glam::{DMat4, DQuat, DVec3};
use serde_json::{json, Map, Value};
use std::collections::HashMap;

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_BYTE: u32 = 5121;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;
/// Attribute prefix of the splat extension.
pub const SPLAT_PREFIX: &str = "KHR_gaussian_splatting:";

/// Writes `asset` as GLB bytes after running every check; nothing is produced on error.
pub fn write_glb(asset: &SkinnedAsset, opts: &ExportOptions) -> Result<Vec<u8>, CheckError> {
    check(asset)?;
    let a = as_written(asset, opts);
    let mut b = Builder::default();
    let nj = a.joints.len();
    let mut nodes: Vec<Value> = a
        .joints
        .iter()
        .map(|j| {
            let mut n = Map::new();
            n.insert("name".into(), json!(j.name));
            trs_into(&mut n, j.rest.translation, j.rest.rotation, j.rest.scale);
            Value::Object(n)
        })
        .collect();
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); nj];
    for (j, joint) in a.joints.iter().enumerate() {
        if let Some(p) = joint.parent {
            children[p].push(j);
        }
    }
    let root = a
        .joints
        .iter()
        .position(|j| j.parent.is_none())
        .unwrap_or(0);
    let mut meshes: Vec<Value> = Vec::new();
    let joint_type = if nj <= 256 {
        UNSIGNED_BYTE
    } else {
        UNSIGNED_SHORT
    };

    // The skinned node's primitives: the proxy mesh, then skinned splats.
    let mut skinned_prims: Vec<Value> = Vec::new();
    let mut materials: Option<(Value, Option<(Value, Value, Value)>)> = None;
    let mut mesh_extras: Option<Value> = None;
    let mut morph_count = 0;
    if let Some(m) = a.mesh.as_ref().filter(|m| !m.positions.is_empty()) {
        let mut attrs = Map::new();
        attrs.insert(
            "POSITION".into(),
            json!(b.vec3(&m.positions, Some(ARRAY_BUFFER), true)),
        );
        skin_attributes(
            &mut b,
            &mut attrs,
            &m.influences,
            joint_type,
            opts.weight_format,
        );
        if !m.normals.is_empty() {
            attrs.insert(
                "NORMAL".into(),
                json!(b.vec3(&m.normals, Some(ARRAY_BUFFER), false)),
            );
        }
        if !m.uvs.is_empty() {
            attrs.insert("TEXCOORD_0".into(), json!(b.vec2(&m.uvs)));
        }
        if !m.colors.is_empty() {
            attrs.insert(
                "COLOR_0".into(),
                json!(b.vec3(&m.colors, Some(ARRAY_BUFFER), false)),
            );
        }
        let mut prim = Map::new();
        prim.insert("attributes".into(), Value::Object(attrs));
        prim.insert("mode".into(), json!(4));
        if let Some(mat) = &m.material {
            prim.insert("material".into(), json!(0));
            materials = material_json(&mut b, mat, !m.colors.is_empty());
        }
        if !m.indices.is_empty() {
            prim.insert(
                "indices".into(),
                json!(b.indices(&m.indices, m.positions.len())),
            );
        }
        if !m.morph_targets.is_empty() {
            morph_count = m.morph_targets.len();
            let targets: Vec<Value> = m
                .morph_targets
                .iter()
                .map(|t| json!({"POSITION": b.vec3(t, Some(ARRAY_BUFFER), true)}))
                .collect();
            prim.insert("targets".into(), json!(targets));
            mesh_extras = Some(json!({
                "targetNames": (0..morph_count).map(|i| format!("target_{i}")).collect::<Vec<_>>()
            }));
        }
        skinned_prims.push(Value::Object(prim));
    }
    if let Some(s) = a.splats.as_ref().filter(|s| !s.positions.is_empty()) {
        match opts.splats {
            SplatLayout::Skinned => {
                let mut attrs = splat_attributes(
                    &mut b,
                    &s.positions,
                    &s.rotations,
                    &s.scales,
                    &s.opacities,
                    s.sh_degree,
                    &s.sh,
                );
                skin_attributes(
                    &mut b,
                    &mut attrs,
                    &s.influences,
                    joint_type,
                    opts.weight_format,
                );
                skinned_prims.push(splat_primitive(attrs));
            }
            SplatLayout::Rigid => {
                let groups = group_by_joint(&s.influences.joints, nj);
                for (j, idx) in groups.iter().enumerate().filter(|(_, g)| !g.is_empty()) {
                    let ib = DMat4::from_cols_array(&a.inverse_binds[j].map(|v| v as f64));
                    let (ib_scale, ib_rot, _) = ib.to_scale_rotation_translation();
                    let pos: Vec<[f32; 3]> = idx
                        .iter()
                        .map(|&i| f3(ib.transform_point3(d3(s.positions[i]))))
                        .collect();
                    let rot: Vec<[f32; 4]> = idx
                        .iter()
                        .map(|&i| {
                            let q = (ib_rot * dq(s.rotations[i])).normalize();
                            [q.x as f32, q.y as f32, q.z as f32, q.w as f32]
                        })
                        .collect();
                    let scl: Vec<[f32; 3]> = idx
                        .iter()
                        .map(|&i| {
                            let v = s.scales[i];
                            [
                                (v[0] as f64 * ib_scale.x) as f32,
                                (v[1] as f64 * ib_scale.y) as f32,
                                (v[2] as f64 * ib_scale.z) as f32,
                            ]
                        })
                        .collect();
                    let op: Vec<f32> = idx.iter().map(|&i| s.opacities[i]).collect();
                    let c = (s.sh_degree as usize + 1).pow(2);
                    let sh: Vec<[f32; 3]> = idx
                        .iter()
                        .flat_map(|&i| s.sh[i * c..(i + 1) * c].iter().copied())
                        .collect();
                    let attrs = splat_attributes(&mut b, &pos, &rot, &scl, &op, s.sh_degree, &sh);
                    meshes.push(json!({
                        "name": format!("{}_splats", a.joints[j].name),
                        "primitives": [splat_primitive(attrs)]
                    }));
                    let node = nodes.len();
                    nodes.push(json!({
                        "name": format!("{}_splats", a.joints[j].name),
                        "mesh": meshes.len() - 1
                    }));
                    children[j].push(node);
                }
            }
            SplatLayout::None => {}
        }
    }
    for (j, c) in children.iter().enumerate() {
        if !c.is_empty() {
            nodes[j]["children"] = json!(c);
        }
    }

    let mut scene_nodes = Vec::new();
    let wrapper = (opts.up == UpAxis::Z || opts.scale != 1.0).then(|| {
        let rot = match opts.up {
            UpAxis::Z => [
                -std::f32::consts::FRAC_1_SQRT_2,
                0.0,
                0.0,
                std::f32::consts::FRAC_1_SQRT_2,
            ],
            UpAxis::Y => [0.0, 0.0, 0.0, 1.0],
        };
        let mut n = Map::new();
        n.insert("name".into(), json!(format!("{}_root_transform", a.name)));
        n.insert("children".into(), json!([root]));
        trs_into(&mut n, [0.0; 3], rot, [opts.scale; 3]);
        Value::Object(n)
    });
    let mut skinned_node = None;
    let mut skins = Vec::new();
    // The skin is written even when only rigid splats use the joints, so DCC importers
    // (Blender) still build an armature from it.
    let ibm = b.mat4(&a.inverse_binds);
    skins.push(json!({"joints": (0..nj).collect::<Vec<_>>(), "inverseBindMatrices": ibm, "skeleton": root}));
    if !skinned_prims.is_empty() {
        let mut mesh = Map::new();
        mesh.insert("name".into(), json!(format!("{}_mesh", a.name)));
        mesh.insert("primitives".into(), json!(skinned_prims));
        if let Some(e) = mesh_extras {
            mesh.insert("extras".into(), e);
            mesh.insert("weights".into(), json!(vec![0.0; morph_count]));
        }
        meshes.push(Value::Object(mesh));
        skinned_node = Some(nodes.len());
        nodes.push(json!({"name": a.name.clone(), "mesh": meshes.len() - 1, "skin": 0}));
    }
    match wrapper {
        Some(w) => {
            scene_nodes.push(nodes.len());
            nodes.push(w);
        }
        None => scene_nodes.push(root),
    }
    scene_nodes.extend(skinned_node);

    let animations = animations(&mut b, &a, skinned_node, morph_count);

    let mut root_json = Map::new();
    root_json.insert(
        "asset".into(),
        json!({"version": "2.0", "generator": "riggs"}),
    );
    root_json.insert("scene".into(), json!(0));
    root_json.insert(
        "scenes".into(),
        json!([{"name": a.name.clone(), "nodes": scene_nodes}]),
    );
    root_json.insert("nodes".into(), json!(nodes));
    if !meshes.is_empty() {
        root_json.insert("meshes".into(), json!(meshes));
    }
    if !skins.is_empty() {
        root_json.insert("skins".into(), json!(skins));
    }
    if let Some((material, texture)) = materials {
        root_json.insert("materials".into(), json!([material]));
        if let Some((image, tex, sampler)) = texture {
            root_json.insert("images".into(), json!([image]));
            root_json.insert("textures".into(), json!([tex]));
            root_json.insert("samplers".into(), json!([sampler]));
        }
    }
    if !animations.is_empty() {
        root_json.insert("animations".into(), json!(animations));
    }
    if a.splats.is_some() && opts.splats != SplatLayout::None {
        root_json.insert("extensionsUsed".into(), json!(["KHR_gaussian_splatting"]));
    }
    let Builder {
        mut bin,
        views,
        accessors,
    } = b;
    pad(&mut bin, 0);
    if !accessors.is_empty() {
        root_json.insert("accessors".into(), json!(accessors));
        root_json.insert("bufferViews".into(), json!(views));
        root_json.insert("buffers".into(), json!([{"byteLength": bin.len()}]));
    }
    let mut text = serde_json::to_vec(&Value::Object(root_json)).unwrap_or_default();
    pad(&mut text, b' ');
    Ok(container(&text, &bin))
}

/// Dominant (largest-weight) joint of every element.
pub fn dominant_joints(inf: &Influences) -> Vec<u16> {
    (0..inf.len())
        .map(|i| {
            let row = i * inf.k..(i + 1) * inf.k;
            let (mut best, mut bw) = (0u16, f32::NEG_INFINITY);
            for (j, w) in inf.joints[row.clone()].iter().zip(&inf.weights[row]) {
                if *w > bw {
                    (best, bw) = (*j, *w);
                }
            }
            best
        })
        .collect()
}

/// Flips quaternions so each lies in the hemisphere of the one before it, and renormalises.
pub fn hemisphere(v: &mut [[f32; 4]]) {
    let mut prev: Option<[f32; 4]> = None;
    for q in v.iter_mut() {
        let n = q.iter().map(|c| (*c as f64).powi(2)).sum::<f64>().sqrt();
        let mut r = q.map(|c| (c as f64 / n) as f32);
        if let Some(p) = prev {
            let dot: f32 = (0..4).map(|i| p[i] * r[i]).sum();
            if dot < 0.0 {
                r = r.map(|c| -c);
            }
        }
        *q = r;
        prev = Some(r);
    }
}

fn group_by_joint(dominant: &[u16], nj: usize) -> Vec<Vec<usize>> {
    let mut g = vec![Vec::new(); nj];
    for (i, &j) in dominant.iter().enumerate() {
        if let Some(list) = g.get_mut(j as usize) {
            list.push(i);
        }
    }
    g
}

fn animations(
    b: &mut Builder,
    a: &SkinnedAsset,
    mesh_node: Option<usize>,
    morphs: usize,
) -> Vec<Value> {
    let mut out = Vec::new();
    for clip in &a.clips {
        let mut samplers = Vec::new();
        let mut channels = Vec::new();
        let mut inputs: HashMap<Vec<u32>, usize> = HashMap::new();
        let mut input = |b: &mut Builder, times: &[f32]| -> usize {
            let key: Vec<u32> = times.iter().map(|t| t.to_bits()).collect();
            *inputs.entry(key).or_insert_with(|| b.scalars(times))
        };
        for c in &clip.channels {
            let rest = &a.joints[c.joint].rest;
            let (path, output) = match &c.values {
                ChannelValues::Translation(v) => {
                    if v.iter().all(|x| same3(x, &rest.translation)) {
                        continue;
                    }
                    ("translation", b.vec3(v, None, false))
                }
                ChannelValues::Scale(v) => {
                    if v.iter().all(|x| same3(x, &rest.scale)) {
                        continue;
                    }
                    ("scale", b.vec3(v, None, false))
                }
                ChannelValues::Rotation(v) => {
                    let r = dq(rest.rotation);
                    if v.iter().all(|q| dq(*q).dot(r).abs() >= 1.0 - 1e-12) {
                        continue;
                    }
                    ("rotation", b.vec4(v))
                }
            };
            let inp = input(b, &c.times);
            samplers.push(json!({"input": inp, "output": output, "interpolation": "LINEAR"}));
            channels.push(
                json!({"sampler": samplers.len() - 1, "target": {"node": c.joint, "path": path}}),
            );
        }
        if let (Some(mw), Some(node)) = (&clip.morph_weights, mesh_node) {
            if morphs > 0 && !mw.times.is_empty() {
                let inp = input(b, &mw.times);
                let out_acc = b.plain_scalars(&mw.weights);
                samplers.push(json!({"input": inp, "output": out_acc, "interpolation": "LINEAR"}));
                channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": node, "path": "weights"}}));
            }
        }
        if !channels.is_empty() {
            out.push(json!({"name": clip.name, "samplers": samplers, "channels": channels}));
        }
    }
    out
}

fn skin_attributes(
    b: &mut Builder,
    attrs: &mut Map<String, Value>,
    inf: &Influences,
    joint_type: u32,
    format: WeightFormat,
) {
    let n = inf.len();
    for set in 0..inf.k / 4 {
        let slot = |i: usize, s: usize| i * inf.k + set * 4 + s;
        let jv = if joint_type == UNSIGNED_BYTE {
            b.view(
                |o| {
                    for i in 0..n {
                        o.extend((0..4).map(|s| inf.joints[slot(i, s)] as u8));
                    }
                },
                Some(ARRAY_BUFFER),
            )
        } else {
            b.view(
                |o| {
                    for i in 0..n {
                        for s in 0..4 {
                            o.extend(inf.joints[slot(i, s)].to_le_bytes());
                        }
                    }
                },
                Some(ARRAY_BUFFER),
            )
        };
        let ja = b.accessor(jv, joint_type, n, "VEC4", None, false);
        let wa = match format {
            WeightFormat::Float => {
                let v = b.view(
                    |o| {
                        for i in 0..n {
                            for s in 0..4 {
                                o.extend(inf.weights[slot(i, s)].to_le_bytes());
                            }
                        }
                    },
                    Some(ARRAY_BUFFER),
                );
                b.accessor(v, FLOAT, n, "VEC4", None, false)
            }
            WeightFormat::U16 => {
                let v = b.view(
                    |o| {
                        for i in 0..n {
                            for s in 0..4 {
                                o.extend(
                                    (crate::weights::to_unorm(inf.weights[slot(i, s)], format)
                                        as u16)
                                        .to_le_bytes(),
                                );
                            }
                        }
                    },
                    Some(ARRAY_BUFFER),
                );
                b.accessor(v, UNSIGNED_SHORT, n, "VEC4", None, true)
            }
            WeightFormat::U8 => {
                let v = b.view(
                    |o| {
                        for i in 0..n {
                            o.extend((0..4).map(|s| {
                                crate::weights::to_unorm(inf.weights[slot(i, s)], format) as u8
                            }));
                        }
                    },
                    Some(ARRAY_BUFFER),
                );
                b.accessor(v, UNSIGNED_BYTE, n, "VEC4", None, true)
            }
        };
        attrs.insert(format!("JOINTS_{set}"), json!(ja));
        attrs.insert(format!("WEIGHTS_{set}"), json!(wa));
    }
}

fn splat_attributes(
    b: &mut Builder,
    pos: &[[f32; 3]],
    rot: &[[f32; 4]],
    scale: &[[f32; 3]],
    opacity: &[f32],
    degree: u8,
    sh: &[[f32; 3]],
) -> Map<String, Value> {
    let mut attrs = Map::new();
    attrs.insert(
        "POSITION".into(),
        json!(b.vec3(pos, Some(ARRAY_BUFFER), true)),
    );
    attrs.insert(
        format!("{SPLAT_PREFIX}ROTATION"),
        json!(b.vec4_target(rot, Some(ARRAY_BUFFER))),
    );
    attrs.insert(
        format!("{SPLAT_PREFIX}SCALE"),
        json!(b.vec3(scale, Some(ARRAY_BUFFER), false)),
    );
    let op = b.view(
        |o| opacity.iter().for_each(|v| o.extend(v.to_le_bytes())),
        Some(ARRAY_BUFFER),
    );
    let op = b.accessor(op, FLOAT, opacity.len(), "SCALAR", None, false);
    attrs.insert(format!("{SPLAT_PREFIX}OPACITY"), json!(op));
    let c = (degree as usize + 1).pow(2);
    for l in 0..=degree as usize {
        for n in 0..=2 * l {
            let idx = l * l + n;
            let coef: Vec<[f32; 3]> = (0..pos.len()).map(|i| sh[i * c + idx]).collect();
            let acc = b.vec3(&coef, Some(ARRAY_BUFFER), false);
            attrs.insert(format!("{SPLAT_PREFIX}SH_DEGREE_{l}_COEF_{n}"), json!(acc));
        }
    }
    attrs
}

/// The material, and (image, texture, sampler) when it has a base-colour texture (embedded
/// as a PNG buffer view, sampled linearly and clamped so charts do not wrap).
fn material_json(
    b: &mut Builder,
    m: &crate::asset::Material,
    with_colors: bool,
) -> Option<(Value, Option<(Value, Value, Value)>)> {
    let mut pbr = json!({"metallicFactor": m.metallic, "roughnessFactor": m.roughness});
    // glTF multiplies the texture by COLOR_0: with vertex colours, the divided texture.
    let png = if with_colors {
        &m.base_color_over_vertex_png
    } else {
        &m.base_color_png
    };
    let texture = (!png.is_empty()).then(|| {
        let view = b.view(|o| o.extend_from_slice(png), None);
        pbr["baseColorTexture"] = json!({"index": 0, "texCoord": 0});
        (
            json!({"bufferView": view, "mimeType": "image/png", "name": format!("{}_base_color", m.name)}),
            json!({"sampler": 0, "source": 0}),
            json!({"magFilter": 9729, "minFilter": 9729, "wrapS": 33071, "wrapT": 33071}),
        )
    });
    Some((
        json!({"name": m.name, "pbrMetallicRoughness": pbr}),
        texture,
    ))
}

fn splat_primitive(attrs: Map<String, Value>) -> Value {
    json!({
        "attributes": attrs,
        "mode": 0,
        "extensions": {"KHR_gaussian_splatting": {"kernel": "ellipse", "colorSpace": "srgb_rec709_display"}}
    })
}

/// Binary buffer, buffer views and accessors under construction.
#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    /// A new buffer view, 4-byte aligned, filled by `fill`.
    fn view(&mut self, fill: impl FnOnce(&mut Vec<u8>), target: Option<u32>) -> usize {
        pad(&mut self.bin, 0);
        let offset = self.bin.len();
        fill(&mut self.bin);
        let mut v =
            json!({"buffer": 0, "byteOffset": offset, "byteLength": self.bin.len() - offset});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.views.push(v);
        self.views.len() - 1
    }

    fn accessor(
        &mut self,
        view: usize,
        component: u32,
        count: usize,
        ty: &str,
        min_max: Option<(Vec<f64>, Vec<f64>)>,
        normalized: bool,
    ) -> usize {
        let mut a =
            json!({"bufferView": view, "componentType": component, "count": count, "type": ty});
        if let Some((lo, hi)) = min_max {
            a["min"] = json!(lo);
            a["max"] = json!(hi);
        }
        if normalized {
            a["normalized"] = json!(true);
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    fn vec3(&mut self, v: &[[f32; 3]], target: Option<u32>, bounds: bool) -> usize {
        let view = self.view(
            |o| v.iter().flatten().for_each(|x| o.extend(x.to_le_bytes())),
            target,
        );
        let mm = bounds.then(|| min_max(v.iter().map(|p| p.as_slice()), 3));
        self.accessor(view, FLOAT, v.len(), "VEC3", mm, false)
    }

    fn vec2(&mut self, v: &[[f32; 2]]) -> usize {
        let view = self.view(
            |o| v.iter().flatten().for_each(|x| o.extend(x.to_le_bytes())),
            Some(ARRAY_BUFFER),
        );
        self.accessor(view, FLOAT, v.len(), "VEC2", None, false)
    }

    fn vec4(&mut self, v: &[[f32; 4]]) -> usize {
        self.vec4_target(v, None)
    }

    fn vec4_target(&mut self, v: &[[f32; 4]], target: Option<u32>) -> usize {
        let view = self.view(
            |o| v.iter().flatten().for_each(|x| o.extend(x.to_le_bytes())),
            target,
        );
        self.accessor(view, FLOAT, v.len(), "VEC4", None, false)
    }

    /// Animation input: SCALAR float with exact min/max.
    fn scalars(&mut self, v: &[f32]) -> usize {
        let view = self.view(|o| v.iter().for_each(|x| o.extend(x.to_le_bytes())), None);
        let mm = min_max(v.chunks(1), 1);
        self.accessor(view, FLOAT, v.len(), "SCALAR", Some(mm), false)
    }

    fn plain_scalars(&mut self, v: &[f32]) -> usize {
        let view = self.view(|o| v.iter().for_each(|x| o.extend(x.to_le_bytes())), None);
        self.accessor(view, FLOAT, v.len(), "SCALAR", None, false)
    }

    fn mat4(&mut self, m: &[[f32; 16]]) -> usize {
        let view = self.view(
            |o| m.iter().flatten().for_each(|x| o.extend(x.to_le_bytes())),
            None,
        );
        self.accessor(view, FLOAT, m.len(), "MAT4", None, false)
    }

    fn indices(&mut self, idx: &[u32], vertices: usize) -> usize {
        if vertices <= u16::MAX as usize {
            let view = self.view(
                |o| idx.iter().for_each(|i| o.extend((*i as u16).to_le_bytes())),
                Some(ELEMENT_ARRAY_BUFFER),
            );
            self.accessor(view, UNSIGNED_SHORT, idx.len(), "SCALAR", None, false)
        } else {
            let view = self.view(
                |o| idx.iter().for_each(|i| o.extend(i.to_le_bytes())),
                Some(ELEMENT_ARRAY_BUFFER),
            );
            self.accessor(view, UNSIGNED_INT, idx.len(), "SCALAR", None, false)
        }
    }
}

/// Per-component (min, max) as f64 copies of the f32 values, so they compare exactly.
fn min_max<'a>(rows: impl Iterator<Item = &'a [f32]>, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut lo = vec![f32::INFINITY; n];
    let mut hi = vec![f32::NEG_INFINITY; n];
    for r in rows {
        for c in 0..n {
            lo[c] = lo[c].min(r[c]);
            hi[c] = hi[c].max(r[c]);
        }
    }
    (
        lo.into_iter().map(f64::from).collect(),
        hi.into_iter().map(f64::from).collect(),
    )
}

fn trs_into(n: &mut Map<String, Value>, t: [f32; 3], r: [f32; 4], s: [f32; 3]) {
    if t != [0.0; 3] {
        n.insert("translation".into(), json!(t.map(f64::from)));
    }
    if r != [0.0, 0.0, 0.0, 1.0] {
        n.insert("rotation".into(), json!(r.map(f64::from)));
    }
    if s != [1.0; 3] {
        n.insert("scale".into(), json!(s.map(f64::from)));
    }
}

fn same3(a: &[f32; 3], b: &[f32; 3]) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() <= 1e-7 * (1.0 + b[i].abs()))
}

fn pad(v: &mut Vec<u8>, byte: u8) {
    while !v.len().is_multiple_of(4) {
        v.push(byte);
    }
}

fn container(json: &[u8], bin: &[u8]) -> Vec<u8> {
    let total = 12 + 8 + json.len() + if bin.is_empty() { 0 } else { 8 + bin.len() };
    let mut out = Vec::with_capacity(total);
    out.extend(0x4654_6C67u32.to_le_bytes());
    out.extend(2u32.to_le_bytes());
    out.extend((total as u32).to_le_bytes());
    out.extend((json.len() as u32).to_le_bytes());
    out.extend(0x4E4F_534Au32.to_le_bytes());
    out.extend(json);
    if !bin.is_empty() {
        out.extend((bin.len() as u32).to_le_bytes());
        out.extend(0x004E_4942u32.to_le_bytes());
        out.extend(bin);
    }
    out
}

fn d3(v: [f32; 3]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

fn f3(v: DVec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn dq(q: [f32; 4]) -> DQuat {
    DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::bending_cylinder;

    fn parse(glb: &[u8]) -> (Value, Vec<u8>) {
        assert_eq!(&glb[0..4], b"glTF");
        let total = u32::from_le_bytes(glb[8..12].try_into().unwrap()) as usize;
        assert_eq!(total, glb.len());
        let jl = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
        assert_eq!(jl % 4, 0);
        let json: Value = serde_json::from_slice(&glb[20..20 + jl]).unwrap();
        let bin = glb[20 + jl + 8..].to_vec();
        (json, bin)
    }

    fn floats(json: &Value, bin: &[u8], acc: usize) -> Vec<f32> {
        let a = &json["accessors"][acc];
        let v = &json["bufferViews"][a["bufferView"].as_u64().unwrap() as usize];
        let off = v["byteOffset"].as_u64().unwrap() as usize;
        let len = v["byteLength"].as_u64().unwrap() as usize;
        bin[off..off + len]
            .chunks(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    #[test]
    fn skin_structure_follows_the_validator_rules() {
        let glb = write_glb(&bending_cylinder(), &ExportOptions::default()).unwrap();
        let (j, bin) = parse(&glb);
        // gltf-json parses the document (a structural check independent of this writer).
        let typed: gltf_json::Root = serde_json::from_value(j.clone()).unwrap();
        assert_eq!(typed.skins.len(), 1);
        let skin_node = j["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|n| n.get("skin").is_some())
            .unwrap();
        assert!(skin_node.get("translation").is_none() && skin_node.get("rotation").is_none());
        assert_eq!(j["scenes"][0]["nodes"].as_array().unwrap().len(), 2);
        let ibm = floats(
            &j,
            &bin,
            j["skins"][0]["inverseBindMatrices"].as_u64().unwrap() as usize,
        );
        for m in ibm.chunks(16) {
            assert_eq!([m[3], m[7], m[11], m[15]], [0.0, 0.0, 0.0, 1.0]);
        }
        for v in j["bufferViews"].as_array().unwrap() {
            assert_eq!(v["byteOffset"].as_u64().unwrap() % 4, 0);
        }
        let prim = &j["meshes"].as_array().unwrap().last().unwrap()["primitives"][0];
        let pos = &j["accessors"][prim["attributes"]["POSITION"].as_u64().unwrap() as usize];
        assert!(pos.get("min").is_some() && pos.get("max").is_some());
        let w = floats(
            &j,
            &bin,
            prim["attributes"]["WEIGHTS_0"].as_u64().unwrap() as usize,
        );
        for row in w.chunks(4) {
            assert!((row.iter().map(|v| *v as f64).sum::<f64>() - 1.0).abs() < 8e-7);
        }
    }

    #[test]
    fn rigid_splats_sit_under_their_joints_in_local_frames() {
        let a = bending_cylinder();
        let glb = write_glb(&a, &ExportOptions::default()).unwrap();
        let (j, bin) = parse(&glb);
        let tip_children: Vec<u64> = j["nodes"][1]["children"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        let splat_node = &j["nodes"][tip_children[0] as usize];
        let mesh = &j["meshes"][splat_node["mesh"].as_u64().unwrap() as usize];
        let prim = &mesh["primitives"][0];
        assert_eq!(prim["mode"], 0);
        assert_eq!(
            prim["extensions"]["KHR_gaussian_splatting"]["kernel"],
            "ellipse"
        );
        let attrs = prim["attributes"].as_object().unwrap();
        for name in [
            "ROTATION",
            "SCALE",
            "OPACITY",
            "SH_DEGREE_0_COEF_0",
            "SH_DEGREE_1_COEF_0",
            "SH_DEGREE_1_COEF_2",
        ] {
            assert!(
                attrs.contains_key(&format!("{SPLAT_PREFIX}{name}")),
                "{name}"
            );
        }
        assert!(!attrs.contains_key(&format!("{SPLAT_PREFIX}SH_DEGREE_2_COEF_0")));
        // Splats 6..12 are dominated by joint 1 (head at y = 1): local y = world y - 1.
        let p = floats(&j, &bin, attrs["POSITION"].as_u64().unwrap() as usize);
        let world_y = a.splats.as_ref().unwrap().positions[6][1];
        assert!((p[1] - (world_y - 1.0)).abs() < 1e-6);
        assert_eq!(j["extensionsUsed"][0], "KHR_gaussian_splatting");
    }

    #[test]
    fn skinned_splats_share_the_skinned_node() {
        let opts = ExportOptions {
            splats: SplatLayout::Skinned,
            ..Default::default()
        };
        let (j, _) = parse(&write_glb(&bending_cylinder(), &opts).unwrap());
        let prims = j["meshes"][0]["primitives"].as_array().unwrap();
        assert_eq!(prims.len(), 2);
        assert!(prims[1]["attributes"].get("JOINTS_0").is_some());
        let none = ExportOptions {
            splats: SplatLayout::None,
            ..Default::default()
        };
        let (j, _) = parse(&write_glb(&bending_cylinder(), &none).unwrap());
        assert_eq!(j["meshes"][0]["primitives"].as_array().unwrap().len(), 1);
        assert!(j.get("extensionsUsed").is_none());
    }

    #[test]
    fn animation_keeps_hemisphere_and_drops_still_channels() {
        let mut a = bending_cylinder();
        if let ChannelValues::Rotation(v) = &mut a.clips[0].channels[0].values {
            v[3] = v[3].map(|c| -c);
        }
        a.clips[0].channels.push(crate::asset::Channel {
            joint: 0,
            times: vec![0.0, 1.0],
            values: ChannelValues::Rotation(vec![[0.0, 0.0, 0.0, 1.0]; 2]),
        });
        let (j, bin) = parse(&write_glb(&a, &ExportOptions::default()).unwrap());
        let anim = &j["animations"][0];
        assert_eq!(anim["channels"].as_array().unwrap().len(), 2);
        assert_eq!(anim["samplers"][0]["interpolation"], "LINEAR");
        let q = floats(
            &j,
            &bin,
            anim["samplers"][0]["output"].as_u64().unwrap() as usize,
        );
        for w in q.chunks(4).collect::<Vec<_>>().windows(2) {
            assert!((0..4).map(|i| w[0][i] * w[1][i]).sum::<f32>() > 0.0);
        }
        let input = &j["accessors"][anim["samplers"][0]["input"].as_u64().unwrap() as usize];
        assert_eq!(input["min"][0].as_f64(), Some(0.0));
        assert_eq!(input["max"][0].as_f64(), Some(1.0));
        // Both channels share one time accessor.
        assert_eq!(anim["samplers"][0]["input"], anim["samplers"][1]["input"]);
    }

    #[test]
    fn more_than_four_influences_use_a_second_set() {
        let mut a = bending_cylinder();
        let m = a.mesh.as_mut().unwrap();
        let n = m.positions.len();
        m.influences = Influences {
            k: 5,
            joints: (0..n).flat_map(|_| [0, 1, 0, 1, 0]).collect(),
            weights: (0..n).flat_map(|_| [0.2f32; 5]).collect(),
        };
        let opts = ExportOptions {
            max_influences: 8,
            splats: SplatLayout::None,
            ..Default::default()
        };
        let (j, _) = parse(&write_glb(&a, &opts).unwrap());
        // Duplicates merge to 2 joints, so one set suffices.
        assert!(j["meshes"][0]["primitives"][0]["attributes"]
            .get("JOINTS_1")
            .is_none());
        let m = a.mesh.as_mut().unwrap();
        a.joints.extend((2..6).map(|i| crate::asset::Joint {
            name: format!("j{i}"),
            parent: Some(1),
            rest: crate::asset::Trs::default(),
        }));
        m.influences.joints = (0..n).flat_map(|_| [0, 1, 2, 3, 4]).collect();
        a.inverse_binds = a.inverse_binds_from_rest();
        let (j, _) = parse(&write_glb(&a, &opts).unwrap());
        assert!(j["meshes"][0]["primitives"][0]["attributes"]
            .get("JOINTS_1")
            .is_some());
    }

    #[test]
    fn z_up_and_scale_add_a_root_transform() {
        let opts = ExportOptions {
            up: UpAxis::Z,
            scale: 0.01,
            ..Default::default()
        };
        let (j, _) = parse(&write_glb(&bending_cylinder(), &opts).unwrap());
        let top = &j["nodes"][j["scenes"][0]["nodes"][0].as_u64().unwrap() as usize];
        assert_eq!(top["children"][0], 0);
        assert!((top["scale"][0].as_f64().unwrap() - 0.01).abs() < 1e-9);
        assert!(top["rotation"][0].as_f64().unwrap() < 0.0);
    }

    #[test]
    fn morph_targets_are_named_and_animated() {
        let mut a = bending_cylinder();
        let n = a.mesh.as_ref().unwrap().positions.len();
        a.mesh.as_mut().unwrap().morph_targets = vec![vec![[0.0, 0.01, 0.0]; n]];
        a.clips[0].morph_weights = Some(crate::asset::MorphWeights {
            times: vec![0.0, 1.0],
            weights: vec![0.0, 1.0],
        });
        let (j, _) = parse(&write_glb(&a, &ExportOptions::default()).unwrap());
        let mesh = &j["meshes"].as_array().unwrap().last().unwrap();
        assert_eq!(mesh["extras"]["targetNames"][0], "target_0");
        let chans = j["animations"][0]["channels"].as_array().unwrap();
        assert!(chans.iter().any(|c| c["target"]["path"] == "weights"));
    }

    #[test]
    fn a_failed_check_writes_nothing() {
        let mut a = bending_cylinder();
        a.joints[1].parent = Some(1);
        assert!(write_glb(&a, &ExportOptions::default()).is_err());
    }
}
