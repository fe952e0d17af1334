//! The document reader: the skin's joints in parent-first order, the meshes it deforms
//! (merged) and every clip as LINEAR keys, each accessor checked before it is read.

use super::GltfAsset;
use crate::io::IoError;
use glam::{DMat4, DQuat, DVec3};
use gltf::accessor::{DataType, Dimensions};
use gltf::animation::{util::ReadOutputs, Interpolation, Property};
use gltf::Semantic;
use riggs_exporters::{
    Channel, ChannelValues, Clip, Influences, Joint, MorphWeights, ProxyMesh, SkinnedAsset, Trs,
};
use std::path::Path;

/// A non-finite appearance value read as 0: it only colours or shades, so it is not worth
/// refusing the file over.
fn finite_or_zero(x: f32) -> f32 {
    if x.is_finite() {
        x
    } else {
        0.0
    }
}

/// Sub-steps per key interval when resampling CUBICSPLINE channels.
const CUBIC_SUBSTEPS: usize = 8;

/// One document being read into an asset.
pub(super) struct Reader<'a> {
    /// The file, for error messages and the asset's name.
    pub(super) path: &'a Path,
    /// The parsed document.
    pub(super) doc: &'a gltf::Document,
    /// Its buffers' bytes.
    pub(super) buffers: &'a [Vec<u8>],
    /// Notes on what was repaired or ignored.
    pub(super) notes: Vec<String>,
}

impl<'a> Reader<'a> {
    pub(super) fn err(&self, place: impl Into<String>, problem: impl Into<String>) -> IoError {
        IoError::format(self.path, place, problem)
    }

    /// Checks that an accessor's bytes lie inside its buffer before anything reads it.
    pub(super) fn check_accessor(&self, a: &gltf::Accessor, place: &str) -> Result<usize, IoError> {
        let count = a.count();
        if count == 0 {
            return Err(self.err(place, format!("accessor {} is empty", a.index())));
        }
        if let Some(view) = a.view() {
            let elem = a.size();
            let stride = view.stride().unwrap_or(elem);
            if stride < elem {
                return Err(self.err(
                    place,
                    format!(
                        "accessor {}: byteStride {stride} is less than its {elem}-byte elements",
                        a.index()
                    ),
                ));
            }
            let need = stride
                .checked_mul(count - 1)
                .and_then(|x| x.checked_add(a.offset() + elem));
            let buf_len = self
                .buffers
                .get(view.buffer().index())
                .map_or(0, |b| b.len());
            if need.is_none_or(|need| need > view.length())
                || view.offset() + view.length() > buf_len
            {
                return Err(self.err(
                    place,
                    format!(
                        "accessor {} ({count} elements) runs past the end of its buffer",
                        a.index()
                    ),
                ));
            }
        }
        Ok(count)
    }

    /// Checks an accessor's element shape and component type against what the spec allows
    /// for its use (the `gltf` crate's readers assume them and panic otherwise).
    pub(super) fn check_kind(
        &self,
        a: &gltf::Accessor,
        place: &str,
        dims: Dimensions,
        types: &[DataType],
    ) -> Result<(), IoError> {
        if a.dimensions() != dims || !types.contains(&a.data_type()) {
            return Err(self.err(
                place,
                format!(
                    "accessor {} is {:?} of {:?}; expected {dims:?} of one of {types:?}",
                    a.index(),
                    a.dimensions(),
                    a.data_type()
                ),
            ));
        }
        Ok(())
    }

    /// The parent of every node, refusing a node with two parents or a cycle (the
    /// walks up the hierarchy below would never end).
    fn node_parents(&self) -> Result<Vec<Option<usize>>, IoError> {
        let n_nodes = self.doc.nodes().len();
        let mut parent = vec![None; n_nodes];
        for n in self.doc.nodes() {
            for c in n.children() {
                if let Some(p) = parent[c.index()].replace(n.index()) {
                    return Err(self.err(
                        format!("nodes[{}].children", n.index()),
                        format!("node {} is already a child of node {p}", c.index()),
                    ));
                }
            }
        }
        for start in 0..n_nodes {
            let (mut n, mut steps) = (start, 0);
            while let Some(p) = parent[n] {
                steps += 1;
                if steps > n_nodes {
                    return Err(
                        self.err(format!("nodes[{start}]"), "the node hierarchy has a cycle")
                    );
                }
                n = p;
            }
        }
        Ok(parent)
    }

    /// The skinned asset of the document's first skin.
    pub(super) fn read(mut self) -> Result<GltfAsset, IoError> {
        let skin = self
            .doc
            .skins()
            .next()
            .ok_or_else(|| self.err("skins", "the file has no skin"))?;
        let node_parent = self.node_parents()?;
        let skin_nodes: Vec<usize> = skin.joints().map(|j| j.index()).collect();
        let joints_place = format!("skins[{}].joints", skin.index());
        if skin_nodes.is_empty() {
            return Err(self.err(joints_place, "the skin has no joints"));
        }
        if let Some(i) = (1..skin_nodes.len()).find(|&i| skin_nodes[..i].contains(&skin_nodes[i])) {
            return Err(self.err(
                joints_place,
                format!("node {} is listed twice", skin_nodes[i]),
            ));
        }
        let is_joint = |n: usize| skin_nodes.contains(&n);
        // Order joints so that parents precede children (skins need not list them that way).
        let depth = |mut n: usize| {
            let mut d = 0;
            while let Some(p) = node_parent[n] {
                d += 1;
                n = p;
            }
            d
        };
        let mut order: Vec<usize> = (0..skin_nodes.len()).collect();
        order.sort_by_key(|&i| depth(skin_nodes[i]));
        let mut skin_to_asset = vec![0usize; skin_nodes.len()];
        for (a, &s) in order.iter().enumerate() {
            skin_to_asset[s] = a;
        }
        let nodes: Vec<gltf::Node> = self.doc.nodes().collect();
        let mut joints = Vec::with_capacity(order.len());
        let mut roots = Vec::new();
        for &s in &order {
            let node = &nodes[skin_nodes[s]];
            let (t, r, sc) = node.transform().decomposed();
            let mut rest = Trs {
                translation: t,
                rotation: r,
                scale: sc,
            };
            // Nearest joint ancestor; non-joint nodes in between are folded when static.
            let mut up = node_parent[node.index()];
            let mut between = DMat4::IDENTITY;
            while let Some(p) = up {
                if is_joint(p) {
                    break;
                }
                between = trs_of(&nodes[p]) * between;
                up = node_parent[p];
            }
            let parent =
                up.map(|p| skin_to_asset[skin_nodes.iter().position(|&x| x == p).unwrap_or(0)]);
            if between != DMat4::IDENTITY {
                rest = fold(&between, &rest).ok_or_else(|| {
                    self.err(format!("nodes[{}]", node.index()), "a non-joint ancestor with non-uniform scale or shear sits above this joint")
                })?;
            }
            if parent.is_none() {
                roots.push((joints.len(), between));
            }
            joints.push(Joint {
                name: node
                    .name()
                    .map_or_else(|| format!("joint_{}", node.index()), str::to_string),
                parent,
                rest,
            });
        }
        dedupe_names(&mut joints);
        let root_fold: Vec<(usize, DMat4)> = roots.clone();
        if roots.len() > 1 {
            // One common root: add an identity joint above the skin's several roots.
            for j in &mut joints {
                j.parent = Some(j.parent.map_or(0, |p| p + 1));
            }
            joints.insert(
                0,
                Joint {
                    name: "riggs_root".into(),
                    parent: None,
                    rest: Trs::default(),
                },
            );
            self.notes.push(format!(
                "the skin has {} root joints: added a common root joint",
                roots.len()
            ));
        }
        let shift = usize::from(roots.len() > 1);
        let asset_of_skin = |s: usize| skin_to_asset[s] + shift;

        let mut inverse_binds = vec![[0f32; 16]; joints.len()];
        if shift == 1 {
            inverse_binds[0] = DMat4::IDENTITY.to_cols_array().map(|v| v as f32);
        }
        match skin.inverse_bind_matrices() {
            Some(acc) => {
                let n = self.check_accessor(&acc, "skin.inverseBindMatrices")?;
                self.check_kind(
                    &acc,
                    "skin.inverseBindMatrices",
                    Dimensions::Mat4,
                    &[DataType::F32],
                )?;
                if n < skin_nodes.len() {
                    return Err(self.err(
                        "skin.inverseBindMatrices",
                        format!("{n} matrices for {} joints", skin_nodes.len()),
                    ));
                }
                let reader = skin.reader(|b| self.buffers.get(b.index()).map(|v| v.as_slice()));
                let ibms = reader
                    .read_inverse_bind_matrices()
                    .ok_or_else(|| self.err("skin.inverseBindMatrices", "unreadable"))?;
                for (s, m) in ibms.take(skin_nodes.len()).enumerate() {
                    let flat: Vec<f32> = m.iter().flatten().copied().collect();
                    if flat.iter().any(|v| !v.is_finite()) {
                        return Err(self.err(
                            format!("skin.inverseBindMatrices[{s}]"),
                            "contains NaN or infinite values",
                        ));
                    }
                    // The rest pose is this matrix's inverse.
                    let m =
                        DMat4::from_cols_slice(&flat.iter().map(|&v| v as f64).collect::<Vec<_>>());
                    if m.determinant() == 0.0 || !m.inverse().is_finite() {
                        return Err(self.err(
                            format!("skin.inverseBindMatrices[{s}]"),
                            "is singular (has no inverse)",
                        ));
                    }
                    inverse_binds[asset_of_skin(s)].copy_from_slice(&flat);
                }
            }
            None => {
                for (s, _) in skin_nodes.iter().enumerate() {
                    inverse_binds[asset_of_skin(s)] =
                        DMat4::IDENTITY.to_cols_array().map(|v| v as f32);
                }
            }
        }

        let mesh = self.read_meshes(skin.index(), &asset_of_skin, skin_nodes.len())?;
        let joint_of_node = |n: usize| skin_nodes.iter().position(|&x| x == n).map(asset_of_skin);
        let splats = self.read_splats(&super::splats::SkinContext {
            skin: skin.index(),
            node_parent: &node_parent,
            joint_of_node: &joint_of_node,
            asset_of_skin: &asset_of_skin,
            n_skin: skin_nodes.len(),
            inverse_binds: &inverse_binds,
        })?;
        let mut asset = SkinnedAsset {
            name: self
                .path
                .file_stem()
                .map_or_else(|| "asset".into(), |s| s.to_string_lossy().into_owned()),
            joints,
            inverse_binds,
            mesh: Some(mesh),
            splats,
            clips: Vec::new(),
        };
        for anim in self.doc.animations() {
            let clip = self.read_clip(
                &anim,
                &joint_of_node,
                &root_fold,
                shift,
                asset.mesh.as_ref().map_or(0, |m| m.morph_targets.len()),
            )?;
            asset.clips.push(clip);
        }
        Ok(GltfAsset {
            asset,
            notes: self.notes,
        })
    }

    fn read_meshes(
        &mut self,
        skin: usize,
        asset_of_skin: &dyn Fn(usize) -> usize,
        n_skin: usize,
    ) -> Result<ProxyMesh, IoError> {
        let mut mesh = ProxyMesh::default();
        let mut k = 0usize;
        let mut renormalised = 0usize;
        let mut influences: Vec<Vec<(u16, f32)>> = Vec::new();
        let mut default_targets: Option<usize> = None;
        let (mut keep_normals, mut keep_colors, mut keep_uvs) = (false, false, false);
        let mut material: Option<riggs_exporters::Material> = None;
        for node in self
            .doc
            .nodes()
            .filter(|n| n.skin().map(|s| s.index()) == Some(skin))
        {
            let Some(m) = node.mesh() else { continue };
            for prim in m.primitives() {
                let place = format!("meshes[{}].primitives[{}]", m.index(), prim.index());
                if prim.mode() != gltf::mesh::Mode::Triangles {
                    self.notes.push(format!(
                        "{place}: mode {:?} skipped (triangles only)",
                        prim.mode()
                    ));
                    continue;
                }
                for (sem, acc) in prim.attributes() {
                    let at = format!("{place}.attributes.{}", sem.to_string());
                    self.check_accessor(&acc, &at)?;
                    match sem {
                        Semantic::Positions => {
                            self.check_kind(&acc, &at, Dimensions::Vec3, &[DataType::F32])?
                        }
                        Semantic::Joints(_) => self.check_kind(
                            &acc,
                            &at,
                            Dimensions::Vec4,
                            &[DataType::U8, DataType::U16],
                        )?,
                        Semantic::Weights(_) => self.check_kind(
                            &acc,
                            &at,
                            Dimensions::Vec4,
                            &[DataType::F32, DataType::U8, DataType::U16],
                        )?,
                        _ => {}
                    }
                }
                if let Some(acc) = prim.indices() {
                    let at = format!("{place}.indices");
                    self.check_accessor(&acc, &at)?;
                    self.check_kind(
                        &acc,
                        &at,
                        Dimensions::Scalar,
                        &[DataType::U8, DataType::U16, DataType::U32],
                    )?;
                }
                for (t, target) in prim.morph_targets().enumerate() {
                    if let Some(acc) = target.positions() {
                        let at = format!("{place}.targets[{t}].POSITION");
                        self.check_accessor(&acc, &at)?;
                        self.check_kind(&acc, &at, Dimensions::Vec3, &[DataType::F32])?;
                    }
                }
                let r = prim.reader(|b| self.buffers.get(b.index()).map(|v| v.as_slice()));
                let base = mesh.positions.len() as u32;
                let pos: Vec<[f32; 3]> = r
                    .read_positions()
                    .ok_or_else(|| self.err(&place, "no POSITION"))?
                    .collect();
                if pos.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(self.err(
                        format!("{place}.attributes.POSITION"),
                        "contains NaN or infinite values",
                    ));
                }
                let n = pos.len();
                match r.read_indices() {
                    Some(ix) => {
                        for i in ix.into_u32() {
                            if i as usize >= n {
                                return Err(self.err(
                                    format!("{place}.indices"),
                                    format!("index {i} past the {n} vertices"),
                                ));
                            }
                            mesh.indices.push(base + i);
                        }
                    }
                    None => mesh.indices.extend(base..base + n as u32),
                }
                let mut infl = vec![Vec::new(); n];
                let mut set = 0;
                while let (Some(js), Some(ws)) = (r.read_joints(set), r.read_weights(set)) {
                    for (v, (j, w)) in js.into_u16().zip(ws.into_f32()).enumerate().take(n) {
                        for s in 0..4 {
                            if w[s] != 0.0 {
                                if !(w[s] > 0.0) || !w[s].is_finite() {
                                    return Err(self.err(
                                        format!("{place}.attributes.WEIGHTS_{set}"),
                                        format!("vertex {v} has weight {}", w[s]),
                                    ));
                                }
                                let js = j[s] as usize;
                                if js >= n_skin {
                                    return Err(self.err(
                                        format!("{place}.attributes.JOINTS_{set}"),
                                        format!("vertex {v} uses joint {js} of {n_skin}"),
                                    ));
                                }
                                infl[v].push((asset_of_skin(js) as u16, w[s]));
                            }
                        }
                    }
                    set += 1;
                }
                if set == 0 {
                    return Err(self.err(&place, "a skinned primitive without JOINTS_0/WEIGHTS_0"));
                }
                // Morph targets (positions only).
                let targets: Vec<Vec<[f32; 3]>> = r
                    .read_morph_targets()
                    .map(|(p, _, _)| p.map_or_else(|| vec![[0.0; 3]; n], |it| it.collect()))
                    .collect();
                if let Some(t) = targets.iter().position(|t| t.len() != n) {
                    return Err(self.err(
                        format!("{place}.targets[{t}].POSITION"),
                        format!("{} offsets for {n} vertices", targets[t].len()),
                    ));
                }
                if mesh.positions.is_empty() {
                    mesh.morph_targets = vec![Vec::new(); targets.len()];
                    default_targets = Some(targets.len());
                }
                if Some(targets.len()) != default_targets {
                    return Err(self.err(
                        &place,
                        "primitives of the skinned meshes have different morph target counts",
                    ));
                }
                for (acc, t) in mesh.morph_targets.iter_mut().zip(targets) {
                    acc.extend(t);
                }
                for inf in &mut infl {
                    // Merge duplicate joints, then renormalise.
                    inf.sort_by_key(|x| x.0);
                    inf.dedup_by(|a, b| {
                        if a.0 == b.0 {
                            b.1 += a.1;
                            true
                        } else {
                            false
                        }
                    });
                    let sum: f32 = inf.iter().map(|x| x.1).sum();
                    if sum <= 0.0 {
                        inf.push((asset_of_skin(0) as u16, 1.0));
                        renormalised += 1;
                    } else if (sum - 1.0).abs() > 1e-3 {
                        inf.iter_mut().for_each(|x| x.1 /= sum);
                        renormalised += 1;
                    }
                    k = k.max(inf.len());
                }
                // Appearance, kept only where every primitive has it (so indices still match).
                let count = |len: usize, what: &str| {
                    if len == n {
                        Ok(())
                    } else {
                        Err(self.err(&place, format!("{len} {what} for {n} vertices")))
                    }
                };
                let normals: Option<Vec<[f32; 3]>> = r.read_normals().map(|it| it.collect());
                let uvs: Option<Vec<[f32; 2]>> =
                    r.read_tex_coords(0).map(|t| t.into_f32().collect());
                let colors: Option<Vec<[f32; 3]>> =
                    r.read_colors(0).map(|c| c.into_rgb_f32().collect());
                let first = mesh.positions.is_empty();
                for (got, keep, acc, what) in [
                    (normals, &mut keep_normals, &mut mesh.normals, "normals"),
                    (colors, &mut keep_colors, &mut mesh.colors, "colours"),
                ] {
                    match got {
                        Some(v) if first || *keep => {
                            count(v.len(), what)?;
                            *keep = true;
                            acc.extend(v.into_iter().map(|c| c.map(finite_or_zero)));
                        }
                        _ => *keep = false,
                    }
                }
                match uvs {
                    Some(v) if first || keep_uvs => {
                        count(v.len(), "texture coordinates")?;
                        keep_uvs = true;
                        mesh.uvs
                            .extend(v.into_iter().map(|c| c.map(finite_or_zero)));
                    }
                    _ => keep_uvs = false,
                }
                if first {
                    material = self.material(&prim);
                }
                mesh.positions.extend(pos);
                influences.extend(infl);
            }
        }
        for (keep, v) in [
            (keep_normals, &mut mesh.normals),
            (keep_colors, &mut mesh.colors),
        ] {
            if !keep {
                v.clear();
            }
        }
        if !keep_uvs {
            mesh.uvs.clear();
        }
        if let Some(mut m) = material {
            // glTF shows the texture times COLOR_0, which is what the over-vertex slot holds.
            if mesh.uvs.is_empty() {
                m.base_color_png.clear();
            } else if !mesh.colors.is_empty() {
                m.base_color_over_vertex_png = std::mem::take(&mut m.base_color_png);
            }
            mesh.material = Some(m);
        }
        if mesh.positions.is_empty() {
            return Err(self.err("meshes", "no triangle mesh uses the skin"));
        }
        if renormalised > 0 {
            self.notes.push(format!(
                "renormalised the weights of {renormalised} vertices that did not sum to 1"
            ));
        }
        let mut inf = Influences {
            k,
            joints: vec![0; influences.len() * k],
            weights: vec![0.0; influences.len() * k],
        };
        for (v, list) in influences.iter().enumerate() {
            for (s, (j, w)) in list.iter().enumerate() {
                inf.joints[v * k + s] = *j;
                inf.weights[v * k + s] = *w;
            }
        }
        mesh.influences = inf;
        Ok(mesh)
    }

    /// `prim`'s material (None for glTF's default one), its base-colour texture in
    /// `base_color_png` when that is an embedded PNG on TEXCOORD_0.
    fn material(&mut self, prim: &gltf::Primitive) -> Option<riggs_exporters::Material> {
        let mat = prim.material();
        mat.index()?;
        let pbr = mat.pbr_metallic_roughness();
        let png = pbr
            .base_color_texture()
            .filter(|info| info.tex_coord() == 0)
            .and_then(|info| {
                // From the image's JSON, not `Image::source`, which panics on a buffer view
                // without the mimeType the spec requires (found by the gltf fuzz target).
                let index = info.texture().source().index();
                let image = self.doc.as_json().images.get(index)?;
                let view = image.buffer_view?;
                let Some(mime) = &image.mime_type else {
                    self.notes.push(format!(
                        "images[{index}]: a buffer view without the mimeType glTF requires; its texture is skipped"
                    ));
                    return None;
                };
                if mime.0 != "image/png" {
                    return None;
                }
                let view = self.doc.views().nth(view.value())?;
                let buf = self.buffers.get(view.buffer().index())?;
                buf.get(view.offset()..view.offset().checked_add(view.length())?)
                    .map(<[u8]>::to_vec)
            })
            .filter(|b| b.starts_with(b"\x89PNG\r\n\x1a\n"));
        let unit = |x: f32| {
            if x.is_finite() {
                x.clamp(0.0, 1.0)
            } else {
                1.0
            }
        };
        let png = png.unwrap_or_default();
        // The PNG header's width (IHDR, bytes 16..20, big-endian).
        let texture_size = png
            .get(16..20)
            .map_or(0, |b| u32::from_be_bytes([b[0], b[1], b[2], b[3]]));
        Some(riggs_exporters::Material {
            name: mat.name().unwrap_or("material").to_string(),
            base_color_png: png,
            texture_size,
            roughness: unit(pbr.roughness_factor()),
            metallic: unit(pbr.metallic_factor()),
            ..Default::default()
        })
    }

    /// One channel's outputs (`W` floats per value) as LINEAR keys, after checking that
    /// there is one value per key time (three for CUBICSPLINE: in-tangent, value, out-tangent).
    fn linear_keys<const W: usize>(
        &self,
        place: &str,
        times: &[f32],
        interp: Interpolation,
        flat: &[[f32; W]],
    ) -> Result<(Vec<f32>, Vec<[f32; W]>), IoError> {
        let per_key = if interp == Interpolation::CubicSpline {
            3
        } else {
            1
        };
        if flat.len() != times.len() * per_key {
            return Err(self.err(
                place,
                format!(
                    "{} values for {} key times ({interp:?} needs {per_key} per key)",
                    flat.len(),
                    times.len()
                ),
            ));
        }
        let keys: Vec<[f32; W]> = flat
            .iter()
            .skip(per_key / 2)
            .step_by(per_key)
            .copied()
            .collect();
        Ok(to_linear(times, &keys, interp, &flat.concat(), W, |s| {
            std::array::from_fn(|c| s[c])
        }))
    }

    fn read_clip(
        &mut self,
        anim: &gltf::Animation,
        joint_of_node: &dyn Fn(usize) -> Option<usize>,
        roots: &[(usize, DMat4)],
        shift: usize,
        targets: usize,
    ) -> Result<Clip, IoError> {
        let mut clip = Clip {
            name: anim
                .name()
                .map_or_else(|| format!("clip_{}", anim.index()), str::to_string),
            ..Clip::default()
        };
        for ch in anim.channels() {
            let place = format!("animations[{}].channels[{}]", anim.index(), ch.index());
            let sampler = ch.sampler();
            let (input_at, output_at) = (
                format!("{place}.sampler.input"),
                format!("{place}.sampler.output"),
            );
            let n_in = self.check_accessor(&sampler.input(), &input_at)?;
            self.check_kind(
                &sampler.input(),
                &input_at,
                Dimensions::Scalar,
                &[DataType::F32],
            )?;
            self.check_accessor(&sampler.output(), &output_at)?;
            // The spec's output types per property (normalized integers for rotations and
            // morph weights).
            let ints = [
                DataType::F32,
                DataType::I8,
                DataType::U8,
                DataType::I16,
                DataType::U16,
            ];
            let (dims, types): (Dimensions, &[DataType]) = match ch.target().property() {
                Property::Translation | Property::Scale => (Dimensions::Vec3, &[DataType::F32]),
                Property::Rotation => (Dimensions::Vec4, &ints),
                Property::MorphTargetWeights => (Dimensions::Scalar, &ints),
            };
            self.check_kind(&sampler.output(), &output_at, dims, types)?;
            let r = ch.reader(|b| self.buffers.get(b.index()).map(|v| v.as_slice()));
            let times: Vec<f32> = r
                .read_inputs()
                .ok_or_else(|| self.err(&place, "unreadable input"))?
                .collect();
            if times.iter().any(|t| !t.is_finite()) || times.windows(2).any(|w| !(w[1] > w[0])) {
                return Err(self.err(
                    format!("{place}.sampler.input"),
                    "key times must be finite and strictly increasing",
                ));
            }
            let interp = sampler.interpolation();
            let per_key = if interp == Interpolation::CubicSpline {
                3
            } else {
                1
            };
            let outputs = r
                .read_outputs()
                .ok_or_else(|| self.err(&place, "unreadable output"))?;
            let node = ch.target().node().index();
            if ch.target().property() == Property::MorphTargetWeights {
                let ReadOutputs::MorphTargetWeights(w) = outputs else {
                    continue;
                };
                let w: Vec<f32> = w.into_f32().collect();
                if targets == 0 || w.len() != n_in * targets * per_key {
                    return Err(self.err(
                        &place,
                        format!(
                            "{} morph weights for {n_in} keys and {targets} targets",
                            w.len()
                        ),
                    ));
                }
                let rows: Vec<Vec<f32>> = (0..n_in)
                    .map(|i| w[(i * per_key + per_key / 2) * targets..][..targets].to_vec())
                    .collect();
                let (times, rows) = to_linear(&times, &rows, interp, &w, targets, |v| v.to_vec());
                clip.morph_weights = Some(MorphWeights {
                    times,
                    weights: rows.concat(),
                });
                continue;
            }
            let Some(joint) = joint_of_node(node) else {
                self.notes.push(format!(
                    "{place}: targets node {node}, which is not a joint of the skin: ignored"
                ));
                continue;
            };
            let fold_m = roots
                .iter()
                .find(|(j, _)| j + shift == joint)
                .map(|(_, m)| *m)
                .filter(|m| *m != DMat4::IDENTITY);
            let out_place = format!("{place}.sampler.output");
            let values = match outputs {
                ReadOutputs::Translations(it) => {
                    let flat: Vec<[f32; 3]> = it.collect();
                    let (t, mut v) = self.linear_keys(&out_place, &times, interp, &flat)?;
                    if let Some(m) = fold_m {
                        v.iter_mut().for_each(|p| {
                            *p = m
                                .transform_point3(DVec3::from(p.map(f64::from)))
                                .as_vec3()
                                .to_array()
                        });
                    }
                    (t, ChannelValues::Translation(v))
                }
                ReadOutputs::Rotations(it) => {
                    let flat: Vec<[f32; 4]> = it.into_f32().collect();
                    let (t, mut v) = self.linear_keys(&out_place, &times, interp, &flat)?;
                    for q in v.iter_mut() {
                        let mut dq =
                            DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64);
                        if !(dq.length() > 1e-6) {
                            return Err(self.err(&out_place, "a rotation key is zero or NaN"));
                        }
                        dq = dq.normalize();
                        if let Some(m) = fold_m {
                            dq = (DQuat::from_mat4(&m).normalize() * dq).normalize();
                        }
                        *q = [dq.x as f32, dq.y as f32, dq.z as f32, dq.w as f32];
                    }
                    (t, ChannelValues::Rotation(v))
                }
                ReadOutputs::Scales(it) => {
                    let flat: Vec<[f32; 3]> = it.collect();
                    let (t, mut v) = self.linear_keys(&out_place, &times, interp, &flat)?;
                    if let Some(m) = fold_m {
                        let s = m.x_axis.truncate().length() as f32;
                        v.iter_mut()
                            .for_each(|p| p.iter_mut().for_each(|x| *x *= s));
                    }
                    (t, ChannelValues::Scale(v))
                }
                ReadOutputs::MorphTargetWeights(_) => continue,
            };
            if interp != Interpolation::Linear {
                self.notes
                    .push(format!("{place}: {interp:?} resampled to LINEAR keys"));
            }
            clip.channels.push(Channel {
                joint,
                times: values.0,
                values: values.1,
            });
        }
        Ok(clip)
    }
}

/// Converts STEP and CUBICSPLINE keys to LINEAR ones (exact for STEP up to a tiny
/// interval, sampled for CUBICSPLINE), returning times and values.
fn to_linear<T: Clone>(
    times: &[f32],
    keys: &[T],
    interp: Interpolation,
    flat: &[f32],
    width: usize,
    make: impl Fn(&[f32]) -> T,
) -> (Vec<f32>, Vec<T>) {
    match interp {
        Interpolation::Linear => (times.to_vec(), keys.to_vec()),
        Interpolation::Step => {
            let (mut t, mut v) = (Vec::new(), Vec::new());
            for i in 0..times.len() {
                if i > 0 {
                    t.push(times[i] - 1e-4 * (times[i] - times[i - 1]));
                    v.push(keys[i - 1].clone());
                }
                t.push(times[i]);
                v.push(keys[i].clone());
            }
            (t, v)
        }
        Interpolation::CubicSpline => {
            // flat holds (in-tangent, value, out-tangent) per key, `width` floats each.
            let at = |i: usize, part: usize, c: usize| flat[(i * 3 + part) * width + c];
            let (mut t, mut v) = (Vec::new(), Vec::new());
            for i in 0..times.len() {
                t.push(times[i]);
                v.push(keys[i].clone());
                if i + 1 == times.len() {
                    break;
                }
                let dt = times[i + 1] - times[i];
                for s in 1..CUBIC_SUBSTEPS {
                    let u = s as f32 / CUBIC_SUBSTEPS as f32;
                    let (u2, u3) = (u * u, u * u * u);
                    let val: Vec<f32> = (0..width)
                        .map(|c| {
                            (2.0 * u3 - 3.0 * u2 + 1.0) * at(i, 1, c)
                                + (u3 - 2.0 * u2 + u) * dt * at(i, 2, c)
                                + (-2.0 * u3 + 3.0 * u2) * at(i + 1, 1, c)
                                + (u3 - u2) * dt * at(i + 1, 0, c)
                        })
                        .collect();
                    t.push(times[i] + u * dt);
                    v.push(make(&val));
                }
            }
            (t, v)
        }
    }
}

pub(super) fn trs_of(node: &gltf::Node) -> DMat4 {
    let (t, r, s) = node.transform().decomposed();
    Trs {
        translation: t,
        rotation: r,
        scale: s,
    }
    .matrix()
}

/// `m * rest` as a TRS, when `m` is a rotation, translation and uniform scale.
fn fold(m: &DMat4, rest: &Trs) -> Option<Trs> {
    let (s, r, t) = m.to_scale_rotation_translation();
    if (s.x - s.y).abs() > 1e-6 * s.x.abs() || (s.x - s.z).abs() > 1e-6 * s.x.abs() {
        return None;
    }
    let p = t + r * (s.x * DVec3::from(rest.translation.map(f64::from)));
    let q = (r * DQuat::from_xyzw(
        rest.rotation[0] as f64,
        rest.rotation[1] as f64,
        rest.rotation[2] as f64,
        rest.rotation[3] as f64,
    ))
    .normalize();
    Some(Trs {
        translation: p.as_vec3().to_array(),
        rotation: [q.x as f32, q.y as f32, q.z as f32, q.w as f32],
        scale: rest.scale.map(|v| v * s.x as f32),
    })
}

fn dedupe_names(joints: &mut [Joint]) {
    let mut seen = std::collections::HashSet::new();
    for (i, j) in joints.iter_mut().enumerate() {
        if !seen.insert(j.name.clone()) {
            j.name = format!("{}_{i}", j.name);
            seen.insert(j.name.clone());
        }
    }
}
