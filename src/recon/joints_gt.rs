//! Skeleton ground truth of a Blender-rendered D-NeRF video (`gt/joints.json`, as in
//! `../shared/data/video/cesiumman`): joint names, parents and per-split world joint heads
//! in the cameras' space, so a rig reconstructed from the video can be scored against it.

use crate::io::IoError;
use crate::rig::metrics::{self, Shape};
use glam::DVec3;
use std::collections::BTreeMap;
use std::path::Path;

/// Largest accepted joints.json (the CesiumMan one is ~1 MB).
const MAX_BYTES: u64 = 512 << 20;

/// Joint heads of one split: one row of J world positions per frame.
#[derive(Clone, Debug)]
pub struct SplitJoints {
    /// Normalised frame times, as in the transforms file.
    pub times: Vec<f32>,
    /// `heads[frame][joint]`.
    pub heads: Vec<Vec<[f32; 3]>>,
}

/// A joints.json: the skeleton and its motion per split.
#[derive(Clone, Debug)]
pub struct JointsGt {
    /// Joint names.
    pub names: Vec<String>,
    /// Parent of each joint (None: a root); parents come before children.
    pub parents: Vec<Option<usize>>,
    /// Splits by name (train, val, test).
    pub splits: BTreeMap<String, SplitJoints>,
    /// Clip length in seconds (`duration_s`), when given.
    pub duration: Option<f64>,
}

#[derive(serde::Deserialize)]
struct RawSplit {
    times: Vec<f32>,
    joint_heads: Vec<Vec<[f32; 3]>>,
}

/// Reads and checks a joints.json: parents in range and before their children, every split's
/// rows J wide, finite, one per time.
pub fn read(path: &Path) -> Result<JointsGt, IoError> {
    let meta = std::fs::metadata(path).map_err(|e| IoError::os(path, e))?;
    if meta.len() > MAX_BYTES {
        return Err(IoError::format(
            path,
            "file",
            format!("{} bytes, more than the {MAX_BYTES} accepted", meta.len()),
        ));
    }
    let text = std::fs::read_to_string(path).map_err(|e| IoError::os(path, e))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| IoError::format(path, format!("line {}", e.line()), e.to_string()))?;
    let field = |k: &str| {
        v.get(k)
            .ok_or_else(|| IoError::format(path, k, "missing".to_string()))
    };
    let names: Vec<String> = serde_json::from_value(field("joint_names")?.clone())
        .map_err(|e| IoError::format(path, "joint_names", e.to_string()))?;
    let raw_parents: Vec<i64> = serde_json::from_value(field("parents")?.clone())
        .map_err(|e| IoError::format(path, "parents", e.to_string()))?;
    let j = names.len();
    if j == 0 {
        return Err(IoError::format(
            path,
            "joint_names",
            "no joints".to_string(),
        ));
    }
    if raw_parents.len() != j {
        return Err(IoError::format(
            path,
            "parents",
            format!("{} parents for {j} joints", raw_parents.len()),
        ));
    }
    let mut parents = Vec::with_capacity(j);
    for (k, &p) in raw_parents.iter().enumerate() {
        parents.push(match p {
            -1 => None,
            p if p >= 0 && (p as usize) < k => Some(p as usize),
            p => {
                return Err(IoError::format(
                    path,
                    format!("parents[{k}]"),
                    format!("{p} is not -1 or an earlier joint"),
                ))
            }
        });
    }
    let mut splits = BTreeMap::new();
    for name in ["train", "val", "test"] {
        let Some(s) = v.get("splits").and_then(|s| s.get(name)) else {
            continue;
        };
        let raw: RawSplit = serde_json::from_value(s.clone())
            .map_err(|e| IoError::format(path, format!("splits.{name}"), e.to_string()))?;
        if raw.times.len() != raw.joint_heads.len() {
            return Err(IoError::format(
                path,
                format!("splits.{name}.joint_heads"),
                format!(
                    "{} frames for {} times",
                    raw.joint_heads.len(),
                    raw.times.len()
                ),
            ));
        }
        for (f, row) in raw.joint_heads.iter().enumerate() {
            if row.len() != j {
                return Err(IoError::format(
                    path,
                    format!("splits.{name}.joint_heads[{f}]"),
                    format!("{} joints, the skeleton has {j}", row.len()),
                ));
            }
            if row.iter().flatten().any(|x| !x.is_finite()) {
                return Err(IoError::format(
                    path,
                    format!("splits.{name}.joint_heads[{f}]"),
                    "not finite".to_string(),
                ));
            }
        }
        if let Some(i) = raw.times.iter().position(|t| !t.is_finite()) {
            return Err(IoError::format(
                path,
                format!("splits.{name}.times[{i}]"),
                "not finite".to_string(),
            ));
        }
        splits.insert(
            name.to_string(),
            SplitJoints {
                times: raw.times,
                heads: raw.joint_heads,
            },
        );
    }
    let duration = match v.get("duration_s") {
        None => None,
        Some(d) => match d.as_f64() {
            Some(d) if d.is_finite() && d > 0.0 => Some(d),
            _ => {
                return Err(IoError::format(
                    path,
                    "duration_s",
                    format!("{d} is not a positive number of seconds"),
                ))
            }
        },
    };
    Ok(JointsGt {
        names,
        parents,
        splits,
        duration,
    })
}

impl JointsGt {
    /// The same heads in riggs' world, turned by the dataset's `world` rotation (its
    /// cameras were turned by it on load).
    pub fn turn(&mut self, world: &crate::scene::up::WorldUp) {
        if !world.is_identity() {
            self.map_heads(|p| world.point(p));
        }
    }

    /// The same heads in the dataset's normalised world (`placement` moved its cameras there
    /// on load; apply before [`JointsGt::turn`]).
    pub fn place(&mut self, placement: &crate::io::placement::Similarity) {
        if !placement.is_identity() {
            self.map_heads(|p| placement.point_f32(p));
        }
    }

    /// Every split's heads through `point`.
    fn map_heads(&mut self, point: impl Fn([f32; 3]) -> [f32; 3]) {
        for s in self.splits.values_mut() {
            for p in s.heads.iter_mut().flatten() {
                *p = point(*p);
            }
        }
    }

    /// The joint heads of `split` at the frame whose time is nearest `time`.
    pub fn heads_near(&self, split: &str, time: f32) -> Option<&[[f32; 3]]> {
        let s = self.splits.get(split)?;
        let f = (0..s.times.len()).min_by(|&a, &b| {
            (s.times[a] - time)
                .abs()
                .total_cmp(&(s.times[b] - time).abs())
        })?;
        Some(&s.heads[f])
    }

    /// Joints that move relative to their parent in `split`, seen from heads alone: a root that
    /// moves at all, or a joint whose bend changes (a child's distance to the joint's parent
    /// varies by more than `tol`). Leaves and pure twists are invisible to heads, so this is a
    /// lower bound of the skinning-transform count.
    pub fn moving_joints(&self, split: &str, tol: f32) -> usize {
        let Some(s) = self.splits.get(split) else {
            return 0;
        };
        let d = |f: usize, a: usize, b: usize| dist(s.heads[f][a], s.heads[f][b]);
        (0..self.names.len())
            .filter(|&k| match self.parents[k] {
                None => (1..s.heads.len()).any(|f| dist(s.heads[f][k], s.heads[0][k]) > tol),
                Some(p) => (0..self.names.len())
                    .filter(|&c| self.parents[c] == Some(k))
                    .any(|c| (1..s.heads.len()).any(|f| (d(f, c, p) - d(0, c, p)).abs() > tol)),
            })
            .count()
    }

    /// CD-J2J, CD-J2B, CD-B2B and the heads-only CD-J2J ([`metrics::cd_j2j_heads`]), in scene
    /// units, of a rig skeleton against the heads of `split` nearest `time`; None when the
    /// split is absent.
    pub fn compare(
        &self,
        split: &str,
        time: f32,
        joints: &[[f32; 3]],
        parents: &[Option<usize>],
    ) -> Option<[f64; 4]> {
        let heads = self.heads_near(split, time)?;
        let v = |p: &[f32; 3]| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let g = Shape::new(heads.iter().map(v).collect(), &self.parents);
        let r = Shape::new(joints.iter().map(v).collect(), parents);
        Some([
            metrics::cd_j2j(&r, &g),
            metrics::cd_j2b(&r, &g),
            metrics::cd_b2b(&r, &g),
            metrics::cd_j2j_heads(&r, &g),
        ])
    }
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> std::path::PathBuf {
        let p =
            std::env::temp_dir().join(format!("riggs-joints-{name}-{}.json", std::process::id()));
        std::fs::write(&p, text).unwrap();
        p
    }

    /// Three joints in a chain; the middle one bends at frame 1 (the tip swings).
    const CHAIN: &str = r#"{"joint_names": ["root", "knee", "tip"], "parents": [-1, 0, 1], "duration_s": 2.0,
        "splits": {"train": {"times": [0.0, 0.5, 1.0],
          "joint_heads": [[[0,0,0],[0,1,0],[0,2,0]], [[0,0,0],[0,1,0],[1,1,0]], [[0,0,0],[0,1,0],[0,2,0]]]}}}"#;

    #[test]
    fn reads_a_chain_and_scores_a_rig() {
        let p = write("chain", CHAIN);
        let g = read(&p).unwrap();
        assert_eq!(g.names.len(), 3);
        assert_eq!(g.parents, vec![None, Some(0), Some(1)]);
        assert_eq!(g.duration, Some(2.0));
        // Nearest frame to 0.6 is 0.5: the bent pose.
        assert_eq!(g.heads_near("train", 0.6).unwrap()[2], [1.0, 1.0, 0.0]);
        assert!(g.heads_near("test", 0.0).is_none());
        // Only the knee bends; the root stays put and the tip is a leaf.
        assert_eq!(g.moving_joints("train", 1e-4), 1);
        // The rig equal to the ground truth scores zero; shifted by 0.5 it scores 0.5.
        let same = g
            .compare(
                "train",
                0.0,
                &[[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 2.0, 0.0]],
                &[None, Some(0), Some(1)],
            )
            .unwrap();
        assert!(same[..3].iter().all(|d| d.abs() < 1e-9), "{same:?}");
        // Heads only: the rig's tip (0, 2, 0) is left out, so the truth's joint there is 1
        // from the nearest head: (0 + 1 / 3) / 2.
        assert!((same[3] - 1.0 / 6.0).abs() < 1e-9, "{same:?}");
        let moved = g
            .compare(
                "train",
                0.0,
                &[[0.5, 0.0, 0.0], [0.5, 1.0, 0.0], [0.5, 2.0, 0.0]],
                &[None, Some(0), Some(1)],
            )
            .unwrap();
        assert!((moved[0] - 0.5).abs() < 1e-6, "{moved:?}");
        std::fs::remove_file(p).ok();
    }

    #[test]
    fn bad_files_name_the_place() {
        let cases = [
            (r#"{"joint_names": ["a"], "parents": [0]}"#, "parents[0]"),
            (r#"{"joint_names": ["a", "b"], "parents": [-1]}"#, "parents"),
            (r#"{"joint_names": [], "parents": []}"#, "joint_names"),
            (
                r#"{"joint_names": ["a"], "parents": [-1], "splits": {"train": {"times": [0], "joint_heads": [[[0,0,0],[1,1,1]]]}}}"#,
                "splits.train.joint_heads[0]",
            ),
            (
                r#"{"joint_names": ["a"], "parents": [-1], "splits": {"train": {"times": [0, 1], "joint_heads": [[[0,0,0]]]}}}"#,
                "splits.train.joint_heads",
            ),
            (r#"{"parents": [-1]}"#, "joint_names"),
            (
                r#"{"joint_names": ["a"], "parents": [-1], "duration_s": -1}"#,
                "duration_s",
            ),
            ("{", "line 1"),
        ];
        for (i, (text, place)) in cases.iter().enumerate() {
            let p = write(&format!("bad{i}"), text);
            let e = read(&p).unwrap_err().to_string();
            assert!(e.contains(place), "case {i}: {e}");
            std::fs::remove_file(p).ok();
        }
        let missing = std::env::temp_dir().join("riggs-joints-none/joints.json");
        assert!(read(&missing)
            .unwrap_err()
            .to_string()
            .contains("riggs-joints-none"));
    }

    #[test]
    fn cesiumman_ground_truth() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../shared/data/video/cesiumman/gt/joints.json");
        if !p.exists() {
            println!("skipped: {} is absent", p.display());
            return;
        }
        let g = read(&p).unwrap();
        assert_eq!(g.names.len(), 19);
        assert_eq!(g.splits["train"].heads.len(), 100);
        assert_eq!(g.duration, Some(2.0));
        let m = g.moving_joints("train", 1e-4);
        assert!(m > 5 && m <= 19, "{m} moving joints");
    }
}
