//! A fitted RigGS `Rig` as a standard skinned asset (skin joints, inverse binds, proxy
//! mesh, splats, one clip) ready for the GLB and USD writers.
//!
//! RigGS rotates bones (p -> j) about their parent joint p, so each bone becomes one skin
//! joint whose head sits at J_p (the root bone's at the root joint). With
//! `G_j = G_p T(J_p) R_j T(-J_p)` the node world matrix `W_j = G_j T(J_p)` satisfies
//! `W_j = W_p T(J_p - J_pp) R_j`, so the local rest translation is `J_p - J_pp`, the
//! rotation is R_j per frame and `IBM_j = T(-J_p)`. The root translation tau goes on the
//! root node (or on a common root added when the rig has several roots). Leaf bones get
//! an end joint at their tip (zero weight) so DCC tools can draw them.

pub mod atlas;
pub mod carve;
pub mod detail;
pub mod export;
pub mod preview;
pub mod proxy;
pub mod report;
pub mod texture;

use crate::rig::Rig;
use crate::scene::{Gaussians, Scales};
pub use proxy::{Proxy, ProxyError, ProxyOptions};
use riggs_exporters::{
    Channel, ChannelValues, Clip, Influences, Joint, ProxyMesh, SkinnedAsset, Splats, Trs,
};

/// Why a rig cannot become an asset.
#[derive(Debug, thiserror::Error)]
pub enum AssetError {
    /// The rig breaks its own invariants.
    #[error("rig is invalid: {0}")]
    Invalid(String),
    /// More skin joints than 16-bit joint indices can address.
    #[error("rig has {0} joints; at most 65535 skin joints (bones + end joints) fit")]
    TooManyJoints(usize),
    /// No faces and no Gaussians: nothing to bind to the skin.
    #[error("rig has neither faces nor Gaussians: nothing to skin")]
    NothingToSkin,
    /// The proxy mesh of a Gaussian rig could not be built.
    #[error("proxy mesh: {0}")]
    Proxy(#[from] ProxyError),
}

/// Converts `rig` into a skinned asset named `name` with one clip at the rig's frame times
/// (a Gaussian-only rig gets a proxy mesh with the default budget).
pub fn from_rig(rig: &Rig, name: &str) -> Result<SkinnedAsset, AssetError> {
    from_rig_with(rig, name, &ProxyOptions::default())
}

/// As [`from_rig`], with the proxy-mesh settings for Gaussian-only rigs.
pub fn from_rig_with(
    rig: &Rig,
    name: &str,
    proxy: &ProxyOptions,
) -> Result<SkinnedAsset, AssetError> {
    let sk = &rig.skeleton;
    sk.validate()
        .map_err(|e| AssetError::Invalid(e.to_string()))?;
    rig.animation
        .validate()
        .map_err(|e| AssetError::Invalid(e.to_string()))?;
    let nj = sk.len();
    if nj == 0 {
        return Err(AssetError::Invalid("no joints".into()));
    }
    if rig.animation.joints != nj {
        return Err(AssetError::Invalid(format!(
            "animation has {} joints, skeleton {nj}",
            rig.animation.joints
        )));
    }
    rig.weights
        .validate(nj)
        .map_err(|e| AssetError::Invalid(e.to_string()))?;
    if rig.weights.len() != rig.rest_points.len() {
        return Err(AssetError::Invalid(format!(
            "{} weight rows for {} rest points",
            rig.weights.len(),
            rig.rest_points.len()
        )));
    }
    let roots: Vec<usize> = (0..nj).filter(|&j| sk.parents[j].is_none()).collect();
    let common = roots.len() > 1;
    let off = usize::from(common);
    let children = sk.children();
    let leaves: Vec<usize> = (0..nj).filter(|&j| children[j].is_empty()).collect();
    let total = off + nj + leaves.len();
    if total > u16::MAX as usize {
        return Err(AssetError::TooManyJoints(total));
    }
    let jp = |j: usize| sk.rest[j].map(|v| v as f64);
    // Head of bone j: its parent joint, or itself for a root bone.
    let head = |j: usize| sk.parents[j].map_or(jp(j), jp);
    let sub = |a: [f64; 3], b: [f64; 3]| {
        [
            (a[0] - b[0]) as f32,
            (a[1] - b[1]) as f32,
            (a[2] - b[2]) as f32,
        ]
    };
    let mut names = UniqueNames::default();
    let mut joints = Vec::with_capacity(total);
    let mut heads: Vec<[f64; 3]> = Vec::with_capacity(total);
    if common {
        joints.push(Joint {
            name: names.take("root"),
            parent: None,
            rest: Trs::default(),
        });
        heads.push([0.0; 3]);
    }
    for j in 0..nj {
        let (parent, t) = match sk.parents[j] {
            Some(p) => (Some(p + off), sub(head(j), head(p))),
            None => (common.then_some(0), sub(head(j), [0.0; 3])),
        };
        joints.push(Joint {
            name: names.take(&sk.names[j]),
            parent,
            rest: Trs {
                translation: t,
                ..Trs::default()
            },
        });
        heads.push(head(j));
    }
    for &j in &leaves {
        joints.push(Joint {
            name: names.take(&format!("{}_end", sk.names[j])),
            parent: Some(j + off),
            rest: Trs {
                translation: sub(jp(j), head(j)),
                ..Trs::default()
            },
        });
        heads.push(jp(j));
    }
    let inverse_binds = heads
        .iter()
        .map(|h| {
            let mut m = [0.0f32; 16];
            (m[0], m[5], m[10], m[15]) = (1.0, 1.0, 1.0, 1.0);
            (m[12], m[13], m[14]) = (-h[0] as f32, -h[1] as f32, -h[2] as f32);
            m
        })
        .collect();

    let anim = &rig.animation;
    let times = anim.times.clone();
    let mut channels = Vec::with_capacity(nj + 1);
    for j in 0..nj {
        let rot: Vec<[f32; 4]> = (0..anim.frames()).map(|t| anim.frame(t)[j]).collect();
        channels.push(Channel {
            joint: j + off,
            times: times.clone(),
            values: ChannelValues::Rotation(rot),
        });
    }
    // A sliding joint's slide is in its parent's frame, after its rotation: on top of its
    // rest offset (its node sits at its bone's head); other joints get no translation keys.
    let sliding = anim.sliding();
    for j in (0..nj).filter(|&j| sliding[j] && sk.parents[j].is_some()) {
        let base = joints[j + off].rest.translation;
        let tr: Vec<[f32; 3]> = (0..anim.frames())
            .map(|t| {
                let s = anim.slide(t, j);
                [base[0] + s[0], base[1] + s[1], base[2] + s[2]]
            })
            .collect();
        channels.push(Channel {
            joint: j + off,
            times: times.clone(),
            values: ChannelValues::Translation(tr),
        });
    }
    // tau is added after everything: on the common root, or on the single root's translation.
    let (tau_joint, base) = if common {
        (0, [0.0f32; 3])
    } else {
        (roots[0], joints[roots[0]].rest.translation)
    };
    let tau: Vec<[f32; 3]> = anim
        .root_translation
        .iter()
        .map(|t| [base[0] + t[0], base[1] + t[1], base[2] + t[2]])
        .collect();
    channels.push(Channel {
        joint: tau_joint,
        times,
        values: ChannelValues::Translation(tau),
    });

    let influences = Influences {
        k: rig.weights.k,
        joints: rig
            .weights
            .joints
            .iter()
            .map(|&j| (j as usize + off) as u16)
            .collect(),
        weights: rig.weights.weights.clone(),
    };
    let mut mesh = (!rig.faces.is_empty()).then(|| ProxyMesh {
        positions: rig.rest_points.clone(),
        indices: rig.faces.iter().flatten().copied().collect(),
        influences: influences.clone(),
        ..ProxyMesh::default()
    });
    if let (None, Some(sf)) = (&mesh, &rig.surface) {
        mesh = Some(surface_mesh(sf, off, name));
    }
    let splats = match &rig.gaussians {
        Some(g) => {
            g.validate()
                .map_err(|e| AssetError::Invalid(e.to_string()))?;
            if g.len() != rig.rest_points.len() {
                return Err(AssetError::Invalid(format!(
                    "{} Gaussians for {} weight rows",
                    g.len(),
                    rig.rest_points.len()
                )));
            }
            Some(Splats {
                positions: g.positions.clone(),
                rotations: g
                    .rotations
                    .iter()
                    .map(|q| {
                        let n = q
                            .iter()
                            .map(|v| (*v as f64).powi(2))
                            .sum::<f64>()
                            .sqrt()
                            .max(1e-30);
                        [
                            (q[1] as f64 / n) as f32,
                            (q[2] as f64 / n) as f32,
                            (q[3] as f64 / n) as f32,
                            (q[0] as f64 / n) as f32,
                        ]
                    })
                    .collect(),
                scales: (0..g.len()).map(|i| g.linear_scale(i)).collect(),
                opacities: (0..g.len()).map(|i| g.opacity(i)).collect(),
                sh_degree: g.sh_degree,
                sh: g.sh.clone(),
                influences: influences.clone(),
            })
        }
        None => None,
    };
    if let (None, Some(g)) = (&mesh, &rig.gaussians) {
        let p = proxy::build(g, &rig.weights, proxy)?;
        mesh = Some(ProxyMesh {
            positions: p.positions,
            indices: p.faces.iter().flatten().copied().collect(),
            influences: Influences {
                k: p.weights.k,
                joints: p
                    .weights
                    .joints
                    .iter()
                    .map(|&j| (j as usize + off) as u16)
                    .collect(),
                weights: p.weights.weights,
            },
            ..ProxyMesh::default()
        });
    }
    if mesh.is_none() && splats.is_none() {
        return Err(AssetError::NothingToSkin);
    }
    Ok(SkinnedAsset {
        name: name.to_string(),
        joints,
        inverse_binds,
        mesh,
        splats,
        clips: vec![Clip {
            name: "motion".into(),
            channels,
            morph_weights: None,
        }],
    })
}

/// A rig's textured surface as the asset's mesh: weights onto skin joints (offset by `off`),
/// the vertex colours, the texture as a PBR material with roughness 1.
fn surface_mesh(sf: &crate::rig::Surface, off: usize, name: &str) -> ProxyMesh {
    ProxyMesh {
        positions: sf.positions.clone(),
        indices: sf.faces.iter().flatten().copied().collect(),
        influences: Influences {
            k: sf.weights.k,
            joints: sf
                .weights
                .joints
                .iter()
                .map(|&j| (j as usize + off) as u16)
                .collect(),
            weights: sf.weights.weights.clone(),
        },
        morph_targets: Vec::new(),
        normals: texture::vertex_normals(&sf.positions, &sf.faces),
        uvs: sf.uvs.clone(),
        colors: sf.colors.clone(),
        material: Some(riggs_exporters::Material {
            name: format!("{name}_material"),
            base_color_png: sf.texture_png.clone(),
            base_color_over_vertex_png: sf.texture_over_colors_png.clone(),
            texture_size: 0,
            roughness: 1.0,
            metallic: 0.0,
        }),
    }
}

/// The splats of an asset as Gaussians riggs renders: the inverse of the conversion in
/// `from_rig_with` (log scales, opacity logits, (w, x, y, z) rotations), isotropic when
/// every splat is.
pub fn gaussians_of(s: &Splats) -> Gaussians {
    let iso = s.scales.iter().all(|v| v[0] == v[1] && v[1] == v[2]);
    let ln = |v: f32| v.max(1e-30).ln();
    Gaussians {
        positions: s.positions.clone(),
        scales: if iso {
            Scales::Isotropic(s.scales.iter().map(|v| ln(v[0])).collect())
        } else {
            Scales::Anisotropic(s.scales.iter().map(|v| v.map(ln)).collect())
        },
        rotations: s
            .rotations
            .iter()
            .map(|q| [q[3], q[0], q[1], q[2]])
            .collect(),
        opacity_logits: s
            .opacities
            .iter()
            .map(|&o| {
                let o = o.clamp(1e-6, 1.0 - 1e-6) as f64;
                (o / (1.0 - o)).ln() as f32
            })
            .collect(),
        sh_degree: s.sh_degree,
        sh: s.sh.clone(),
    }
}

/// Hands out names, suffixing repeats so joint names stay unique.
#[derive(Default)]
struct UniqueNames(std::collections::HashSet<String>);

impl UniqueNames {
    fn take(&mut self, want: &str) -> String {
        let mut n = want.to_string();
        let mut i = 1;
        while !self.0.insert(n.clone()) {
            n = format!("{want}_{i}");
            i += 1;
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Animation, Gaussians, Scales, Skeleton, SparseWeights};
    use glam::{DMat4, DQuat, DVec3};

    /// A Y-shaped rig: root 0 -> 1 -> {2, 3} (siblings rotate independently), a quad strip
    /// along each bone, 5 frames of rotations and root translation.
    fn y_rig(two_roots: bool) -> Rig {
        let rest = vec![
            [0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [-0.7, 1.7, 0.0],
            [0.7, 1.7, 0.1],
        ];
        let mut parents = vec![None, Some(0), Some(1), Some(1)];
        if two_roots {
            parents[3] = None;
        }
        let skeleton = Skeleton {
            names: vec!["hip".into(), "spine".into(), "l".into(), "r".into()],
            parents,
            rest,
        };
        let mut pts = Vec::new();
        let mut dense = Vec::new();
        for i in 0..40 {
            let u = i as f32 / 39.0;
            let (x, y) = ((u - 0.5) * 1.2, 1.8 * u);
            pts.push([x, y, 0.05 * (i % 3) as f32]);
            let mut row = [0.0f32; 4];
            row[0] = (1.0 - y).max(0.0);
            row[1] = 1.0 - (y - 1.0).abs().min(1.0);
            row[if x < 0.0 { 2 } else { 3 }] = (y - 1.0).max(0.0);
            dense.extend(row);
        }
        let weights = SparseWeights::from_dense(&dense, 4, 3);
        let faces: Vec<[u32; 3]> = (0..38).map(|i| [i, i + 1, (i + 2) % 40]).collect();
        let frames = 5;
        let mut rotations = Vec::new();
        for t in 0..frames {
            for j in 0..4 {
                let a = 0.3 * (t as f64 + 1.0) * (j as f64 * 0.7 - 0.4);
                let q = DQuat::from_axis_angle(DVec3::new(0.3, 0.5, 1.0).normalize(), a);
                rotations.push([q.x as f32, q.y as f32, q.z as f32, q.w as f32]);
            }
        }
        let animation = Animation {
            times: (0..frames).map(|t| t as f32 * 0.25).collect(),
            joints: 4,
            rotations,
            root_translation: (0..frames)
                .map(|t| [0.1 * t as f32, 0.0, -0.05 * t as f32])
                .collect(),
            slides: Vec::new(),
        };
        Rig {
            skeleton,
            weights,
            animation,
            rest_points: pts,
            faces,
            gaussians: None,
            rest_frame: 0,
            surface: None,
            metres_per_unit: None,
        }
    }

    /// The rig's own LBS, straight from the RigGS formula.
    fn rig_lbs(rig: &Rig, frame: usize, points: &[[f32; 3]]) -> Vec<DVec3> {
        let sk = &rig.skeleton;
        let mut g: Vec<DMat4> = Vec::new();
        for j in 0..sk.len() {
            let q = rig.animation.frame(frame)[j];
            let r = DMat4::from_quat(DQuat::from_xyzw(
                q[0] as f64,
                q[1] as f64,
                q[2] as f64,
                q[3] as f64,
            ));
            let pivot = DVec3::from_array(
                sk.parents[j]
                    .map_or(sk.rest[j], |p| sk.rest[p])
                    .map(|v| v as f64),
            );
            let s = DVec3::from_array(rig.animation.slide(frame, j).map(|v| v as f64));
            let a = DMat4::from_translation(pivot + s) * r * DMat4::from_translation(-pivot);
            g.push(match sk.parents[j] {
                Some(p) => g[p] * a,
                None => a,
            });
        }
        let tau = DVec3::from_array(rig.animation.root_translation[frame].map(|v| v as f64));
        points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let x = DVec3::from_array(p.map(|v| v as f64));
                let mut acc = DVec3::ZERO;
                for (j, w) in rig.weights.slots(i) {
                    acc += w as f64 * g[j].transform_point3(x);
                }
                acc + tau
            })
            .collect()
    }

    fn diag(p: &[[f32; 3]]) -> f64 {
        crate::scene::bbox_diagonal(p) as f64
    }

    fn assert_reproduces(rig: &Rig) {
        let a = from_rig(rig, "y").unwrap();
        riggs_exporters::check(&a).unwrap();
        let d = diag(&rig.rest_points);
        for (f, t) in rig.animation.times.iter().enumerate() {
            let ours = a.skinned_mesh(&a.clips[0], *t);
            let want = rig_lbs(rig, f, &rig.rest_points);
            for (o, w) in ours.iter().zip(&want) {
                let e = (DVec3::from_array(o.map(|v| v as f64)) - *w).length();
                assert!(e <= 1e-5 * d, "frame {f}: error {e} vs diagonal {d}");
            }
        }
    }

    #[test]
    fn asset_reproduces_the_rig_lbs_at_every_frame() {
        assert_reproduces(&y_rig(false));
    }

    #[test]
    fn sliding_joints_get_translation_keys_and_still_match() {
        let mut rig = y_rig(false);
        let (nj, frames) = (4, rig.animation.frames());
        // Joint 2 telescopes along its bone, joint 3 sits still (zero slides everywhere).
        rig.animation.slides = (0..frames * nj)
            .map(|k| match k % nj {
                2 => [-0.1 * (k / nj) as f32, 0.1 * (k / nj) as f32, 0.0],
                _ => [0.0; 3],
            })
            .collect();
        assert_eq!(rig.animation.sliding(), vec![false, false, true, false]);
        let a = from_rig(&rig, "y").unwrap();
        let translated: Vec<usize> = a.clips[0]
            .channels
            .iter()
            .filter(|c| matches!(c.values, ChannelValues::Translation(_)))
            .map(|c| c.joint)
            .collect();
        assert_eq!(translated, vec![2, 0], "the slide, then tau on the root");
        assert_reproduces(&rig);
    }

    #[test]
    fn several_roots_get_a_common_root_and_still_match() {
        let rig = y_rig(true);
        let a = from_rig(&rig, "y").unwrap();
        assert_eq!(a.joints[0].name, "root");
        assert_eq!(a.joints.iter().filter(|j| j.parent.is_none()).count(), 1);
        assert_reproduces(&rig);
    }

    #[test]
    fn leaves_get_end_joints_at_their_tips() {
        let a = from_rig(&y_rig(false), "y").unwrap();
        // Leaves l and r: 4 bones + 2 end joints, end heads at the leaf joints.
        assert_eq!(a.joints.len(), 6);
        let w = a.rest_world();
        let tip = w[4].w_axis.truncate();
        assert!((tip - DVec3::new(-0.7, 1.7, 0.0)).length() < 1e-6);
        assert_eq!(a.joints[4].name, "l_end");
        // Bone l's head sits at its parent joint (spine, y = 1).
        assert!((w[2].w_axis.truncate() - DVec3::new(0.0, 1.0, 0.0)).length() < 1e-6);
    }

    #[test]
    fn gaussian_rig_becomes_splats_that_follow_the_rig() {
        let mut rig = y_rig(false);
        rig.faces.clear();
        let n = rig.rest_points.len();
        rig.gaussians = Some(Gaussians {
            positions: rig.rest_points.clone(),
            scales: Scales::Isotropic(vec![(0.02f32).ln(); n]),
            rotations: vec![[1.0, 0.0, 0.0, 0.0]; n],
            opacity_logits: vec![0.0; n],
            sh_degree: 0,
            sh: vec![[0.1, 0.2, 0.3]; n],
        });
        let a = from_rig(&rig, "g").unwrap();
        let s = a.splats.as_ref().unwrap();
        let m = a.mesh.as_ref().expect("a Gaussian rig gets a proxy mesh");
        assert!(!m.indices.is_empty() && m.influences.len() == m.positions.len());
        assert_eq!(s.rotations[0], [0.0, 0.0, 0.0, 1.0]);
        assert!((s.opacities[0] - 0.5).abs() < 1e-6 && (s.scales[0][0] - 0.02).abs() < 1e-6);
        let t = rig.animation.times[3];
        let got = riggs_exporters::asset::skin_points(
            &a.skin_matrices(&a.clips[0], t),
            &s.positions,
            &s.influences,
        );
        let want = rig_lbs(&rig, 3, &rig.rest_points);
        let d = diag(&rig.rest_points);
        for (o, w) in got.iter().zip(&want) {
            assert!((DVec3::from_array(o.map(|v| v as f64)) - *w).length() <= 1e-5 * d);
        }
    }

    #[test]
    fn rig_without_faces_or_gaussians_is_refused() {
        let mut rig = y_rig(false);
        rig.faces.clear();
        assert!(matches!(
            from_rig(&rig, "x"),
            Err(AssetError::NothingToSkin)
        ));
    }

    #[test]
    fn invalid_rig_is_refused() {
        let mut rig = y_rig(false);
        rig.skeleton.parents[1] = Some(2);
        assert!(matches!(from_rig(&rig, "x"), Err(AssetError::Invalid(_))));
    }
}
