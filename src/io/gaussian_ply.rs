//! 3D Gaussian splatting PLY in the common INRIA layout: x, y, z, f_dc_0..2,
//! f_rest_* (channel-major), opacity (logit), scale_0..2 (log), rot_0..3 (w, x, y, z).
//! One file, or a folder of per-frame files with the same count and order.

use super::{mesh_seq::natural_files, ply, IoError};
use crate::scene::{Gaussians, Scales, Sequence};
use std::path::Path;

/// True when the PLY file's vertex element has the 3DGS colour property `f_dc_0`, so a
/// folder of PLY frames is read as Gaussians rather than as mesh frames.
pub fn is_gaussian(path: &Path) -> Result<bool, IoError> {
    Ok(ply::read(path)?
        .iter()
        .any(|e| e.name == "vertex" && e.col("f_dc_0").is_some()))
}

/// Reads one Gaussian PLY. Scales that are equal on all three axes load as isotropic.
pub fn read(path: &Path) -> Result<Gaussians, IoError> {
    let elems = ply::read(path)?;
    let v = elems
        .iter()
        .find(|e| e.name == "vertex")
        .ok_or_else(|| IoError::format(path, "header", "no vertex element"))?;
    let col = |name: &str| {
        v.col(name).ok_or_else(|| {
            IoError::format(
                path,
                "header",
                format!("no property {name}: not a 3DGS PLY"),
            )
        })
    };
    let (cx, cy, cz) = (col("x")?, col("y")?, col("z")?);
    let dc = [col("f_dc_0")?, col("f_dc_1")?, col("f_dc_2")?];
    let op = col("opacity")?;
    let sc = [col("scale_0")?, col("scale_1")?, col("scale_2")?];
    let rot = [col("rot_0")?, col("rot_1")?, col("rot_2")?, col("rot_3")?];
    let rest: Vec<usize> = (0..).map_while(|i| v.col(&format!("f_rest_{i}"))).collect();
    let degree = match rest.len() {
        0 => 0,
        9 => 1,
        24 => 2,
        45 => 3,
        n => {
            return Err(IoError::format(
                path,
                "header",
                format!("{n} f_rest properties is no SH degree (want 0, 9, 24 or 45)"),
            ))
        }
    };
    let per = (degree + 1) * (degree + 1);
    let n = v.count;
    let mut g = Gaussians {
        positions: Vec::with_capacity(n),
        scales: Scales::Isotropic(Vec::new()),
        rotations: Vec::with_capacity(n),
        opacity_logits: Vec::with_capacity(n),
        sh_degree: degree as u8,
        sh: Vec::with_capacity(n * per),
    };
    let mut scales = Vec::with_capacity(n);
    for i in 0..n {
        let f = |c: usize| v.get(i, c) as f32;
        g.positions.push([f(cx), f(cy), f(cz)]);
        scales.push([f(sc[0]), f(sc[1]), f(sc[2])]);
        let q = [f(rot[0]), f(rot[1]), f(rot[2]), f(rot[3])];
        let len = q.iter().map(|x| x * x).sum::<f32>().sqrt();
        if !(len > 1e-12) || !len.is_finite() {
            return Err(IoError::format(
                path,
                format!("vertex {i}"),
                "rotation is zero or not finite",
            ));
        }
        g.rotations.push(q.map(|x| x / len));
        g.opacity_logits.push(f(op));
        g.sh.push([f(dc[0]), f(dc[1]), f(dc[2])]);
        for k in 0..per - 1 {
            // f_rest is stored channel-major: all R coefficients, then G, then B.
            g.sh.push([f(rest[k]), f(rest[per - 1 + k]), f(rest[2 * (per - 1) + k])]);
        }
    }
    g.scales = if scales.iter().all(|s| s[0] == s[1] && s[1] == s[2]) {
        Scales::Isotropic(scales.iter().map(|s| s[0]).collect())
    } else {
        Scales::Anisotropic(scales)
    };
    g.validate()
        .map_err(|e| IoError::format(path, "values", e.to_string()))?;
    Ok(g)
}

/// Writes Gaussians in the INRIA layout (binary little endian), atomically.
pub fn write(path: &Path, g: &Gaussians) -> Result<(), IoError> {
    let per = Gaussians::coeffs_per_gaussian(g.sh_degree);
    let mut names: Vec<String> = [
        "x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2",
    ]
    .map(String::from)
    .to_vec();
    names.extend((0..3 * (per - 1)).map(|i| format!("f_rest_{i}")));
    names.extend(
        [
            "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3",
        ]
        .map(String::from),
    );
    let mut vals = Vec::with_capacity(g.len() * names.len());
    for i in 0..g.len() {
        let sh = g.sh_of(i);
        vals.extend(g.positions[i]);
        vals.extend([0.0; 3]);
        vals.extend(sh[0]);
        for c in 0..3 {
            vals.extend(sh[1..].iter().map(|s| s[c]));
        }
        vals.push(g.opacity_logits[i]);
        match &g.scales {
            Scales::Isotropic(s) => vals.extend([s[i]; 3]),
            Scales::Anisotropic(s) => vals.extend(s[i]),
        }
        vals.extend(g.rotations[i]);
    }
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    ply::write(path, &refs, &vals, &[])
}

/// Reads a folder of per-frame Gaussian PLYs (natural filename order) into the first
/// frame's Gaussians and the positions of every frame, at `fps` frames per second.
pub fn read_sequence(dir: &Path, fps: f32) -> Result<(Gaussians, Sequence), IoError> {
    let files = natural_files(dir, &["ply"])?;
    let mut first = None;
    let mut frames = Vec::with_capacity(files.len());
    for f in &files {
        let g = read(f)?;
        if let Some(g0) = &first {
            let g0: &Gaussians = g0;
            if g0.len() != g.len() {
                return Err(IoError::format(
                    f,
                    "vertex count",
                    format!("{} Gaussians, the first frame has {}", g.len(), g0.len()),
                ));
            }
        }
        frames.push(g.positions.clone());
        first.get_or_insert(g);
    }
    let times = (0..frames.len()).map(|i| i as f32 / fps).collect();
    let seq = Sequence::from_frames(times, frames, Vec::new())
        .map_err(|e| IoError::format(dir, "frames", e.to_string()))?;
    Ok((
        first.ok_or_else(|| IoError::format(dir, "folder", "no .ply frames"))?,
        seq,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(degree: u8, iso: bool) -> Gaussians {
        let n = 3;
        let per = Gaussians::coeffs_per_gaussian(degree);
        Gaussians {
            positions: (0..n).map(|i| [i as f32, 0.5, -1.0]).collect(),
            scales: if iso {
                Scales::Isotropic(vec![-2.0, -3.0, -4.0])
            } else {
                Scales::Anisotropic(vec![[-1.0, -2.0, -3.0]; 3])
            },
            rotations: vec![
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.5, 0.5, 0.5, 0.5],
            ],
            opacity_logits: vec![0.0, 2.0, -2.0],
            sh_degree: degree,
            sh: (0..n * per)
                .map(|k| [k as f32, k as f32 + 0.25, k as f32 + 0.5])
                .collect(),
        }
    }

    #[test]
    fn round_trip_every_degree() {
        let d = std::env::temp_dir().join(format!("riggs-gply-{}", std::process::id()));
        for degree in 0..=3 {
            for iso in [true, false] {
                let g = sample(degree, iso);
                let p = d.join(format!("g{degree}{iso}.ply"));
                write(&p, &g).unwrap();
                assert_eq!(read(&p).unwrap(), g);
            }
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn sequence_checks_counts() {
        let d = std::env::temp_dir().join(format!("riggs-gseq-{}", std::process::id()));
        let g = sample(0, true);
        write(&d.join("frame_2.ply"), &g).unwrap();
        write(&d.join("frame_10.ply"), &g).unwrap();
        let (_, s) = read_sequence(&d, 24.0).unwrap();
        assert_eq!(s.frames(), 2);
        let mut small = g.clone();
        small.positions.pop();
        small.rotations.pop();
        small.opacity_logits.pop();
        small.sh.pop();
        small.scales = Scales::Isotropic(vec![-2.0, -3.0]);
        write(&d.join("frame_11.ply"), &small).unwrap();
        assert!(read_sequence(&d, 24.0)
            .unwrap_err()
            .to_string()
            .contains("frame_11.ply"));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn nan_and_missing_properties_are_errors() {
        let d = std::env::temp_dir().join(format!("riggs-gbad-{}", std::process::id()));
        let mut g = sample(0, true);
        g.positions[1][0] = f32::NAN;
        let p = d.join("nan.ply");
        write(&p, &g).unwrap();
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("Gaussian 1: position is NaN"), "{e}");
        let mut g = sample(0, true);
        if let Scales::Isotropic(s) = &mut g.scales {
            s[2] = f32::INFINITY;
        }
        write(&p, &g).unwrap();
        let e = read(&p).unwrap_err().to_string();
        assert!(
            e.contains("nan.ply") && e.contains("Gaussian 2: scale"),
            "{e}"
        );
        ply::write(&d.join("plain.ply"), &["x", "y", "z"], &[0.0; 3], &[]).unwrap();
        assert!(read(&d.join("plain.ply"))
            .unwrap_err()
            .to_string()
            .contains("f_dc_0"));
        std::fs::remove_dir_all(&d).unwrap();
    }
}
