//! Skinned, animated glTF 2.0 (.gltf with embedded or external buffers, .glb) into the
//! standard skinned asset, and sampling of one clip into a ground-truth sequence.
//!
//! Joint trees are rooted at the skin's root joint; static transforms of non-joint
//! ancestors are folded into the root joint. Vertex weights that do not sum to 1
//! (CesiumMan has 210) are renormalised, as three.js and Blender do on import.
//! STEP and CUBICSPLINE channels are resampled to LINEAR keys.

use super::IoError;
use crate::scene::{GroundTruth, Sequence, Skeleton, SparseWeights};
use base64::Engine;
use glam::{DMat4, DQuat, DVec3};
use gltf::accessor::{DataType, Dimensions};
use gltf::animation::{util::ReadOutputs, Interpolation, Property};
use gltf::Semantic;
use riggs_exporters::{
    Channel, ChannelValues, Clip, Influences, Joint, MorphWeights, ProxyMesh, SkinnedAsset, Trs,
};
use std::path::Path;

/// Largest accepted file, so a bogus path cannot exhaust memory.
const MAX_BYTES: u64 = 2 << 30;
/// Most frames one clip is sampled into.
pub const MAX_SAMPLED_FRAMES: usize = 1_000_000;
/// Most f32 values (vertices, joint positions and matrices over all frames) one sampled
/// ground truth may hold: 2 GiB, so a long clip of a big mesh is refused before allocating.
const MAX_SAMPLED_VALUES: usize = 1 << 29;
/// Sub-steps per key interval when resampling CUBICSPLINE channels.
const CUBIC_SUBSTEPS: usize = 8;

/// A skinned glTF asset as read, with notes on what the reader had to repair.
#[derive(Clone, Debug)]
pub struct GltfAsset {
    /// The asset in the standard form.
    pub asset: SkinnedAsset,
    /// Human-readable notes (renormalised weights, resampled channels, ignored parts).
    pub notes: Vec<String>,
}

/// Reads the first skin of a glTF/GLB file, every mesh it deforms (merged), and every clip.
pub fn read(path: &Path) -> Result<GltfAsset, IoError> {
    let meta = std::fs::metadata(path).map_err(|e| IoError::os(path, e))?;
    if meta.len() > MAX_BYTES {
        return Err(IoError::format(
            path,
            "file",
            format!(
                "{} bytes is larger than the {MAX_BYTES} accepted",
                meta.len()
            ),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| IoError::os(path, e))?;
    let gltf = parse_document(path, &bytes)?;
    let buffers = load_buffers(path, &gltf)?;
    Reader {
        path,
        doc: &gltf.document,
        buffers: &buffers,
        notes: Vec::new(),
    }
    .read()
}

/// Parses and validates the document. `KHR_gaussian_splatting:*` attributes are not
/// glTF semantics the validating parser knows, so they are renamed to the `_`-prefixed
/// custom form first; riggs reads skinned triangles and skips the splat primitives.
fn parse_document(path: &Path, bytes: &[u8]) -> Result<gltf::Gltf, IoError> {
    let doc_err = |e: String| IoError::format(path, "document", e);
    let (json, blob) = if bytes.starts_with(b"glTF") {
        let glb = gltf::binary::Glb::from_slice(bytes).map_err(|e| doc_err(e.to_string()))?;
        (glb.json.into_owned(), glb.bin.map(|b| b.into_owned()))
    } else {
        (bytes.to_vec(), None)
    };
    let mut value: serde_json::Value = serde_json::from_slice(&json).map_err(|e| {
        IoError::format(
            path,
            format!("document, JSON line {} column {}", e.line(), e.column()),
            e.to_string(),
        )
    })?;
    if let Some(meshes) = value.get_mut("meshes").and_then(|m| m.as_array_mut()) {
        for prim in meshes
            .iter_mut()
            .filter_map(|m| m.get_mut("primitives")?.as_array_mut())
            .flatten()
        {
            if let Some(attrs) = prim.get_mut("attributes").and_then(|a| a.as_object_mut()) {
                let splat: Vec<String> = attrs
                    .keys()
                    .filter(|k| k.starts_with("KHR_gaussian_splatting:"))
                    .cloned()
                    .collect();
                for k in splat {
                    if let Some(v) = attrs.remove(&k) {
                        attrs.insert(format!("_{k}"), v);
                    }
                }
            }
        }
    }
    super::gltf_indices::check(&value)
        .map_err(|(place, problem)| IoError::format(path, place, problem))?;
    let root: gltf::json::Root =
        serde_json::from_value(value).map_err(|e| doc_err(e.to_string()))?;
    let document = gltf::Document::from_json(root).map_err(|e| doc_err(e.to_string()))?;
    Ok(gltf::Gltf { document, blob })
}

fn load_buffers(path: &Path, gltf: &gltf::Gltf) -> Result<Vec<Vec<u8>>, IoError> {
    let mut out = Vec::new();
    for b in gltf.document.buffers() {
        let place = format!("buffers[{}]", b.index());
        let data = match b.source() {
            gltf::buffer::Source::Bin => gltf.blob.clone().ok_or_else(|| {
                IoError::format(path, &place, "refers to a GLB binary chunk that is missing")
            })?,
            gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
                let (_, b64) = uri
                    .split_once(";base64,")
                    .ok_or_else(|| IoError::format(path, &place, "data URI is not base64"))?;
                base64::engine::general_purpose::STANDARD
                    .decode(b64)
                    .map_err(|e| IoError::format(path, &place, format!("bad base64: {e}")))?
            }
            gltf::buffer::Source::Uri(uri) => {
                if uri.contains("..") || uri.starts_with('/') || uri.contains(':') {
                    return Err(IoError::format(
                        path,
                        &place,
                        format!("buffer uri {uri:?} leaves the asset's folder"),
                    ));
                }
                let p = path.parent().unwrap_or(Path::new(".")).join(uri);
                std::fs::read(&p).map_err(|e| IoError::os(p, e))?
            }
        };
        if data.len() < b.length() {
            return Err(IoError::format(
                path,
                &place,
                format!("holds {} bytes but declares {}", data.len(), b.length()),
            ));
        }
        out.push(data);
    }
    Ok(out)
}

struct Reader<'a> {
    path: &'a Path,
    doc: &'a gltf::Document,
    buffers: &'a [Vec<u8>],
    notes: Vec<String>,
}

impl<'a> Reader<'a> {
    fn err(&self, place: impl Into<String>, problem: impl Into<String>) -> IoError {
        IoError::format(self.path, place, problem)
    }

    /// Checks that an accessor's bytes lie inside its buffer before anything reads it.
    fn check_accessor(&self, a: &gltf::Accessor, place: &str) -> Result<usize, IoError> {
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
    fn check_kind(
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

    fn read(mut self) -> Result<GltfAsset, IoError> {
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
        let mut asset = SkinnedAsset {
            name: self
                .path
                .file_stem()
                .map_or_else(|| "asset".into(), |s| s.to_string_lossy().into_owned()),
            joints,
            inverse_binds,
            mesh: Some(mesh),
            splats: None,
            clips: Vec::new(),
        };
        let joint_of_node = |n: usize| skin_nodes.iter().position(|&x| x == n).map(asset_of_skin);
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
                mesh.positions.extend(pos);
                influences.extend(infl);
            }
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

fn trs_of(node: &gltf::Node) -> DMat4 {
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

/// Number of frames at `fps` from the clip's first key to its last (1 for a clip
/// without keys), computed without sampling so absurd clip lengths stay cheap to report.
pub fn frame_count(clip: &Clip, fps: f32) -> usize {
    let Some((a, b)) = clip.range() else {
        return 1;
    };
    // The float-to-int cast saturates, so a huge clip gives usize::MAX, not a wrap.
    ((b as f64 - a as f64) * fps as f64 + 1e-4).floor() as usize + 1
}

/// Frame times at `fps` from the clip's first key to its last; refuses a rate that is
/// not a positive number and more than [`MAX_SAMPLED_FRAMES`] frames.
pub fn sample_times(clip: &Clip, fps: f32) -> Result<Vec<f32>, String> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(format!("{fps} frames per second is not a positive number"));
    }
    let n = frame_count(clip, fps);
    if n > MAX_SAMPLED_FRAMES {
        return Err(format!(
            "clip {:?} at {fps} frames per second is {n} frames, more than the {MAX_SAMPLED_FRAMES} accepted",
            clip.name
        ));
    }
    let a = clip.range().map_or(0.0, |r| r.0);
    Ok((0..n).map(|i| a + i as f32 / fps).collect())
}

/// Samples one clip of a skinned asset at `times` into a ground-truth sequence: skinned
/// mesh vertices, joint world positions and skinning matrices per frame, and weights.
pub fn to_ground_truth(
    asset: &SkinnedAsset,
    clip: &Clip,
    times: &[f32],
) -> Result<GroundTruth, crate::scene::SceneError> {
    let mesh = asset
        .mesh
        .as_ref()
        .ok_or_else(|| crate::scene::SceneError::Invalid("the asset has no mesh".into()))?;
    let per_frame_values = 3 * mesh.positions.len() + 19 * asset.joints.len();
    if times.len().saturating_mul(per_frame_values) > MAX_SAMPLED_VALUES {
        return Err(crate::scene::SceneError::Invalid(format!(
            "{} frames of {} vertices and {} joints is more than the {MAX_SAMPLED_VALUES} values accepted: lower the frame rate or pick a shorter clip",
            times.len(),
            mesh.positions.len(),
            asset.joints.len()
        )));
    }
    let rest_world: Vec<DMat4> = asset
        .inverse_binds
        .iter()
        .map(|m| DMat4::from_cols_array(&m.map(f64::from)).inverse())
        .collect();
    let skeleton = Skeleton {
        names: asset.joints.iter().map(|j| j.name.clone()).collect(),
        parents: asset.joints.iter().map(|j| j.parent).collect(),
        rest: rest_world
            .iter()
            .map(|m| m.w_axis.truncate().as_vec3().to_array())
            .collect(),
    };
    let per_frame: Vec<(Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<[f32; 16]>)> = {
        use rayon::prelude::*;
        times
            .par_iter()
            .map(|&t| {
                let world = asset.world_at(clip, t);
                let skin = asset.skin_matrices(clip, t);
                (
                    asset.skinned_mesh(clip, t),
                    world
                        .iter()
                        .map(|m| m.w_axis.truncate().as_vec3().to_array())
                        .collect(),
                    skin.iter()
                        .map(|m| m.to_cols_array().map(|v| v as f32))
                        .collect(),
                )
            })
            .collect()
    };
    let faces = mesh
        .indices
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let mut frames = Vec::with_capacity(times.len());
    let mut joint_positions = Vec::new();
    let mut joint_transforms = Vec::new();
    for (p, j, m) in per_frame {
        frames.push(p);
        joint_positions.extend(j);
        joint_transforms.extend(m);
    }
    let inf = &mesh.influences;
    let weights = SparseWeights {
        k: inf.k,
        joints: inf.joints.iter().map(|&j| j as u32).collect(),
        weights: inf.weights.clone(),
    };
    Ok(GroundTruth {
        skeleton,
        joint_positions,
        joint_transforms,
        weights,
        sequence: Sequence::from_frames(times.to_vec(), frames, faces)?,
    })
}

/// Picks a clip by name or index ("0", "Walk"); the first clip when `which` is None.
pub fn pick_clip<'c>(asset: &'c SkinnedAsset, which: Option<&str>) -> Result<&'c Clip, String> {
    let names = || {
        asset
            .clips
            .iter()
            .map(|c| c.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    match which {
        None => asset
            .clips
            .first()
            .ok_or_else(|| "the asset has no animation clip".to_string()),
        Some(w) => asset
            .clips
            .iter()
            .find(|c| c.name == w)
            .or_else(|| w.parse::<usize>().ok().and_then(|i| asset.clips.get(i)))
            .ok_or_else(|| format!("no clip {w:?}; the asset has: {}", names())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn shared(name: &str) -> Option<PathBuf> {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../shared/data/gltf")
            .join(name);
        if p.exists() {
            Some(p)
        } else {
            eprintln!("skipping: {} not found (../shared is absent)", p.display());
            None
        }
    }

    #[test]
    fn shared_assets_have_their_documented_figures() {
        for (name, joints, verts, secs, frames) in [
            ("CesiumMan.glb", 19, 3273, 2.0, 49),
            ("RiggedFigure.glb", 19, 370, 1.25, 31),
            ("RiggedSimple.glb", 2, 96, 2.0417, 50),
            ("SimpleSkin.gltf", 2, 10, 5.5, 133),
        ] {
            let Some(p) = shared(name) else { return };
            let a = read(&p).unwrap();
            assert_eq!(a.asset.joints.len(), joints, "{name}");
            assert_eq!(
                a.asset.mesh.as_ref().unwrap().positions.len(),
                verts,
                "{name}"
            );
            let clip = &a.asset.clips[0];
            let (t0, t1) = clip.range().unwrap();
            assert!(((t1 - t0) - secs).abs() < 1e-3, "{name}: {t0}..{t1}");
            let times = sample_times(clip, 24.0).unwrap();
            assert_eq!(times.len(), frames, "{name}");
            assert_eq!(frame_count(clip, 24.0), frames, "{name}");
            let gt = to_ground_truth(&a.asset, clip, &times).unwrap();
            gt.skeleton.validate().unwrap();
            gt.weights.validate(joints).unwrap();
        }
    }

    #[test]
    fn cesiumman_matches_blender_skinned_vertices() {
        // Blender's evaluated mesh, Z up: glTF (x, y, z) arrives as (x, -z, y).
        let Some(p) = shared("CesiumMan.glb") else {
            return;
        };
        let npy = p
            .parent()
            .unwrap()
            .join("../video/cesiumman/gt/train_vertices.npy");
        let Ok(bytes) = std::fs::read(&npy) else {
            return;
        };
        let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        let data: Vec<f32> = bytes[10 + header_len..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let a = read(&p).unwrap();
        let clip = &a.asset.clips[0];
        let v = a.asset.mesh.as_ref().unwrap().positions.len();
        let diag = crate::scene::bbox_diagonal(&a.asset.skinned_mesh(clip, 0.0));
        let mut worst = 0f32;
        for frame in [0usize, 33, 99] {
            let t = frame as f32 / 99.0 * 2.0;
            let ours = a.asset.skinned_mesh(clip, t);
            for (i, q) in ours.iter().enumerate() {
                let b = &data[(frame * v + i) * 3..][..3];
                let d =
                    ((q[0] - b[0]).powi(2) + (-q[2] - b[1]).powi(2) + (q[1] - b[2]).powi(2)).sqrt();
                worst = worst.max(d / diag);
            }
        }
        assert!(worst < 1e-4, "worst {worst} of the diagonal");
    }

    #[test]
    fn splat_primitives_are_skipped_not_refused() {
        let Some(p) = shared("SimpleSkin.gltf") else {
            return;
        };
        let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        let prim = v["meshes"][0]["primitives"][0].clone();
        let mut splat = serde_json::json!({"mode": 0, "attributes": {"POSITION": prim["attributes"]["POSITION"]},
            "extensions": {"KHR_gaussian_splatting": {"kernel": "ellipse", "colorSpace": "srgb_rec709_display"}}});
        splat["attributes"]["KHR_gaussian_splatting:OPACITY"] =
            prim["attributes"]["POSITION"].clone();
        v["meshes"][0]["primitives"]
            .as_array_mut()
            .unwrap()
            .push(splat);
        let d = std::env::temp_dir().join(format!("riggs-gltf-splat-{}.gltf", std::process::id()));
        std::fs::write(&d, serde_json::to_vec(&v).unwrap()).unwrap();
        let a = read(&d).unwrap();
        std::fs::remove_file(&d).unwrap();
        assert_eq!(a.asset.mesh.as_ref().unwrap().positions.len(), 10);
        assert!(
            a.notes.iter().any(|n| n.contains("Points")),
            "{:?}",
            a.notes
        );
    }

    /// A one-triangle skinned glTF (two joints, one rotation clip) as JSON with its buffer
    /// inline.
    fn triangle_gltf() -> serde_json::Value {
        let mut bin: Vec<u8> = Vec::new();
        for v in [0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
            bin.extend(v.to_le_bytes()); // POSITION, 36 bytes at 0
        }
        bin.extend([0u8, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0]); // JOINTS_0, 12 bytes at 36
        for v in [1f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0] {
            bin.extend(v.to_le_bytes()); // WEIGHTS_0, 48 bytes at 48
        }
        for v in [0f32, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.7071, 0.7071] {
            bin.extend(v.to_le_bytes()); // key times (8 bytes at 96), rotations (32 at 104)
        }
        let uri = format!(
            "data:application/octet-stream;base64,{}",
            base64::engine::general_purpose::STANDARD.encode(&bin)
        );
        let view = |offset: usize, length: usize| serde_json::json!({"buffer": 0, "byteOffset": offset, "byteLength": length});
        serde_json::json!({
            "asset": {"version": "2.0"},
            "buffers": [{"byteLength": bin.len(), "uri": uri}],
            "bufferViews": [view(0, 36), view(36, 12), view(48, 48), view(96, 8), view(104, 32)],
            "accessors": [
                {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                 "min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 0.0]},
                {"bufferView": 1, "componentType": 5121, "count": 3, "type": "VEC4"},
                {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC4"},
                {"bufferView": 3, "componentType": 5126, "count": 2, "type": "SCALAR",
                 "min": [0.0], "max": [1.0]},
                {"bufferView": 4, "componentType": 5126, "count": 2, "type": "VEC4"}
            ],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2}}]}],
            "nodes": [{"mesh": 0, "skin": 0}, {"children": [2]}, {"translation": [1.0, 0.0, 0.0]}],
            "skins": [{"joints": [1, 2]}],
            "animations": [{"channels": [{"sampler": 0, "target": {"node": 2, "path": "rotation"}}],
                            "samplers": [{"input": 3, "output": 4}]}],
            "scenes": [{"nodes": [0, 1]}],
            "scene": 0
        })
    }

    #[test]
    fn out_of_range_indices_types_and_strides_are_errors_not_panics() {
        let d = std::env::temp_dir().join(format!("riggs-gltf-idx-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let write = |name: &str, v: &serde_json::Value| {
            let p = d.join(name);
            std::fs::write(&p, serde_json::to_vec(v).unwrap()).unwrap();
            p
        };
        let ok = read(&write("ok.gltf", &triangle_gltf())).unwrap();
        assert_eq!((ok.asset.joints.len(), ok.asset.clips.len()), (2, 1));
        let cases: [(&str, serde_json::Value, &str); 6] = [
            (
                "/meshes/0/primitives/0/attributes/POSITION",
                99.into(),
                "attributes.POSITION: index 99",
            ),
            (
                "/animations/0/channels/0/target/node",
                77.into(),
                "target.node: index 77",
            ),
            (
                // On the weights' 48-byte view, so that the size check passes.
                "/accessors/1",
                serde_json::json!({"bufferView": 2, "componentType": 5125, "count": 3, "type": "VEC4"}),
                "JOINTS_0: accessor 1 is Vec4 of U32",
            ),
            (
                "/accessors/4/componentType",
                5125.into(),
                "sampler.output: accessor 4 is Vec4 of U32",
            ),
            (
                "/bufferViews/0/byteStride",
                4.into(),
                "byteStride 4 is less than its 12-byte",
            ),
            (
                "/accessors/0/count",
                (1u64 << 62).into(),
                "runs past the end of its buffer",
            ),
        ];
        for (i, (pointer, bad, needle)) in cases.into_iter().enumerate() {
            let mut v = triangle_gltf();
            let (parent, key) = pointer.rsplit_once('/').unwrap();
            match v.pointer_mut(parent).unwrap() {
                serde_json::Value::Array(a) => a[key.parse::<usize>().unwrap()] = bad,
                o => o[key] = bad,
            }
            let name = format!("case{i}.gltf");
            let e = read(&write(&name, &v)).unwrap_err().to_string();
            assert!(e.contains(&name) && e.contains(needle), "{pointer}: {e}");
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn bad_files_are_clear_errors() {
        let d = std::env::temp_dir().join(format!("riggs-gltf-bad-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let cases: [(&str, &[u8], &str); 3] = [
            ("trunc.glb", b"glTF\x02\x00\x00\x00", "document"),
            (
                "noskin.gltf",
                br#"{"asset": {"version": "2.0"}}"#,
                "no skin",
            ),
            ("bad.gltf", b"{ not json", "document"),
        ];
        for (name, bytes, needle) in cases {
            let p = d.join(name);
            std::fs::write(&p, bytes).unwrap();
            let e = read(&p).unwrap_err().to_string();
            assert!(e.contains(name) && e.contains(needle), "{e}");
        }
        if let Some(src) = shared("CesiumMan.glb") {
            let bytes = std::fs::read(src).unwrap();
            let p = d.join("cut.glb");
            std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
            assert!(read(&p).unwrap_err().to_string().contains("cut.glb"));
        }
        std::fs::remove_dir_all(&d).unwrap();
    }
}
