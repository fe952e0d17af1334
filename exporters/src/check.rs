//! Checks run on a `SkinnedAsset` before any writer produces a byte: a file is written
//! whole and valid, or not at all.

use crate::asset::{ChannelValues, Influences, SkinnedAsset};
use glam::DMat4;

/// How far from 1 a weight sum or quaternion norm may be before the asset is refused.
pub const UNIT_TOLERANCE: f64 = 1e-3;

/// Why an asset cannot be exported. Each variant names the place of the problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CheckError {
    /// The asset has no joints at all.
    #[error("the asset has no joints")]
    NoJoints,
    /// A parent does not come before its child (a cycle, or a parent listed after its child).
    #[error("joint {joint} ('{name}'): parent {parent} does not come before it (cycle or parent after child)")]
    ParentOrder {
        /// The child joint.
        joint: usize,
        /// Its name.
        name: String,
        /// The offending parent index.
        parent: usize,
    },
    /// More than one joint has no parent; a skin needs one common root.
    #[error("joints {first} and {second} are both roots; a skin needs one common root")]
    SeveralRoots {
        /// The first root.
        first: usize,
        /// Another root.
        second: usize,
    },
    /// Two joints share a name.
    #[error("joints {first} and {second} are both named '{name}'")]
    DuplicateName {
        /// The name.
        name: String,
        /// First joint with it.
        first: usize,
        /// Second joint with it.
        second: usize,
    },
    /// Array sizes disagree.
    #[error("{place}: {problem}")]
    Size {
        /// Which arrays.
        place: String,
        /// What disagrees.
        problem: String,
    },
    /// A NaN or infinite value.
    #[error("{place}: value is NaN or infinite")]
    NonFinite {
        /// Where.
        place: String,
    },
    /// A negative skin weight.
    #[error("{what} element {element}: negative weight {weight}")]
    NegativeWeight {
        /// "mesh" or "splats".
        what: &'static str,
        /// The element.
        element: usize,
        /// The weight.
        weight: f32,
    },
    /// Weights of one element that do not sum to 1.
    #[error("{what} element {element}: weights sum to {sum}, not 1")]
    WeightSum {
        /// "mesh" or "splats".
        what: &'static str,
        /// The element.
        element: usize,
        /// Their sum.
        sum: f64,
    },
    /// An influence naming a joint that does not exist.
    #[error("{what} element {element}: joint index {joint} out of range ({joints} joints)")]
    JointIndex {
        /// "mesh" or "splats".
        what: &'static str,
        /// The element.
        element: usize,
        /// The index.
        joint: usize,
        /// Joint count.
        joints: usize,
    },
    /// A triangle corner naming a vertex that does not exist.
    #[error("mesh triangle corner {corner}: vertex {index} out of range ({vertices} vertices)")]
    VertexIndex {
        /// Position in the index list.
        corner: usize,
        /// The index.
        index: u32,
        /// Vertex count.
        vertices: usize,
    },
    /// A quaternion that is not unit length (or NaN).
    #[error("{place}: rotation is not a unit quaternion (norm {norm})")]
    Rotation {
        /// Where.
        place: String,
        /// Its norm.
        norm: f64,
    },
    /// Key times that are negative or not strictly increasing.
    #[error("{place}: {problem}")]
    Times {
        /// Where.
        place: String,
        /// What is wrong.
        problem: String,
    },
    /// A clip whose keys span no time.
    #[error("clip {clip} ('{name}') has zero length: its keys span no time")]
    ZeroLengthClip {
        /// Clip index.
        clip: usize,
        /// Clip name.
        name: String,
    },
    /// An inverse bind matrix that cannot be inverted.
    #[error("joint {joint} ('{name}'): inverse bind matrix is singular (determinant {det:e})")]
    SingularBind {
        /// The joint.
        joint: usize,
        /// Its name.
        name: String,
        /// Determinant of the linear part.
        det: f64,
    },
    /// An inverse bind matrix whose last row is not (0, 0, 0, 1).
    #[error("joint {joint} ('{name}'): inverse bind matrix is not affine (last row {row:?})")]
    NonAffineBind {
        /// The joint.
        joint: usize,
        /// Its name.
        name: String,
        /// The last row found.
        row: [f32; 4],
    },
    /// A splat value outside its legal range.
    #[error("splat {splat}: {problem}")]
    Splat {
        /// The splat.
        splat: usize,
        /// What is wrong.
        problem: String,
    },
}

/// Runs every check on `asset`; the first problem found is returned.
pub fn check(asset: &SkinnedAsset) -> Result<(), CheckError> {
    check_joints(asset)?;
    check_binds(asset)?;
    let nj = asset.joints.len();
    if let Some(m) = &asset.mesh {
        finite3(&m.positions, "mesh positions")?;
        if m.indices.len() % 3 != 0 {
            return Err(size(
                "mesh indices",
                format!("{} corners is not a multiple of 3", m.indices.len()),
            ));
        }
        if let Some((corner, &index)) = m
            .indices
            .iter()
            .enumerate()
            .find(|(_, &i)| i as usize >= m.positions.len())
        {
            return Err(CheckError::VertexIndex {
                corner,
                index,
                vertices: m.positions.len(),
            });
        }
        check_influences(&m.influences, m.positions.len(), nj, "mesh")?;
        for (t, target) in m.morph_targets.iter().enumerate() {
            if target.len() != m.positions.len() {
                return Err(size(
                    format!("morph target {t}"),
                    format!(
                        "{} displacements for {} vertices",
                        target.len(),
                        m.positions.len()
                    ),
                ));
            }
            finite3(target, &format!("morph target {t}"))?;
        }
        let n = m.positions.len();
        for (what, len) in [
            ("mesh normals", m.normals.len()),
            ("mesh uvs", m.uvs.len()),
            ("mesh colors", m.colors.len()),
        ] {
            if len != 0 && len != n {
                return Err(size(what, format!("{len} values for {n} vertices")));
            }
        }
        finite3(&m.normals, "mesh normals")?;
        finite3(&m.colors, "mesh colors")?;
        if m.uvs.iter().flatten().any(|v| !v.is_finite()) {
            return Err(CheckError::NonFinite {
                place: "mesh uvs".into(),
            });
        }
        if let Some(mat) = &m.material {
            if !mat.base_color_png.is_empty() && m.uvs.is_empty() {
                return Err(size(
                    "mesh material",
                    "a base-colour texture needs texture coordinates".to_string(),
                ));
            }
            let png = |b: &[u8]| b.is_empty() || b.starts_with(b"\x89PNG\r\n\x1a\n");
            if !png(&mat.base_color_png) || !png(&mat.base_color_over_vertex_png) {
                return Err(size(
                    "mesh material",
                    "a base-colour texture is not a PNG".to_string(),
                ));
            }
            if !mat.base_color_png.is_empty()
                && !m.colors.is_empty()
                && mat.base_color_over_vertex_png.is_empty()
            {
                return Err(size(
                    "mesh material",
                    "glTF multiplies the texture by the vertex colours: give the texture divided by them".to_string(),
                ));
            }
            for (what, v) in [("roughness", mat.roughness), ("metallic", mat.metallic)] {
                if !(0.0..=1.0).contains(&v) {
                    return Err(size(
                        "mesh material",
                        format!("{what} {v} is outside [0, 1]"),
                    ));
                }
            }
        }
    }
    if let Some(s) = &asset.splats {
        check_splats(s, nj)?;
    }
    for (ci, clip) in asset.clips.iter().enumerate() {
        let cname = || format!("clip {ci} ('{}')", clip.name);
        for (k, c) in clip.channels.iter().enumerate() {
            let place = format!("{} channel {k}", cname());
            if c.joint >= nj {
                return Err(size(place, format!("targets joint {} of {nj}", c.joint)));
            }
            if c.times.len() != c.values.len() {
                return Err(size(
                    place,
                    format!("{} times for {} values", c.times.len(), c.values.len()),
                ));
            }
            check_times(&c.times, &place)?;
            match &c.values {
                ChannelValues::Translation(v) | ChannelValues::Scale(v) => finite3(v, &place)?,
                ChannelValues::Rotation(v) => {
                    for (i, q) in v.iter().enumerate() {
                        unit_quat(q, || format!("{place} key {i}"))?;
                    }
                }
            }
        }
        if let Some(mw) = &clip.morph_weights {
            let place = format!("{} morph weights", cname());
            let targets = asset.mesh.as_ref().map_or(0, |m| m.morph_targets.len());
            if mw.weights.len() != mw.times.len() * targets {
                return Err(size(
                    place,
                    format!(
                        "{} weights for {} keys x {targets} targets",
                        mw.weights.len(),
                        mw.times.len()
                    ),
                ));
            }
            check_times(&mw.times, &place)?;
            if mw.weights.iter().any(|w| !w.is_finite()) {
                return Err(CheckError::NonFinite { place });
            }
        }
        match clip.range() {
            Some((lo, hi)) if hi > lo => {}
            _ => {
                return Err(CheckError::ZeroLengthClip {
                    clip: ci,
                    name: clip.name.clone(),
                })
            }
        }
    }
    Ok(())
}

fn check_joints(asset: &SkinnedAsset) -> Result<(), CheckError> {
    if asset.joints.is_empty() {
        return Err(CheckError::NoJoints);
    }
    let mut root: Option<usize> = None;
    let mut names = std::collections::HashMap::new();
    for (j, joint) in asset.joints.iter().enumerate() {
        match joint.parent {
            Some(p) if p >= j => {
                return Err(CheckError::ParentOrder {
                    joint: j,
                    name: joint.name.clone(),
                    parent: p,
                })
            }
            Some(_) => {}
            None => {
                if let Some(first) = root {
                    return Err(CheckError::SeveralRoots { first, second: j });
                }
                root = Some(j);
            }
        }
        if let Some(first) = names.insert(joint.name.as_str(), j) {
            return Err(CheckError::DuplicateName {
                name: joint.name.clone(),
                first,
                second: j,
            });
        }
        let place = || format!("joint {j} ('{}') rest", joint.name);
        let r = &joint.rest;
        if r.translation.iter().chain(&r.scale).any(|v| !v.is_finite()) {
            return Err(CheckError::NonFinite { place: place() });
        }
        unit_quat(&r.rotation, place)?;
    }
    Ok(())
}

fn check_binds(asset: &SkinnedAsset) -> Result<(), CheckError> {
    if asset.inverse_binds.len() != asset.joints.len() {
        return Err(size(
            "inverse binds",
            format!(
                "{} matrices for {} joints",
                asset.inverse_binds.len(),
                asset.joints.len()
            ),
        ));
    }
    for (j, ib) in asset.inverse_binds.iter().enumerate() {
        let name = || asset.joints[j].name.clone();
        if ib.iter().any(|v| !v.is_finite()) {
            return Err(CheckError::NonFinite {
                place: format!("joint {j} ('{}') inverse bind", name()),
            });
        }
        let row = [ib[3], ib[7], ib[11], ib[15]];
        if row[0].abs() > 1e-6
            || row[1].abs() > 1e-6
            || row[2].abs() > 1e-6
            || (row[3] - 1.0).abs() > 1e-6
        {
            return Err(CheckError::NonAffineBind {
                joint: j,
                name: name(),
                row,
            });
        }
        let m = DMat4::from_cols_array(&ib.map(|v| v as f64));
        let lin = glam::DMat3::from_mat4(m);
        let det = lin.determinant();
        // Relative to the column lengths so a small-but-valid scale is not called singular.
        let scale = lin.x_axis.length() * lin.y_axis.length() * lin.z_axis.length();
        if !(det.abs() > 1e-9 * scale.max(1e-300)) || scale < 1e-24 {
            return Err(CheckError::SingularBind {
                joint: j,
                name: name(),
                det,
            });
        }
    }
    Ok(())
}

fn check_splats(s: &crate::asset::Splats, nj: usize) -> Result<(), CheckError> {
    let n = s.positions.len();
    if s.sh_degree > 3 {
        return Err(size("splats", format!("SH degree {} > 3", s.sh_degree)));
    }
    let c = (s.sh_degree as usize + 1).pow(2);
    if s.rotations.len() != n
        || s.scales.len() != n
        || s.opacities.len() != n
        || s.sh.len() != n * c
    {
        return Err(size(
            "splats",
            format!(
                "{n} positions, {} rotations, {} scales, {} opacities, {} SH triples (want {})",
                s.rotations.len(),
                s.scales.len(),
                s.opacities.len(),
                s.sh.len(),
                n * c
            ),
        ));
    }
    finite3(&s.positions, "splat positions")?;
    finite3(&s.sh, "splat SH coefficients")?;
    for i in 0..n {
        unit_quat(&s.rotations[i], || format!("splat {i}"))?;
        if s.scales[i].iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(CheckError::Splat {
                splat: i,
                problem: format!("scale {:?} is not finite and >= 0", s.scales[i]),
            });
        }
        if !(0.0..=1.0).contains(&s.opacities[i]) {
            return Err(CheckError::Splat {
                splat: i,
                problem: format!("opacity {} outside [0, 1]", s.opacities[i]),
            });
        }
    }
    check_influences(&s.influences, n, nj, "splats")
}

fn check_influences(
    inf: &Influences,
    n: usize,
    joints: usize,
    what: &'static str,
) -> Result<(), CheckError> {
    if inf.k == 0 || inf.joints.len() != n * inf.k || inf.weights.len() != n * inf.k {
        return Err(size(
            format!("{what} influences"),
            format!(
                "{} joints and {} weights with k = {} for {n} elements",
                inf.joints.len(),
                inf.weights.len(),
                inf.k
            ),
        ));
    }
    for i in 0..n {
        let mut sum = 0.0f64;
        for s in 0..inf.k {
            let (j, w) = (
                inf.joints[i * inf.k + s] as usize,
                inf.weights[i * inf.k + s],
            );
            if w.is_nan() || w.is_infinite() {
                return Err(CheckError::NonFinite {
                    place: format!("{what} element {i} weight {s}"),
                });
            }
            if w < 0.0 {
                return Err(CheckError::NegativeWeight {
                    what,
                    element: i,
                    weight: w,
                });
            }
            if j >= joints {
                return Err(CheckError::JointIndex {
                    what,
                    element: i,
                    joint: j,
                    joints,
                });
            }
            sum += w as f64;
        }
        if (sum - 1.0).abs() > UNIT_TOLERANCE {
            return Err(CheckError::WeightSum {
                what,
                element: i,
                sum,
            });
        }
    }
    Ok(())
}

fn check_times(times: &[f32], place: &str) -> Result<(), CheckError> {
    if times.is_empty() {
        return Err(CheckError::Times {
            place: place.into(),
            problem: "no keys".into(),
        });
    }
    if let Some(i) = times.iter().position(|t| !t.is_finite() || *t < 0.0) {
        return Err(CheckError::Times {
            place: place.into(),
            problem: format!("key {i} has time {} (must be finite and >= 0)", times[i]),
        });
    }
    if let Some(i) = times.windows(2).position(|w| !(w[1] > w[0])) {
        return Err(CheckError::Times {
            place: place.into(),
            problem: format!(
                "key times not strictly increasing at key {}: {} then {}",
                i + 1,
                times[i],
                times[i + 1]
            ),
        });
    }
    Ok(())
}

fn unit_quat(q: &[f32; 4], place: impl FnOnce() -> String) -> Result<(), CheckError> {
    let norm = q.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
    if !norm.is_finite() || (norm - 1.0).abs() > UNIT_TOLERANCE {
        return Err(CheckError::Rotation {
            place: place(),
            norm,
        });
    }
    Ok(())
}

fn finite3(v: &[[f32; 3]], place: &str) -> Result<(), CheckError> {
    match v.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
        Some(i) => Err(CheckError::NonFinite {
            place: format!("{place} [{i}]"),
        }),
        None => Ok(()),
    }
}

fn size(place: impl Into<String>, problem: impl Into<String>) -> CheckError {
    CheckError::Size {
        place: place.into(),
        problem: problem.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::bending_cylinder;

    #[test]
    fn clean_asset_passes() {
        assert_eq!(check(&bending_cylinder()), Ok(()));
    }

    #[test]
    fn parent_after_child_is_refused() {
        let mut a = bending_cylinder();
        a.joints[1].parent = Some(1);
        assert!(matches!(
            check(&a),
            Err(CheckError::ParentOrder {
                joint: 1,
                parent: 1,
                ..
            })
        ));
        a.joints[1].parent = Some(5);
        assert!(matches!(
            check(&a),
            Err(CheckError::ParentOrder { parent: 5, .. })
        ));
    }

    #[test]
    fn two_roots_are_refused() {
        let mut a = bending_cylinder();
        a.joints[1].parent = None;
        assert!(matches!(
            check(&a),
            Err(CheckError::SeveralRoots {
                first: 0,
                second: 1
            })
        ));
    }

    #[test]
    fn nan_positions_are_refused() {
        let mut a = bending_cylinder();
        a.mesh.as_mut().unwrap().positions[3][1] = f32::NAN;
        assert!(matches!(check(&a), Err(CheckError::NonFinite { .. })));
    }

    #[test]
    fn negative_weight_is_refused() {
        let mut a = bending_cylinder();
        let inf = &mut a.mesh.as_mut().unwrap().influences;
        inf.weights[0] = -0.5;
        inf.weights[1] = 1.5;
        assert!(matches!(
            check(&a),
            Err(CheckError::NegativeWeight {
                what: "mesh",
                element: 0,
                ..
            })
        ));
    }

    #[test]
    fn nan_weight_is_refused() {
        let mut a = bending_cylinder();
        a.mesh.as_mut().unwrap().influences.weights[0] = f32::NAN;
        assert!(matches!(check(&a), Err(CheckError::NonFinite { .. })));
    }

    #[test]
    fn weights_not_summing_to_one_are_refused() {
        let mut a = bending_cylinder();
        let inf = &mut a.mesh.as_mut().unwrap().influences;
        inf.weights[0] *= 0.5;
        assert!(matches!(
            check(&a),
            Err(CheckError::WeightSum { element: 0, .. })
        ));
    }

    #[test]
    fn joint_index_out_of_range_is_refused() {
        let mut a = bending_cylinder();
        a.mesh.as_mut().unwrap().influences.joints[0] = 9;
        assert!(matches!(
            check(&a),
            Err(CheckError::JointIndex {
                joint: 9,
                joints: 2,
                ..
            })
        ));
    }

    #[test]
    fn non_unit_and_nan_rotations_are_refused() {
        let mut a = bending_cylinder();
        if let ChannelValues::Rotation(v) = &mut a.clips[0].channels[0].values {
            v[2] = [0.0, 0.0, 0.5, 0.5];
        }
        assert!(matches!(check(&a), Err(CheckError::Rotation { .. })));
        let mut b = bending_cylinder();
        b.joints[1].rest.rotation = [f32::NAN, 0.0, 0.0, 1.0];
        assert!(matches!(check(&b), Err(CheckError::Rotation { .. })));
    }

    #[test]
    fn non_increasing_times_are_refused() {
        let mut a = bending_cylinder();
        a.clips[0].channels[0].times[2] = a.clips[0].channels[0].times[1];
        assert!(matches!(check(&a), Err(CheckError::Times { .. })));
        let mut b = bending_cylinder();
        b.clips[0].channels[0].times[0] = -1.0;
        assert!(matches!(check(&b), Err(CheckError::Times { .. })));
    }

    #[test]
    fn zero_length_clip_is_refused() {
        let mut a = bending_cylinder();
        for c in &mut a.clips[0].channels {
            c.times.truncate(1);
            match &mut c.values {
                ChannelValues::Rotation(v) => v.truncate(1),
                ChannelValues::Translation(v) | ChannelValues::Scale(v) => v.truncate(1),
            }
        }
        assert!(matches!(
            check(&a),
            Err(CheckError::ZeroLengthClip { clip: 0, .. })
        ));
    }

    #[test]
    fn singular_and_non_affine_binds_are_refused() {
        let mut a = bending_cylinder();
        a.inverse_binds[1][0] = 0.0;
        a.inverse_binds[1][5] = 0.0;
        assert!(matches!(
            check(&a),
            Err(CheckError::SingularBind { joint: 1, .. })
        ));
        let mut b = bending_cylinder();
        b.inverse_binds[0][3] = 0.25;
        assert!(matches!(
            check(&b),
            Err(CheckError::NonAffineBind { joint: 0, .. })
        ));
    }

    #[test]
    fn bad_splats_are_refused() {
        let mut a = bending_cylinder();
        a.splats.as_mut().unwrap().opacities[1] = 1.5;
        assert!(matches!(check(&a), Err(CheckError::Splat { splat: 1, .. })));
        let mut b = bending_cylinder();
        b.splats.as_mut().unwrap().scales[0][2] = -1.0;
        assert!(matches!(check(&b), Err(CheckError::Splat { splat: 0, .. })));
    }

    #[test]
    fn triangle_index_out_of_range_is_refused() {
        let mut a = bending_cylinder();
        a.mesh.as_mut().unwrap().indices[4] = 100_000;
        assert!(matches!(
            check(&a),
            Err(CheckError::VertexIndex { corner: 4, .. })
        ));
    }
}
