//! The `KHR_gaussian_splatting` primitives of a skinned file, brought into the asset's bind
//! pose so they pose like the mesh: a splat primitive on the skinned node keeps its
//! JOINTS_0/WEIGHTS_0; one on a node under a joint (riggs' rigid layout, and how DCC tools
//! parent props) follows that joint with weight 1. Splats are secondary to the skinned mesh,
//! so a primitive riggs cannot use (normalised-integer attributes, no joint to follow) is
//! skipped with a note; one that is malformed (past its buffer, counts that disagree) is an
//! error like any other accessor.

use super::reader::Reader;
use crate::io::IoError;
use glam::{DMat4, DQuat, DVec3};
use gltf::accessor::{DataType, Dimensions};
use gltf::Semantic;
use riggs_exporters::{Influences, Splats};

/// The extension's attribute prefix (the parser renamed them to `_`-prefixed custom ones).
const PREFIX: &str = "KHR_gaussian_splatting:";

/// Spherical-harmonic coefficients per degree beyond the DC term.
const SH_PER_DEGREE: [usize; 3] = [3, 5, 7];

/// Where the splats of one node hang.
enum Binding {
    /// On the skinned node: the primitive's own skin attributes.
    Skinned,
    /// Under asset joint `joint`, with the joint-to-node transform mapping its positions
    /// into bind pose.
    Rigid { joint: u16, to_bind: DMat4 },
}

/// One primitive's splats, before they are merged.
struct Part {
    positions: Vec<[f32; 3]>,
    rotations: Vec<[f32; 4]>,
    scales: Vec<[f32; 3]>,
    opacities: Vec<f32>,
    degree: u8,
    /// Per splat: DC first, then every higher coefficient.
    sh: Vec<Vec<[f32; 3]>>,
    influences: Vec<Vec<(u16, f32)>>,
}

/// What `read_splats` needs of the skin already read.
pub(super) struct SkinContext<'c> {
    /// The skin's index in the document.
    pub skin: usize,
    /// Every node's parent.
    pub node_parent: &'c [Option<usize>],
    /// The asset joint of a node, for the skin's joint nodes.
    pub joint_of_node: &'c dyn Fn(usize) -> Option<usize>,
    /// The asset joint of a skin joint slot (JOINTS_n values).
    pub asset_of_skin: &'c dyn Fn(usize) -> usize,
    /// Joint slots in the skin.
    pub n_skin: usize,
    /// The asset's inverse bind matrices.
    pub inverse_binds: &'c [[f32; 16]],
}

impl Reader<'_> {
    /// Every splat primitive that follows the skin, in bind pose; None when there is none.
    pub(super) fn read_splats(&mut self, cx: &SkinContext) -> Result<Option<Splats>, IoError> {
        let nodes: Vec<gltf::Node> = self.doc.nodes().collect();
        let mut parts = Vec::new();
        for node in &nodes {
            let Some(mesh) = node.mesh() else { continue };
            for prim in mesh.primitives() {
                if !prim
                    .attributes()
                    .any(|(s, _)| matches!(&s, Semantic::Extras(n) if n.starts_with(PREFIX)))
                {
                    continue;
                }
                let place = format!("meshes[{}].primitives[{}]", mesh.index(), prim.index());
                let binding = if node.skin().map(|s| s.index()) == Some(cx.skin) {
                    Some(Binding::Skinned)
                } else {
                    self.rigid_binding(&nodes, node.index(), cx)
                };
                let Some(binding) = binding else {
                    self.notes.push(format!(
                        "{place}: splats on nodes[{}] follow no joint of the skin: skipped",
                        node.index()
                    ));
                    continue;
                };
                if let Some(part) = self.read_part(&prim, &place, &binding, cx)? {
                    parts.push(part);
                }
            }
        }
        Ok(merge(parts))
    }

    /// The nearest joint at or above `node`, and the static transform from it to the node.
    fn rigid_binding(
        &self,
        nodes: &[gltf::Node],
        node: usize,
        cx: &SkinContext,
    ) -> Option<Binding> {
        let mut chain = DMat4::IDENTITY;
        let mut at = Some(node);
        while let Some(n) = at {
            if let Some(j) = (cx.joint_of_node)(n) {
                let ib = DMat4::from_cols_array(&cx.inverse_binds[j].map(f64::from));
                return Some(Binding::Rigid {
                    joint: j as u16,
                    to_bind: ib.inverse() * chain,
                });
            }
            chain = super::reader::trs_of(&nodes[n]) * chain;
            at = cx.node_parent[n];
        }
        None
    }

    /// An F32 attribute of `dims`, or None (with a note) when it is absent or stored in
    /// another type.
    fn float_attribute<T: gltf::accessor::Item>(
        &mut self,
        prim: &gltf::Primitive,
        place: &str,
        name: &str,
        dims: Dimensions,
        n: usize,
    ) -> Result<Option<Vec<T>>, IoError> {
        let sem = if name == "POSITION" {
            Semantic::Positions
        } else {
            Semantic::Extras(format!("{PREFIX}{name}"))
        };
        let Some(acc) = prim.get(&sem) else {
            return Ok(None);
        };
        let at = format!("{place}.attributes.{}", sem.to_string());
        let count = self.check_accessor(&acc, &at)?;
        if acc.dimensions() != dims || acc.data_type() != DataType::F32 || acc.normalized() {
            self.notes.push(format!(
                "{at}: {:?} of {:?} is not read (riggs reads float {dims:?} splat attributes): the primitive is skipped",
                acc.dimensions(),
                acc.data_type()
            ));
            return Ok(None);
        }
        if n != usize::MAX && count != n {
            return Err(self.err(at, format!("{count} values for {n} splats")));
        }
        let buffers = self.buffers;
        let values: Vec<T> =
            gltf::accessor::Iter::new(acc, |b| buffers.get(b.index()).map(|v| v.as_slice()))
                .ok_or_else(|| self.err(&at, "unreadable (sparse or without a buffer view)"))?
                .collect();
        Ok(Some(values))
    }

    fn read_part(
        &mut self,
        prim: &gltf::Primitive,
        place: &str,
        binding: &Binding,
        cx: &SkinContext,
    ) -> Result<Option<Part>, IoError> {
        let Some(pos) = self.float_attribute::<[f32; 3]>(
            prim,
            place,
            "POSITION",
            Dimensions::Vec3,
            usize::MAX,
        )?
        else {
            return Ok(None);
        };
        let n = pos.len();
        let rot = self.float_attribute::<[f32; 4]>(prim, place, "ROTATION", Dimensions::Vec4, n)?;
        let scl = self.float_attribute::<[f32; 3]>(prim, place, "SCALE", Dimensions::Vec3, n)?;
        let op = self.float_attribute::<f32>(prim, place, "OPACITY", Dimensions::Scalar, n)?;
        let dc = self.float_attribute::<[f32; 3]>(
            prim,
            place,
            "SH_DEGREE_0_COEF_0",
            Dimensions::Vec3,
            n,
        )?;
        let (Some(rot), Some(scl), Some(op), Some(dc)) = (rot, scl, op, dc) else {
            self.notes.push(format!(
                "{place}: splats without float ROTATION, SCALE, OPACITY and SH_DEGREE_0_COEF_0: skipped"
            ));
            return Ok(None);
        };
        let mut sh: Vec<Vec<[f32; 3]>> = dc.into_iter().map(|c| vec![c]).collect();
        let mut degree = 0u8;
        'degrees: for (d, &count) in SH_PER_DEGREE.iter().enumerate() {
            let mut coefs = Vec::with_capacity(count);
            for c in 0..count {
                let name = format!("SH_DEGREE_{}_COEF_{c}", d + 1);
                match self.float_attribute::<[f32; 3]>(prim, place, &name, Dimensions::Vec3, n)? {
                    Some(v) => coefs.push(v),
                    None => break 'degrees,
                }
            }
            for coef in coefs {
                for (s, v) in sh.iter_mut().zip(coef) {
                    s.push(v);
                }
            }
            degree = d as u8 + 1;
        }
        let bad = |v: &[f32]| v.iter().any(|x| !x.is_finite());
        for (what, broken) in [
            ("POSITION", pos.iter().any(|p| bad(p))),
            ("ROTATION", rot.iter().any(|q| bad(q))),
            (
                "SCALE",
                scl.iter().any(|s| bad(s) || s.iter().any(|&x| x < 0.0)),
            ),
            ("OPACITY", op.iter().any(|&o| !(0.0..=1.0).contains(&o))),
        ] {
            if broken {
                return Err(self.err(
                    format!("{place}.attributes.{what}"),
                    "holds values that are not finite or out of range",
                ));
            }
        }
        // A zero quaternion has no orientation: read it as none.
        let rot = rot
            .into_iter()
            .map(|q| {
                let q = DQuat::from_array(q.map(f64::from));
                if q.length_squared() > 1e-24 {
                    q.normalize().as_quat().to_array()
                } else {
                    [0.0, 0.0, 0.0, 1.0]
                }
            })
            .collect();
        let mut part = Part {
            positions: pos,
            rotations: rot,
            scales: scl,
            opacities: op,
            degree,
            sh,
            influences: Vec::new(),
        };
        match binding {
            Binding::Skinned => part.influences = self.skin_attributes(prim, place, n, cx)?,
            Binding::Rigid { joint, to_bind } => {
                let (scale, turn, _) = to_bind.to_scale_rotation_translation();
                for i in 0..n {
                    let p = to_bind.transform_point3(DVec3::from(part.positions[i].map(f64::from)));
                    part.positions[i] = p.as_vec3().to_array();
                    let q = DQuat::from_array(part.rotations[i].map(f64::from));
                    let q = (turn * q).normalize();

                    part.rotations[i] = q.as_quat().to_array();
                    let s = part.scales[i];
                    part.scales[i] = [
                        (s[0] as f64 * scale.x) as f32,
                        (s[1] as f64 * scale.y) as f32,
                        (s[2] as f64 * scale.z) as f32,
                    ];
                }
                part.influences = vec![vec![(*joint, 1.0)]; n];
            }
        }
        Ok(Some(part))
    }

    /// JOINTS_n/WEIGHTS_n of a skinned splat primitive, renormalised per splat.
    fn skin_attributes(
        &mut self,
        prim: &gltf::Primitive,
        place: &str,
        n: usize,
        cx: &SkinContext,
    ) -> Result<Vec<Vec<(u16, f32)>>, IoError> {
        let mut out = vec![Vec::new(); n];
        let mut set = 0;
        while let (Some(ja), Some(wa)) = (
            prim.get(&Semantic::Joints(set)),
            prim.get(&Semantic::Weights(set)),
        ) {
            let (jp, wp) = (
                format!("{place}.attributes.JOINTS_{set}"),
                format!("{place}.attributes.WEIGHTS_{set}"),
            );
            for (acc, at) in [(&ja, &jp), (&wa, &wp)] {
                if self.check_accessor(acc, at)? != n {
                    return Err(self.err(at, format!("{} values for {n} splats", acc.count())));
                }
            }
            self.check_kind(&ja, &jp, Dimensions::Vec4, &[DataType::U8, DataType::U16])?;
            self.check_kind(
                &wa,
                &wp,
                Dimensions::Vec4,
                &[DataType::F32, DataType::U8, DataType::U16],
            )?;
            let r = prim.reader(|b| self.buffers.get(b.index()).map(|v| v.as_slice()));
            let (Some(js), Some(ws)) = (r.read_joints(set), r.read_weights(set)) else {
                return Err(self.err(&jp, "unreadable"));
            };
            for (i, (j, w)) in js.into_u16().zip(ws.into_f32()).enumerate().take(n) {
                for s in 0..4 {
                    if w[s] == 0.0 {
                        continue;
                    }
                    if !(w[s] > 0.0 && w[s].is_finite()) || j[s] as usize >= cx.n_skin {
                        return Err(self.err(
                            &jp,
                            format!("splat {i}: joint {} with weight {}", j[s], w[s]),
                        ));
                    }
                    out[i].push(((cx.asset_of_skin)(j[s] as usize) as u16, w[s]));
                }
            }
            set += 1;
        }
        if set == 0 {
            return Err(self.err(place, "skinned splats without JOINTS_0/WEIGHTS_0"));
        }
        for inf in &mut out {
            let sum: f32 = inf.iter().map(|x| x.1).sum();
            if sum <= 0.0 {
                inf.push(((cx.asset_of_skin)(0) as u16, 1.0));
            } else {
                inf.iter_mut().for_each(|x| x.1 /= sum);
            }
        }
        Ok(out)
    }
}

/// One splat set from the parts, at the lowest SH degree any of them has.
fn merge(parts: Vec<Part>) -> Option<Splats> {
    let degree = parts.iter().map(|p| p.degree).min()?;
    let coeffs = (degree as usize + 1).pow(2);
    let k = parts
        .iter()
        .flat_map(|p| p.influences.iter().map(Vec::len))
        .max()
        .unwrap_or(1)
        .max(1);
    let mut s = Splats {
        positions: Vec::new(),
        rotations: Vec::new(),
        scales: Vec::new(),
        opacities: Vec::new(),
        sh_degree: degree,
        sh: Vec::new(),
        influences: Influences {
            k,
            joints: Vec::new(),
            weights: Vec::new(),
        },
    };
    for p in parts {
        s.positions.extend(p.positions);
        s.rotations.extend(p.rotations);
        s.scales.extend(p.scales);
        s.opacities.extend(p.opacities);
        s.sh.extend(p.sh.into_iter().flat_map(|c| c.into_iter().take(coeffs)));
        for inf in p.influences {
            for slot in 0..k {
                let (j, w) = inf.get(slot).copied().unwrap_or((0, 0.0));
                s.influences.joints.push(j);
                s.influences.weights.push(w);
            }
        }
    }
    Some(s)
}
