//! Mesh sequences: a folder of OBJ or PLY frames sharing one topology, in natural
//! filename order (frame_2 before frame_10).

use super::{ply, IoError};
use crate::scene::Sequence;
use std::path::{Path, PathBuf};

/// Files in `dir` with one of `exts`, sorted so that embedded numbers compare by value.
pub fn natural_files(dir: &Path, exts: &[&str]) -> Result<Vec<PathBuf>, IoError> {
    let rd = std::fs::read_dir(dir).map_err(|e| IoError::os(dir, e))?;
    let mut files: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| exts.iter().any(|x| x.eq_ignore_ascii_case(e)))
        })
        .collect();
    files.sort_by_key(|a| natural_key(a));
    Ok(files)
}

#[derive(PartialEq, Eq, PartialOrd, Ord)]
enum Part {
    Num(u128),
    Text(String),
}

fn natural_key(p: &Path) -> Vec<Part> {
    let name = p
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut digits = false;
    for ch in name.chars() {
        if ch.is_ascii_digit() != digits && !cur.is_empty() {
            out.push(if digits {
                Part::Num(cur.parse().unwrap_or(u128::MAX))
            } else {
                Part::Text(cur.clone())
            });
            cur.clear();
        }
        digits = ch.is_ascii_digit();
        cur.push(ch);
    }
    if !cur.is_empty() {
        out.push(if digits {
            Part::Num(cur.parse().unwrap_or(u128::MAX))
        } else {
            Part::Text(cur)
        });
    }
    out
}

/// Reads one OBJ: vertices and triangulated faces (polygons fanned; `v/vt/vn` and negative indices accepted).
pub fn read_obj(path: &Path) -> Result<(Vec<[f32; 3]>, Vec<[u32; 3]>), IoError> {
    let text = std::fs::read_to_string(path).map_err(|e| IoError::os(path, e))?;
    let mut verts = Vec::new();
    let mut faces = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let place = || format!("line {}", ln + 1);
        let mut w = line.split_whitespace();
        match w.next() {
            Some("v") => {
                let mut p = [0f32; 3];
                for c in &mut p {
                    *c = w.next().and_then(|s| s.parse().ok()).ok_or_else(|| {
                        IoError::format(path, place(), "a vertex needs three numbers")
                    })?;
                }
                if p.iter().any(|v| !v.is_finite()) {
                    return Err(IoError::format(path, place(), "vertex is NaN or infinite"));
                }
                verts.push(p);
            }
            Some("f") => {
                let mut idx = Vec::new();
                for tok in w {
                    let first = tok.split('/').next().unwrap_or("");
                    let i: i64 = first.parse().map_err(|_| {
                        IoError::format(
                            path,
                            place(),
                            format!("face index {tok:?} is not a number"),
                        )
                    })?;
                    let n = verts.len() as i64;
                    let i = if i < 0 { n + i } else { i - 1 };
                    if i < 0 || i >= n {
                        return Err(IoError::format(
                            path,
                            place(),
                            format!("face index {tok} refers to a vertex that does not exist"),
                        ));
                    }
                    idx.push(i as u32);
                }
                if idx.len() < 3 {
                    return Err(IoError::format(
                        path,
                        place(),
                        "a face needs at least three vertices",
                    ));
                }
                for k in 1..idx.len() - 1 {
                    faces.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            _ => {}
        }
    }
    if verts.is_empty() {
        return Err(IoError::format(path, "file", "no vertices"));
    }
    Ok((verts, faces))
}

/// Reads one PLY mesh: vertex x, y, z and triangulated faces.
pub fn read_ply_mesh(path: &Path) -> Result<(Vec<[f32; 3]>, Vec<[u32; 3]>), IoError> {
    let elems = ply::read(path)?;
    let v = elems
        .iter()
        .find(|e| e.name == "vertex")
        .ok_or_else(|| IoError::format(path, "header", "no vertex element"))?;
    let (Some(x), Some(y), Some(z)) = (v.col("x"), v.col("y"), v.col("z")) else {
        return Err(IoError::format(
            path,
            "header",
            "vertex element lacks x, y or z",
        ));
    };
    let verts: Vec<[f32; 3]> = (0..v.count)
        .map(|i| [v.get(i, x) as f32, v.get(i, y) as f32, v.get(i, z) as f32])
        .collect();
    if let Some(i) = verts.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
        return Err(IoError::format(
            path,
            format!("vertex {i}"),
            "NaN or infinite",
        ));
    }
    let mut faces = Vec::new();
    if let Some(f) = elems.iter().find(|e| e.name == "face") {
        for (fi, l) in f.lists.iter().enumerate() {
            if l.iter().any(|&i| i as usize >= verts.len()) || l.len() < 3 {
                return Err(IoError::format(
                    path,
                    format!("face {fi}"),
                    "refers to a vertex that does not exist or has fewer than 3 corners",
                ));
            }
            for k in 1..l.len() - 1 {
                faces.push([l[0], l[k], l[k + 1]]);
            }
        }
    }
    Ok((verts, faces))
}

/// Reads a folder of OBJ or PLY frames with one topology into a sequence at `fps`.
pub fn read(dir: &Path, fps: f32) -> Result<Sequence, IoError> {
    let files = natural_files(dir, &["obj", "ply"])?;
    if files.is_empty() {
        return Err(IoError::format(dir, "folder", "no .obj or .ply frames"));
    }
    let mut frames = Vec::with_capacity(files.len());
    let mut faces0: Option<Vec<[u32; 3]>> = None;
    for f in &files {
        let is_obj = f.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj"));
        let (v, faces) = if is_obj {
            read_obj(f)?
        } else {
            read_ply_mesh(f)?
        };
        if let Some(f0) = &faces0 {
            if v.len() != frames.first().map_or(0, |x: &Vec<[f32; 3]>| x.len()) || &faces != f0 {
                return Err(IoError::format(
                    f,
                    "topology",
                    format!(
                        "{} vertices / {} faces differ from the first frame's",
                        v.len(),
                        faces.len()
                    ),
                ));
            }
        } else {
            faces0 = Some(faces);
        }
        frames.push(v);
    }
    let times = (0..frames.len()).map(|i| i as f32 / fps).collect();
    Sequence::from_frames(times, frames, faces0.unwrap_or_default())
        .map_err(|e| IoError::format(dir, "frames", e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("riggs-meshseq-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn natural_order_and_quads() {
        let d = dir("ok");
        for i in [10, 2, 1] {
            std::fs::write(
                d.join(format!("f{i}.obj")),
                format!("v {i} 0 0\nv 0 1 0\nv 0 0 1\nv 1 1 1\nf 1/1/1 2 3 -1\n"),
            )
            .unwrap();
        }
        let s = read(&d, 10.0).unwrap();
        assert_eq!(s.frames(), 3);
        assert_eq!(s.frame(2)[0][0], 10.0);
        assert_eq!(s.faces, vec![[0, 1, 2], [0, 2, 3]]);
        assert!((s.times[2] - 0.2).abs() < 1e-6);
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// A one-triangle PLY frame at height `z`.
    fn triangle_ply(path: &Path, z: f32, face: [u32; 3]) {
        let v = [0.0, 0.0, z, 1.0, 0.0, z, 0.0, 1.0, z];
        ply::write(path, &["x", "y", "z"], &v, &[face]).unwrap();
    }

    #[test]
    fn ply_frames_and_topology_mismatch() {
        let d = dir("ply");
        triangle_ply(&d.join("a1.ply"), 0.0, [0, 1, 2]);
        triangle_ply(&d.join("a2.ply"), 1.0, [0, 1, 2]);
        assert_eq!(read(&d, 24.0).unwrap().frames(), 2);
        // A folder's frames are timed by the rate: one that is not positive is refused by name.
        for fps in [0.0, -24.0, f32::NAN, f32::INFINITY] {
            let opt = super::super::LoadOptions {
                fps,
                ..Default::default()
            };
            let e = super::super::load_motion(&d, &opt).unwrap_err().to_string();
            assert!(
                e.contains("frame rate") && e.contains("not a positive number"),
                "{e}"
            );
        }
        triangle_ply(&d.join("a3.ply"), 1.0, [0, 2, 1]);
        assert!(read(&d, 24.0).unwrap_err().to_string().contains("a3.ply"));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn bad_obj_lines() {
        let d = dir("bad");
        for (text, needle) in [
            ("v 1 2\n", "line 1"),
            ("v 0 0 0\nf 1 2 9\n", "does not exist"),
            ("v nan 0 0\n", "NaN"),
            ("# empty\n", "no vertices"),
        ] {
            let p = d.join("x.obj");
            std::fs::write(&p, text).unwrap();
            let e = read_obj(&p).unwrap_err().to_string();
            assert!(e.contains("x.obj") && e.contains(needle), "{e}");
        }
        std::fs::remove_dir_all(&d).unwrap();
    }
}
