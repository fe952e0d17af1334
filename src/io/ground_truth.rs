//! The ground-truth folder: `ground_truth.json` plus raw little-endian binaries
//! (points, faces, joint positions, skinning matrices, top-k weights), written by
//! `riggs synth` and `riggs sample`, read by `riggs eval` and by numpy (`np.fromfile`).
//! It maps 1:1 onto [`GroundTruth`].

use super::IoError;
use crate::scene::{GroundTruth, Sequence, Skeleton, SparseWeights};
use serde::{Deserialize, Serialize};
use std::path::{Component, Path};

/// The JSON file's name inside the folder.
pub const JSON_NAME: &str = "ground_truth.json";
/// The `format` tag written into the JSON.
pub const FORMAT_TAG: &str = "riggs-ground-truth";
/// The only version this reader understands.
pub const VERSION: u32 = 1;

/// Largest accepted frame count; more is a corrupt or hostile header.
const MAX_FRAMES: usize = 1 << 20;
/// Largest accepted joint count.
const MAX_JOINTS: usize = 1 << 16;
/// Largest accepted influences per element.
const MAX_K: usize = 64;
/// Largest accepted binary file (16 GiB): refuses absurd products before allocating.
const MAX_BYTES: u64 = 16 << 30;
/// Largest accepted JSON file (the times and names live there).
const MAX_JSON_BYTES: u64 = 256 << 20;

/// Names of the binary files inside the folder.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Files {
    /// T*N*3 f32.
    pub points: String,
    /// F*3 u32.
    pub faces: String,
    /// T*J*3 f32.
    pub joint_positions: String,
    /// T*J*16 f32, column-major.
    pub joint_transforms: String,
    /// N*K u32.
    pub weight_joints: String,
    /// N*K f32.
    pub weights: String,
}

impl Default for Files {
    fn default() -> Self {
        Files {
            points: "points.f32".into(),
            faces: "faces.u32".into(),
            joint_positions: "joint_positions.f32".into(),
            joint_transforms: "joint_transforms.f32".into(),
            weight_joints: "weight_joints.u32".into(),
            weights: "weights.f32".into(),
        }
    }
}

/// The contents of `ground_truth.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Header {
    /// Always [`FORMAT_TAG`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// T.
    pub frames: usize,
    /// N surface points per frame.
    pub elements: usize,
    /// J joints.
    pub joints: usize,
    /// K influences per point.
    pub k: usize,
    /// T frame times in seconds.
    pub times: Vec<f32>,
    /// J joint names.
    pub joint_names: Vec<String>,
    /// J parents, -1 for roots, parents before children.
    pub parents: Vec<i64>,
    /// J rest joint positions.
    pub rest_joints: Vec<[f32; 3]>,
    /// The binary files.
    #[serde(default)]
    pub files: Files,
}

/// Writes `gt` into `dir` (created when missing), every file atomically, the JSON last
/// so a reader that finds it finds complete binaries.
pub fn write(dir: &Path, gt: &GroundTruth) -> Result<(), IoError> {
    let json_path = dir.join(JSON_NAME);
    check(gt).map_err(|p| IoError::format(&json_path, "ground truth", p))?;
    let s = &gt.skeleton;
    let header = Header {
        format: FORMAT_TAG.into(),
        version: VERSION,
        frames: gt.sequence.frames(),
        elements: gt.sequence.n,
        joints: s.len(),
        k: gt.weights.k,
        times: gt.sequence.times.clone(),
        joint_names: s.names.clone(),
        parents: s
            .parents
            .iter()
            .map(|p| p.map_or(-1, |p| p as i64))
            .collect(),
        rest_joints: s.rest.clone(),
        files: Files::default(),
    };
    let f = &header.files;
    let flat3 = |v: &[[f32; 3]]| f32_bytes(v.iter().flatten().copied());
    super::write_atomic(&dir.join(&f.points), &flat3(&gt.sequence.positions))?;
    super::write_atomic(
        &dir.join(&f.faces),
        &u32_bytes(gt.sequence.faces.iter().flatten().copied()),
    )?;
    super::write_atomic(&dir.join(&f.joint_positions), &flat3(&gt.joint_positions))?;
    super::write_atomic(
        &dir.join(&f.joint_transforms),
        &f32_bytes(gt.joint_transforms.iter().flatten().copied()),
    )?;
    super::write_atomic(
        &dir.join(&f.weight_joints),
        &u32_bytes(gt.weights.joints.iter().copied()),
    )?;
    super::write_atomic(
        &dir.join(&f.weights),
        &f32_bytes(gt.weights.weights.iter().copied()),
    )?;
    let text = serde_json::to_string_pretty(&header)
        .map_err(|e| IoError::format(&json_path, "encode", e.to_string()))?;
    super::write_atomic(&json_path, text.as_bytes())
}

/// Reads a ground-truth folder, checking every declared count against the file sizes
/// before allocating, and the values (finite, indices in range, weights summing to 1).
pub fn read(dir: &Path) -> Result<GroundTruth, IoError> {
    let json_path = dir.join(JSON_NAME);
    let len = file_len(&json_path)?;
    if len > MAX_JSON_BYTES {
        return Err(IoError::format(
            &json_path,
            "size",
            format!("{len} bytes is more than the {MAX_JSON_BYTES} accepted"),
        ));
    }
    let text = std::fs::read_to_string(&json_path).map_err(|e| IoError::os(&json_path, e))?;
    let h: Header = serde_json::from_str(&text).map_err(|e| {
        IoError::format(
            &json_path,
            format!("line {} column {}", e.line(), e.column()),
            e.to_string(),
        )
    })?;
    let bad = |place: &str, problem: String| IoError::format(&json_path, place, problem);
    if h.format != FORMAT_TAG {
        return Err(bad(
            "format",
            format!("{:?}, expected {FORMAT_TAG:?}", h.format),
        ));
    }
    if h.version != VERSION {
        return Err(bad(
            "version",
            format!("{} is not supported (only {VERSION})", h.version),
        ));
    }
    if h.frames > MAX_FRAMES {
        return Err(bad(
            "frames",
            format!("{} is more than the {MAX_FRAMES} accepted", h.frames),
        ));
    }
    if h.joints > MAX_JOINTS {
        return Err(bad(
            "joints",
            format!("{} is more than the {MAX_JOINTS} accepted", h.joints),
        ));
    }
    if h.k == 0 || h.k > MAX_K {
        return Err(bad("k", format!("{} is outside 1..={MAX_K}", h.k)));
    }
    let (t, n, j, k) = (h.frames, h.elements, h.joints, h.k);
    if h.times.len() != t {
        return Err(bad(
            "times",
            format!("{} times for {t} frames", h.times.len()),
        ));
    }
    if h.joint_names.len() != j || h.parents.len() != j || h.rest_joints.len() != j {
        return Err(bad(
            "joints",
            format!(
                "{j} joints but {} names, {} parents, {} rest positions",
                h.joint_names.len(),
                h.parents.len(),
                h.rest_joints.len()
            ),
        ));
    }
    if let Some(i) = h.times.iter().position(|t| !t.is_finite()) {
        return Err(bad(&format!("times[{i}]"), "not a finite number".into()));
    }
    if let Some(i) = h.times.windows(2).position(|w| !(w[1] > w[0])) {
        return Err(bad(
            &format!("times[{}]", i + 1),
            "frame times must be strictly increasing".into(),
        ));
    }
    let mut parents = Vec::with_capacity(j);
    for (i, &p) in h.parents.iter().enumerate() {
        parents.push(match p {
            -1 => None,
            p if p >= 0 && (p as usize) < i => Some(p as usize),
            p => {
                return Err(bad(
                    &format!("parents[{i}]"),
                    format!("{p} is neither -1 nor a joint before {i}"),
                ))
            }
        });
    }
    let files = &h.files;
    for (key, name) in [
        ("points", &files.points),
        ("faces", &files.faces),
        ("joint_positions", &files.joint_positions),
        ("joint_transforms", &files.joint_transforms),
        ("weight_joints", &files.weight_joints),
        ("weights", &files.weights),
    ] {
        let p = Path::new(name);
        if name.is_empty() || p.components().any(|c| !matches!(c, Component::Normal(_))) {
            return Err(bad(
                &format!("files.{key}"),
                format!("{name:?} is not a plain file name inside the folder"),
            ));
        }
    }
    let count = |factors: &[usize], place: &str| -> Result<u64, IoError> {
        factors
            .iter()
            .try_fold(4u64, |acc, &f| acc.checked_mul(f as u64))
            .filter(|&b| b <= MAX_BYTES)
            .ok_or_else(|| bad(place, format!("declared sizes {factors:?} are absurd")))
    };
    let points = read_f32(&dir.join(&files.points), count(&[t, n, 3], "elements")?)?;
    let faces_path = dir.join(&files.faces);
    let faces_len = file_len(&faces_path)?;
    if faces_len % 12 != 0 || faces_len > MAX_BYTES {
        return Err(IoError::format(
            &faces_path,
            "size",
            format!("{faces_len} bytes is not a whole number of u32 triangles"),
        ));
    }
    let faces = read_u32(&faces_path, faces_len)?;
    let joint_positions = read_f32(
        &dir.join(&files.joint_positions),
        count(&[t, j, 3], "joints")?,
    )?;
    let joint_transforms = read_f32(
        &dir.join(&files.joint_transforms),
        count(&[t, j, 16], "joints")?,
    )?;
    let weight_joints = read_u32(&dir.join(&files.weight_joints), count(&[n, k], "k")?)?;
    let weights = read_f32(&dir.join(&files.weights), count(&[n, k], "k")?)?;

    finite(&dir.join(&files.points), &points, 3, "point")?;
    finite(
        &dir.join(&files.joint_positions),
        &joint_positions,
        3,
        "joint position",
    )?;
    finite(
        &dir.join(&files.joint_transforms),
        &joint_transforms,
        16,
        "joint transform",
    )?;
    finite(&dir.join(&files.weights), &weights, k, "weight row")?;

    let skeleton = Skeleton {
        names: h.joint_names,
        parents,
        rest: h.rest_joints,
    };
    skeleton
        .validate()
        .map_err(|e| bad("rest_joints", e.to_string()))?;
    let sequence = Sequence {
        times: h.times,
        positions: points.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        n,
        faces: faces.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    };
    // Times and points are checked above, so what is left to fail is a face index.
    sequence
        .validate()
        .map_err(|e| IoError::format(&faces_path, "faces", e.to_string()))?;
    let weights = SparseWeights {
        k,
        joints: weight_joints,
        weights,
    };
    weights
        .validate(j)
        .map_err(|e| IoError::format(dir.join(&files.weights), "weights", e.to_string()))?;
    Ok(GroundTruth {
        skeleton,
        joint_positions: joint_positions
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect(),
        joint_transforms: joint_transforms
            .chunks_exact(16)
            .map(|c| {
                let mut m = [0f32; 16];
                m.copy_from_slice(c);
                m
            })
            .collect(),
        weights,
        sequence,
    })
}

/// Consistency of a ground truth before it is written (the reader checks the same).
fn check(gt: &GroundTruth) -> Result<(), String> {
    let (t, j) = (gt.sequence.frames(), gt.skeleton.len());
    gt.skeleton.validate().map_err(|e| e.to_string())?;
    gt.sequence.validate().map_err(|e| e.to_string())?;
    gt.weights.validate(j).map_err(|e| e.to_string())?;
    if gt.weights.k == 0 || gt.weights.k > MAX_K {
        return Err(format!("k = {} is outside 1..={MAX_K}", gt.weights.k));
    }
    if gt.weights.len() != gt.sequence.n {
        return Err(format!(
            "{} weight rows for {} points",
            gt.weights.len(),
            gt.sequence.n
        ));
    }
    if gt.joint_positions.len() != t * j || gt.joint_transforms.len() != t * j {
        return Err(format!(
            "{} joint positions and {} joint transforms for {t} frames x {j} joints",
            gt.joint_positions.len(),
            gt.joint_transforms.len()
        ));
    }
    let finite_all = gt.joint_positions.iter().flatten().all(|v| v.is_finite())
        && gt.joint_transforms.iter().flatten().all(|v| v.is_finite());
    if !finite_all {
        return Err("joint positions or transforms contain NaN or infinite values".into());
    }
    Ok(())
}

fn f32_bytes(v: impl Iterator<Item = f32>) -> Vec<u8> {
    v.flat_map(f32::to_le_bytes).collect()
}

fn u32_bytes(v: impl Iterator<Item = u32>) -> Vec<u8> {
    v.flat_map(u32::to_le_bytes).collect()
}

fn file_len(path: &Path) -> Result<u64, IoError> {
    std::fs::metadata(path)
        .map(|m| m.len())
        .map_err(|e| IoError::os(path, e))
}

/// Reads exactly `bytes` bytes, checking the size on disk first so nothing is
/// allocated for a file that does not match its declaration.
fn read_exact(path: &Path, bytes: u64) -> Result<Vec<u8>, IoError> {
    let len = file_len(path)?;
    if len != bytes {
        return Err(IoError::format(
            path,
            "size",
            format!(
                "{len} bytes, but ground_truth.json declares {bytes} (truncated or mismatched counts)"
            ),
        ));
    }
    let data = std::fs::read(path).map_err(|e| IoError::os(path, e))?;
    if data.len() as u64 != bytes {
        return Err(IoError::format(
            path,
            "size",
            format!("changed size while being read ({} bytes)", data.len()),
        ));
    }
    Ok(data)
}

fn read_f32(path: &Path, bytes: u64) -> Result<Vec<f32>, IoError> {
    Ok(read_exact(path, bytes)?
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

fn read_u32(path: &Path, bytes: u64) -> Result<Vec<u32>, IoError> {
    Ok(read_exact(path, bytes)?
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// Names the first record (of `stride` values) holding NaN or infinity.
fn finite(path: &Path, v: &[f32], stride: usize, what: &str) -> Result<(), IoError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(IoError::format(
            path,
            format!("{what} {} (byte {})", i / stride, i * 4),
            format!("value {} is not finite", v[i]),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("riggs-gt-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// Two joints, three points, two frames; the second frame bends joint 1.
    fn sample() -> GroundTruth {
        let skeleton = Skeleton {
            names: vec!["root".into(), "tip".into()],
            parents: vec![None, Some(0)],
            rest: vec![[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        };
        let id = glam::Mat4::IDENTITY.to_cols_array();
        let bend = (glam::Mat4::from_translation(glam::Vec3::Y)
            * glam::Mat4::from_rotation_z(0.5)
            * glam::Mat4::from_translation(-glam::Vec3::Y))
        .to_cols_array();
        let rest = vec![[0.1, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 2.0, 0.0]];
        let moved: Vec<[f32; 3]> = rest
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let m = glam::Mat4::from_cols_array(if i == 0 { &id } else { &bend });
                m.transform_point3(glam::Vec3::from(*p)).into()
            })
            .collect();
        GroundTruth {
            skeleton,
            joint_positions: vec![[0.0; 3], [0.0, 1.0, 0.0], [0.0; 3], [0.0, 1.0, 0.0]],
            joint_transforms: vec![id, id, id, bend],
            weights: SparseWeights {
                k: 2,
                joints: vec![0, 0, 0, 1, 1, 0],
                weights: vec![1.0, 0.0, 0.5, 0.5, 1.0, 0.0],
            },
            sequence: Sequence {
                times: vec![0.0, 0.5],
                positions: [rest, moved].concat(),
                n: 3,
                faces: vec![[0, 1, 2]],
            },
        }
    }

    #[test]
    fn round_trip_is_exact_and_numpy_layout() {
        let d = tmp("rt");
        let gt = sample();
        write(&d, &gt).unwrap();
        assert_eq!(read(&d).unwrap(), gt);
        // Raw little-endian, frame-major: the second frame's first point starts at byte 36.
        let raw = std::fs::read(d.join("points.f32")).unwrap();
        assert_eq!(raw.len(), 2 * 3 * 3 * 4);
        let x = f32::from_le_bytes([raw[36], raw[37], raw[38], raw[39]]);
        assert_eq!(x, gt.sequence.positions[3][0]);
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join(JSON_NAME)).unwrap()).unwrap();
        assert_eq!(json["parents"], serde_json::json!([-1, 0]));
        assert_eq!(json["files"]["weights"], "weights.f32");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn moving_joints_survive_the_round_trip() {
        let d = tmp("mv");
        write(&d, &sample()).unwrap();
        assert_eq!(read(&d).unwrap().moving_joints(1e-6), 1);
        std::fs::remove_dir_all(&d).unwrap();
    }

    fn edit_json(d: &Path, f: impl FnOnce(&mut serde_json::Value)) {
        let p = d.join(JSON_NAME);
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        f(&mut v);
        std::fs::write(&p, v.to_string()).unwrap();
    }

    fn expect_err(name: &str, f: impl FnOnce(&Path), needle: &str) {
        let d = tmp(name);
        write(&d, &sample()).unwrap();
        f(&d);
        let e = read(&d).unwrap_err().to_string();
        assert!(e.contains(needle), "{name}: {e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn truncated_binary_is_refused() {
        expect_err(
            "trunc",
            |d| {
                let p = d.join("points.f32");
                let b = std::fs::read(&p).unwrap();
                std::fs::write(&p, &b[..b.len() - 5]).unwrap();
            },
            "points.f32: size",
        );
        expect_err(
            "faces",
            |d| std::fs::write(d.join("faces.u32"), [0u8; 7]).unwrap(),
            "faces.u32",
        );
    }

    #[test]
    fn counts_that_disagree_with_files_are_refused() {
        expect_err(
            "count",
            |d| edit_json(d, |v| v["elements"] = 4.into()),
            "declares",
        );
        expect_err(
            "times",
            |d| edit_json(d, |v| v["frames"] = 3.into()),
            "3 frames",
        );
        expect_err(
            "names",
            |d| edit_json(d, |v| v["joint_names"] = serde_json::json!(["a"])),
            "1 names",
        );
    }

    #[test]
    fn absurd_counts_are_refused_before_allocating() {
        expect_err(
            "absurd",
            |d| {
                edit_json(d, |v| {
                    v["elements"] = serde_json::json!(u64::MAX / 2);
                })
            },
            "absurd",
        );
        expect_err(
            "bigt",
            |d| edit_json(d, |v| v["frames"] = (1u64 << 40).into()),
            "frames",
        );
        expect_err(
            "bigk",
            |d| edit_json(d, |v| v["k"] = 1000.into()),
            "outside 1..=64",
        );
    }

    #[test]
    fn nan_and_bad_values_are_refused() {
        expect_err(
            "nan",
            |d| {
                let p = d.join("points.f32");
                let mut b = std::fs::read(&p).unwrap();
                b[12..16].copy_from_slice(&f32::NAN.to_le_bytes());
                std::fs::write(&p, b).unwrap();
            },
            "point 1",
        );
        expect_err(
            "wsum",
            |d| std::fs::write(d.join("weights.f32"), f32_bytes([0.3f32; 6].into_iter())).unwrap(),
            "sum",
        );
        expect_err(
            "parent",
            |d| edit_json(d, |v| v["parents"] = serde_json::json!([-1, 1])),
            "parents[1]",
        );
        expect_err(
            "escape",
            |d| edit_json(d, |v| v["files"]["points"] = "../points.f32".into()),
            "plain file name",
        );
        expect_err(
            "json",
            |d| std::fs::write(d.join(JSON_NAME), "{\n\"frames\": ").unwrap(),
            "line 2",
        );
        expect_err(
            "missing",
            |d| std::fs::remove_file(d.join("weights.f32")).unwrap(),
            "weights.f32",
        );
        expect_err(
            "unsorted",
            |d| edit_json(d, |v| v["times"] = serde_json::json!([0.5, 0.5])),
            "ground_truth.json: times[1]",
        );
        expect_err(
            "face",
            |d| std::fs::write(d.join("faces.u32"), u32_bytes([0u32, 1, 9].into_iter())).unwrap(),
            "faces.u32: faces",
        );
    }

    #[test]
    fn inconsistent_ground_truth_is_not_written() {
        let mut gt = sample();
        gt.joint_positions.pop();
        let d = tmp("wr");
        let e = write(&d, &gt).unwrap_err().to_string();
        assert!(e.contains("joint positions"), "{e}");
        assert!(!d.join(JSON_NAME).exists());
    }
}
