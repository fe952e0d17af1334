use crate::io::{write_atomic, IoError};
use crate::scene::{Animation, Gaussians, Skeleton, SparseWeights};
use std::path::Path;

/// A fitted rig in the RigGS form. Bones are indexed by their child joint j and rotate
/// about their parent joint p: `A_j = [R_j | J_p - R_j J_p]`, `G_j = G_p A_j`; the root
/// bone rotates about the root joint, and `tau` (the root translation) is added last:
/// `x' = sum_j w_ij G_j x_i + tau`.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    /// Joints at rest (world positions) and parents.
    pub skeleton: Skeleton,
    /// Weights of each element over the bones (indexed by child joint).
    pub weights: SparseWeights,
    /// Per-frame bone rotations R_j (x, y, z, w) and root translation tau, at the input's frame times.
    pub animation: Animation,
    /// Element positions in the rest pose.
    pub rest_points: Vec<[f32; 3]>,
    /// Triangles when the elements are a mesh's vertices.
    pub faces: Vec<[u32; 3]>,
    /// The rest-pose Gaussians when the elements are Gaussians.
    pub gaussians: Option<Gaussians>,
    /// The input frame used as the rest pose.
    pub rest_frame: usize,
    /// A textured surface bound to the bones (the proxy mesh made for Gaussian rigs).
    pub surface: Option<Surface>,
    /// Metres per rig unit when the rig's world has a known size (a metric capture, or a run's
    /// `--scale`): an export's default scale, so a re-export keeps the object's real size.
    pub metres_per_unit: Option<f64>,
}

/// A textured triangle surface at rest, skinned to the rig's bones: what the asset shows in
/// tools that do not draw splats.
#[derive(Clone, Debug, PartialEq)]
pub struct Surface {
    /// Vertex positions at rest.
    pub positions: Vec<[f32; 3]>,
    /// Triangles, outward facing.
    pub faces: Vec<[u32; 3]>,
    /// Weights of each vertex over the bones (indexed by child joint, as the rig's).
    pub weights: SparseWeights,
    /// Texture coordinates per vertex (v down).
    pub uvs: Vec<[f32; 2]>,
    /// Colour per vertex, linear in [0, 1]: an upper envelope of the colour around it.
    pub colors: Vec<[f32; 3]>,
    /// The base-colour texture as PNG bytes (sRGB).
    pub texture_png: Vec<u8>,
    /// The texture divided by the interpolated vertex colours (glTF multiplies the two).
    pub texture_over_colors_png: Vec<u8>,
}

/// Where a surface lives in a rig folder.
#[derive(serde::Serialize, serde::Deserialize)]
struct SurfaceHeader {
    vertices: usize,
    faces: usize,
    k: usize,
    positions: String,
    triangles: String,
    weight_joints: String,
    weights: String,
    uvs: String,
    colors: String,
    texture: String,
    texture_over_colors: String,
}

/// Name of the rig's JSON header inside a rig folder.
pub const RIG_JSON: &str = "rig.json";

/// Largest element, joint or frame count a rig file may declare (guards allocations).
const MAX_COUNT: usize = 1 << 28;

#[derive(serde::Serialize, serde::Deserialize)]
struct Header {
    format: String,
    version: u32,
    elements: usize,
    joints: usize,
    frames: usize,
    k: usize,
    faces: usize,
    rest_frame: usize,
    times: Vec<f32>,
    joint_names: Vec<String>,
    parents: Vec<i64>,
    rest_joints: Vec<[f32; 3]>,
    gaussians: Option<String>,
    files: Files,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    surface: Option<SurfaceHeader>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    metres_per_unit: Option<f64>,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct Files {
    rest_points: String,
    faces: String,
    weight_joints: String,
    weights: String,
    rotations: String,
    root_translation: String,
    /// Per-frame joint slides, only when some joint slides.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    slides: Option<String>,
}

fn f32_bytes(v: impl Iterator<Item = f32>) -> Vec<u8> {
    v.flat_map(|x| x.to_le_bytes()).collect()
}

fn u32_bytes(v: impl Iterator<Item = u32>) -> Vec<u8> {
    v.flat_map(|x| x.to_le_bytes()).collect()
}

/// `dir/name`, refusing a name that is not a plain file name in the rig's folder (a rig
/// must not make riggs read elsewhere).
fn inside(dir: &Path, name: &str) -> Result<std::path::PathBuf, IoError> {
    let plain = matches!(
        Path::new(name).components().collect::<Vec<_>>().as_slice(),
        [std::path::Component::Normal(_)]
    );
    if !plain {
        return Err(IoError::format(
            dir.join(RIG_JSON),
            "files",
            format!("{name:?} is not a file name inside the rig's folder"),
        ));
    }
    Ok(dir.join(name))
}

fn read_exact(dir: &Path, name: &str, count: usize) -> Result<Vec<[u8; 4]>, IoError> {
    let p = inside(dir, name)?;
    let meta = std::fs::metadata(&p).map_err(|e| IoError::os(&p, e))?;
    if meta.len() != (count * 4) as u64 {
        return Err(IoError::format(
            &p,
            "size",
            format!(
                "{} bytes, expected {} ({} values)",
                meta.len(),
                count * 4,
                count
            ),
        ));
    }
    let bytes = std::fs::read(&p).map_err(|e| IoError::os(&p, e))?;
    Ok(bytes
        .chunks_exact(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect())
}

fn read_f32(dir: &Path, name: &str, count: usize) -> Result<Vec<f32>, IoError> {
    let v: Vec<f32> = read_exact(dir, name, count)?
        .into_iter()
        .map(f32::from_le_bytes)
        .collect();
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(IoError::format(
            dir.join(name),
            format!("value {i}"),
            "NaN or infinite",
        ));
    }
    Ok(v)
}

fn read_u32(dir: &Path, name: &str, count: usize) -> Result<Vec<u32>, IoError> {
    Ok(read_exact(dir, name, count)?
        .into_iter()
        .map(u32::from_le_bytes)
        .collect())
}

fn triples<T: Copy>(v: &[T]) -> Vec<[T; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

impl Rig {
    /// Writes the rig to `dir`: `rig.json` plus raw little-endian binaries, each atomically.
    pub fn save(&self, dir: &Path) -> Result<(), IoError> {
        let files = Files {
            rest_points: "rest_points.f32".into(),
            faces: "faces.u32".into(),
            weight_joints: "weight_joints.u32".into(),
            weights: "weights.f32".into(),
            rotations: "rotations.f32".into(),
            root_translation: "root_translation.f32".into(),
            slides: (!self.animation.slides.is_empty()).then(|| "slides.f32".into()),
        };
        match &files.slides {
            Some(name) => write_atomic(
                &dir.join(name),
                &f32_bytes(self.animation.slides.iter().flatten().copied()),
            )?,
            // An older rig's slides in this folder would only mislead a reader of the files.
            None => match std::fs::remove_file(dir.join("slides.f32")) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(IoError::os(dir.join("slides.f32"), e))
                }
                _ => {}
            },
        }
        write_atomic(
            &dir.join(&files.rest_points),
            &f32_bytes(self.rest_points.iter().flatten().copied()),
        )?;
        write_atomic(
            &dir.join(&files.faces),
            &u32_bytes(self.faces.iter().flatten().copied()),
        )?;
        write_atomic(
            &dir.join(&files.weight_joints),
            &u32_bytes(self.weights.joints.iter().copied()),
        )?;
        write_atomic(
            &dir.join(&files.weights),
            &f32_bytes(self.weights.weights.iter().copied()),
        )?;
        write_atomic(
            &dir.join(&files.rotations),
            &f32_bytes(self.animation.rotations.iter().flatten().copied()),
        )?;
        write_atomic(
            &dir.join(&files.root_translation),
            &f32_bytes(self.animation.root_translation.iter().flatten().copied()),
        )?;
        let gaussians = match &self.gaussians {
            Some(g) => {
                crate::io::gaussian_ply::write(&dir.join("gaussians.ply"), g)?;
                Some("gaussians.ply".to_string())
            }
            None => None,
        };
        let surface = match &self.surface {
            Some(sf) => Some(save_surface(dir, sf)?),
            None => None,
        };
        let h = Header {
            format: "riggs-rig".into(),
            version: 1,
            elements: self.rest_points.len(),
            joints: self.skeleton.len(),
            frames: self.animation.frames(),
            k: self.weights.k,
            faces: self.faces.len(),
            rest_frame: self.rest_frame,
            times: self.animation.times.clone(),
            joint_names: self.skeleton.names.clone(),
            parents: self
                .skeleton
                .parents
                .iter()
                .map(|p| p.map_or(-1, |p| p as i64))
                .collect(),
            rest_joints: self.skeleton.rest.clone(),
            gaussians,
            files,
            surface,
            metres_per_unit: self.metres_per_unit,
        };
        let json = serde_json::to_vec_pretty(&h)
            .map_err(|e| IoError::format(dir.join(RIG_JSON), "json", e.to_string()))?;
        write_atomic(&dir.join(RIG_JSON), &json)
    }

    /// Reads and validates a rig folder written by `save`.
    pub fn load(dir: &Path) -> Result<Rig, IoError> {
        let jp = dir.join(RIG_JSON);
        let text = std::fs::read(&jp).map_err(|e| IoError::os(&jp, e))?;
        let h: Header = serde_json::from_slice(&text)
            .map_err(|e| IoError::format(&jp, "json", e.to_string()))?;
        if h.format != "riggs-rig" || h.version != 1 {
            return Err(IoError::format(
                &jp,
                "format",
                format!(
                    "expected riggs-rig version 1, found {} version {}",
                    h.format, h.version
                ),
            ));
        }
        for (what, n) in [
            ("elements", h.elements),
            ("joints", h.joints),
            ("frames", h.frames),
            ("faces", h.faces),
            ("k", h.k),
        ] {
            if n > MAX_COUNT {
                return Err(IoError::format(&jp, what, format!("{n} is absurdly large")));
            }
        }
        if h.k == 0 || h.joints == 0 {
            return Err(IoError::format(
                &jp,
                "k/joints",
                "a rig needs k >= 1 and at least one joint",
            ));
        }
        if h.times.len() != h.frames
            || h.parents.len() != h.joints
            || h.joint_names.len() != h.joints
            || h.rest_joints.len() != h.joints
        {
            return Err(IoError::format(
                &jp,
                "times/parents/joint_names/rest_joints",
                "lengths disagree with frames and joints",
            ));
        }
        if let Some(m) = h.metres_per_unit {
            if !(m.is_finite() && m > 0.0) {
                return Err(IoError::format(
                    &jp,
                    "metres_per_unit",
                    format!("{m} is not a positive size"),
                ));
            }
        }
        if h.frames > 0 && h.rest_frame >= h.frames {
            return Err(IoError::format(
                &jp,
                "rest_frame",
                format!("{} past {} frames", h.rest_frame, h.frames),
            ));
        }
        let parents: Vec<Option<usize>> = h
            .parents
            .iter()
            .map(|&p| (p >= 0).then_some(p as usize))
            .collect();
        let rest_points = triples(&read_f32(dir, &h.files.rest_points, h.elements * 3)?);
        let faces: Vec<[u32; 3]> = triples(&read_u32(dir, &h.files.faces, h.faces * 3)?);
        let joints = read_u32(dir, &h.files.weight_joints, h.elements * h.k)?;
        let weights = read_f32(dir, &h.files.weights, h.elements * h.k)?;
        let rot = read_f32(dir, &h.files.rotations, h.frames * h.joints * 4)?;
        let tr = read_f32(dir, &h.files.root_translation, h.frames * 3)?;
        let slides = match &h.files.slides {
            Some(name) => triples(&read_f32(dir, name, h.frames * h.joints * 3)?),
            None => Vec::new(),
        };
        let gaussians = match &h.gaussians {
            Some(name) => Some(crate::io::gaussian_ply::read(&inside(dir, name)?)?),
            None => None,
        };
        let surface = match &h.surface {
            Some(sh) => Some(load_surface(dir, sh)?),
            None => None,
        };
        let rig = Rig {
            skeleton: Skeleton {
                names: h.joint_names,
                parents,
                rest: h.rest_joints,
            },
            weights: SparseWeights {
                k: h.k,
                joints,
                weights,
            },
            animation: Animation {
                times: h.times,
                joints: h.joints,
                rotations: rot
                    .chunks_exact(4)
                    .map(|c| [c[0], c[1], c[2], c[3]])
                    .collect(),
                root_translation: triples(&tr),
                slides,
            },
            rest_points,
            faces,
            gaussians,
            rest_frame: h.rest_frame,
            surface,
            metres_per_unit: h.metres_per_unit,
        };
        rig.validate()
            .map_err(|e| IoError::format(&jp, "contents", e))?;
        Ok(rig)
    }

    /// Checks that the parts agree: sizes, parent order, weights, quaternions, faces, Gaussians.
    pub fn validate(&self) -> Result<(), String> {
        let j = self.skeleton.len();
        self.skeleton
            .validate()
            .map_err(|e| format!("skeleton: {e}"))?;
        if j == 0 || self.skeleton.parents[0].is_some() {
            return Err("joint 0 must be the root".into());
        }
        if self.skeleton.parents.iter().skip(1).any(|p| p.is_none()) {
            return Err("only joint 0 may be a root".into());
        }
        self.weights
            .validate(j)
            .map_err(|e| format!("weights: {e}"))?;
        if self.weights.len() != self.rest_points.len() {
            return Err(format!(
                "{} weight rows for {} elements",
                self.weights.len(),
                self.rest_points.len()
            ));
        }
        if self.animation.joints != j {
            return Err(format!(
                "animation has {} joints, skeleton {j}",
                self.animation.joints
            ));
        }
        self.animation
            .validate()
            .map_err(|e| format!("animation: {e}"))?;
        // The root translation moves a root; a slide there would be a second one.
        let sliding = self.animation.sliding();
        if let Some(r) = (0..j).find(|&r| self.skeleton.parents[r].is_none() && sliding[r]) {
            return Err(format!(
                "joint {r} is a root and cannot slide (its translation is root_translation)"
            ));
        }
        let n = self.rest_points.len();
        if let Some(f) = self
            .faces
            .iter()
            .position(|f| f.iter().any(|&x| x as usize >= n))
        {
            return Err(format!("face {f} refers to an element past {n}"));
        }
        if let Some(g) = &self.gaussians {
            if g.len() != n {
                return Err(format!("{} Gaussians for {n} elements", g.len()));
            }
        }
        if let Some(sf) = &self.surface {
            sf.validate(j).map_err(|e| format!("surface: {e}"))?;
        }
        Ok(())
    }
}

impl Surface {
    /// Checks sizes, indices, weights and values.
    pub fn validate(&self, joints: usize) -> Result<(), String> {
        let n = self.positions.len();
        if self.weights.len() != n || self.uvs.len() != n || self.colors.len() != n {
            return Err(format!(
                "{n} vertices, {} weight rows, {} uvs, {} colours",
                self.weights.len(),
                self.uvs.len(),
                self.colors.len()
            ));
        }
        self.weights.validate(joints).map_err(|e| e.to_string())?;
        if let Some(f) = self
            .faces
            .iter()
            .position(|f| f.iter().any(|&x| x as usize >= n))
        {
            return Err(format!("triangle {f} refers to a vertex past {n}"));
        }
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if !finite(self.positions.as_flattened()) || !finite(self.uvs.as_flattened()) {
            return Err("a position or uv is NaN or infinite".into());
        }
        if !self
            .colors
            .as_flattened()
            .iter()
            .all(|c| (0.0..=1.0).contains(c))
        {
            return Err("a colour is outside [0, 1]".into());
        }
        for t in [&self.texture_png, &self.texture_over_colors_png] {
            if !t.starts_with(b"\x89PNG\r\n\x1a\n") {
                return Err("a texture is not a PNG".into());
            }
        }
        Ok(())
    }
}

fn save_surface(dir: &Path, sf: &Surface) -> Result<SurfaceHeader, IoError> {
    let h = SurfaceHeader {
        vertices: sf.positions.len(),
        faces: sf.faces.len(),
        k: sf.weights.k,
        positions: "surface_positions.f32".into(),
        triangles: "surface_faces.u32".into(),
        weight_joints: "surface_weight_joints.u32".into(),
        weights: "surface_weights.f32".into(),
        uvs: "surface_uvs.f32".into(),
        colors: "surface_colors.f32".into(),
        texture: "surface_texture.png".into(),
        texture_over_colors: "surface_texture_over_colors.png".into(),
    };
    let f = |v: &[f32]| f32_bytes(v.iter().copied());
    write_atomic(&dir.join(&h.positions), &f(sf.positions.as_flattened()))?;
    write_atomic(
        &dir.join(&h.triangles),
        &u32_bytes(sf.faces.iter().flatten().copied()),
    )?;
    write_atomic(
        &dir.join(&h.weight_joints),
        &u32_bytes(sf.weights.joints.iter().copied()),
    )?;
    write_atomic(&dir.join(&h.weights), &f(&sf.weights.weights))?;
    write_atomic(&dir.join(&h.uvs), &f(sf.uvs.as_flattened()))?;
    write_atomic(&dir.join(&h.colors), &f(sf.colors.as_flattened()))?;
    write_atomic(&dir.join(&h.texture), &sf.texture_png)?;
    write_atomic(
        &dir.join(&h.texture_over_colors),
        &sf.texture_over_colors_png,
    )?;
    Ok(h)
}

fn load_surface(dir: &Path, h: &SurfaceHeader) -> Result<Surface, IoError> {
    let jp = dir.join(RIG_JSON);
    for (what, n) in [
        ("surface.vertices", h.vertices),
        ("surface.faces", h.faces),
        ("surface.k", h.k),
    ] {
        if n > MAX_COUNT {
            return Err(IoError::format(&jp, what, format!("{n} is absurdly large")));
        }
    }
    if h.k == 0 || h.k > 64 {
        return Err(IoError::format(
            &jp,
            "surface.k",
            format!("{} is not in 1..=64", h.k),
        ));
    }
    let n = h.vertices;
    let png = |name: &str| -> Result<Vec<u8>, IoError> {
        let p = inside(dir, name)?;
        let meta = std::fs::metadata(&p).map_err(|e| IoError::os(&p, e))?;
        if meta.len() > 1 << 30 {
            return Err(IoError::format(&p, "size", "over 1 GiB"));
        }
        std::fs::read(&p).map_err(|e| IoError::os(&p, e))
    };
    Ok(Surface {
        positions: triples(&read_f32(dir, &h.positions, n * 3)?),
        faces: triples(&read_u32(dir, &h.triangles, h.faces * 3)?),
        weights: SparseWeights {
            k: h.k,
            joints: read_u32(dir, &h.weight_joints, n * h.k)?,
            weights: read_f32(dir, &h.weights, n * h.k)?,
        },
        uvs: read_f32(dir, &h.uvs, n * 2)?
            .chunks_exact(2)
            .map(|c| [c[0], c[1]])
            .collect(),
        colors: triples(&read_f32(dir, &h.colors, n * 3)?),
        texture_png: png(&h.texture)?,
        texture_over_colors_png: png(&h.texture_over_colors)?,
    })
}
