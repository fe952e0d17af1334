//! Checkpoints: the whole training state in one file, written atomically (temp + rename) so
//! a killed run loses at most one interval. Layout: magic `RIGGSCKP`, u32 version, u64
//! header length, a JSON header, then the f32 arrays it lists, little-endian.

use super::adam::{Adam, Group};
use super::mlp::{Mlp, MlpConfig};
use super::model::Model;
use super::nodes::{Binding, Nodes};
use super::rng::Rng;
use super::silhouette::AdaptiveWeight;
use super::train::{Groups, HullChoice, LogEntry, TrainConfig, Trainer};
use crate::io::{write_atomic, IoError};
use crate::render::{LogScales, Params};
use std::path::Path;

const MAGIC: &[u8; 8] = b"RIGGSCKP";
const VERSION: u32 = 1;
/// Largest array a checkpoint may declare (guards allocations on a corrupt file).
const MAX_ARRAY: usize = 1 << 30;

#[derive(serde::Serialize, serde::Deserialize)]
struct GroupMeta {
    name: String,
    lr: f32,
    width: usize,
    t: u32,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct Header {
    config: TrainConfig,
    iteration: usize,
    rng: u64,
    extent: f32,
    resampled: bool,
    seconds: f64,
    log: Vec<LogEntry>,
    proj: AdaptiveWeight,
    beta1: f32,
    beta2: f32,
    eps: f32,
    adam: Vec<GroupMeta>,
    groups: Groups,
    mlp: MlpConfig,
    pos_freqs: usize,
    time_freqs: usize,
    /// The initial hull (absent in checkpoints written before it was recorded).
    #[serde(default)]
    hull: Option<HullChoice>,
    /// (name, length) of each array in the order they follow the header.
    arrays: Vec<(String, usize)>,
}

fn flat3(v: &[[f32; 3]]) -> Vec<f32> {
    v.iter().flatten().copied().collect()
}

fn unflat3(v: &[f32]) -> Vec<[f32; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// Writes the trainer's state to `path` atomically.
pub fn save(tr: &Trainer, path: &Path) -> Result<(), IoError> {
    let m = &tr.model;
    let scales = match &m.gaussians.log_scales {
        LogScales::Isotropic(s) => s.clone(),
        LogScales::Anisotropic(_) => {
            return Err(IoError::format(
                path,
                "log_scales",
                "anisotropic Gaussians are not checkpointed",
            ))
        }
    };
    let mut arrays: Vec<(String, Vec<f32>)> = vec![
        ("means".into(), flat3(&m.gaussians.means)),
        ("log_scales".into(), scales),
        ("opacity".into(), m.gaussians.opacity_logits.clone()),
        ("sh".into(), flat3(&m.gaussians.sh)),
        ("node_pos".into(), flat3(&m.nodes.positions)),
        ("node_rho".into(), m.nodes.rho.clone()),
        ("node_omega".into(), m.nodes.omega.clone()),
        ("mlp".into(), m.mlp.params.clone()),
        ("grad_accum".into(), tr.grad_accum.clone()),
        (
            "grad_count".into(),
            tr.grad_count.iter().map(|&c| c as f32).collect(),
        ),
    ];
    for g in &tr.adam.groups {
        arrays.push((format!("adam_m.{}", g.name), g.m.clone()));
        arrays.push((format!("adam_v.{}", g.name), g.v.clone()));
    }
    let header = Header {
        config: tr.config.clone(),
        iteration: tr.iteration,
        rng: tr.rng.state(),
        extent: tr.extent,
        resampled: tr.resampled,
        seconds: tr.seconds,
        log: tr.log.clone(),
        proj: tr.proj.clone(),
        beta1: tr.adam.beta1,
        beta2: tr.adam.beta2,
        eps: tr.adam.eps,
        adam: tr
            .adam
            .groups
            .iter()
            .map(|g| GroupMeta {
                name: g.name.clone(),
                lr: g.lr,
                width: g.width,
                t: g.t,
            })
            .collect(),
        groups: tr.groups,
        mlp: m.mlp.config.clone(),
        pos_freqs: m.pos_freqs,
        time_freqs: m.time_freqs,
        hull: Some(tr.hull.clone()),
        arrays: arrays.iter().map(|(n, v)| (n.clone(), v.len())).collect(),
    };
    let json =
        serde_json::to_vec(&header).map_err(|e| IoError::format(path, "header", e.to_string()))?;
    let total: usize = arrays.iter().map(|a| a.1.len() * 4).sum();
    let mut bytes = Vec::with_capacity(20 + json.len() + total);
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&VERSION.to_le_bytes());
    bytes.extend_from_slice(&(json.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&json);
    for (_, a) in &arrays {
        for v in a {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    write_atomic(path, &bytes)
}

/// Reads a checkpoint written by [`save`].
pub fn load(path: &Path) -> Result<Trainer, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::os(path, e))?;
    let bad = |place: &str, problem: String| IoError::format(path, place, problem);
    if bytes.len() < 20 || &bytes[..8] != MAGIC {
        return Err(bad(
            "byte 0",
            "not a riggs checkpoint (magic RIGGSCKP missing)".into(),
        ));
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version != VERSION {
        return Err(bad(
            "byte 8",
            format!("checkpoint version {version}, this build reads {VERSION}"),
        ));
    }
    let mut hl = [0u8; 8];
    hl.copy_from_slice(&bytes[12..20]);
    let hlen = u64::from_le_bytes(hl) as usize;
    if hlen > bytes.len() - 20 {
        return Err(bad(
            "byte 12",
            format!("header length {hlen} runs past the end of the file"),
        ));
    }
    let header: Header =
        serde_json::from_slice(&bytes[20..20 + hlen]).map_err(|e| bad("header", e.to_string()))?;
    let mut off = 20 + hlen;
    let mut arrays = std::collections::HashMap::new();
    for (name, len) in &header.arrays {
        if *len > MAX_ARRAY || off + len * 4 > bytes.len() {
            return Err(bad(
                &format!("array {name}"),
                format!("{len} values run past the end of the file (truncated?)"),
            ));
        }
        let v: Vec<f32> = bytes[off..off + len * 4]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        // Training never writes one; resuming from it would spread it through the model.
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(bad(
                &format!("array {name}"),
                format!("value {i} is NaN or infinite"),
            ));
        }
        off += len * 4;
        arrays.insert(name.clone(), v);
    }
    let mut take = |name: &str| -> Result<Vec<f32>, IoError> {
        arrays
            .remove(name)
            .ok_or_else(|| bad("arrays", format!("array {name} is missing")))
    };
    let means = unflat3(&take("means")?);
    let n = means.len();
    let scales = take("log_scales")?;
    let opacity = take("opacity")?;
    let sh = unflat3(&take("sh")?);
    if scales.len() != n || opacity.len() != n || sh.len() != n {
        return Err(bad(
            "arrays",
            format!(
                "Gaussian arrays disagree: {n} means, {} scales, {} opacities, {} colours",
                scales.len(),
                opacity.len(),
                sh.len()
            ),
        ));
    }
    let node_pos = unflat3(&take("node_pos")?);
    let rho = take("node_rho")?;
    let omega = take("node_omega")?;
    if rho.len() != node_pos.len() || omega.len() != node_pos.len() || node_pos.is_empty() {
        return Err(bad("arrays", "node arrays disagree or are empty".into()));
    }
    let mlp = Mlp::from_params(header.mlp.clone(), take("mlp")?).ok_or_else(|| {
        bad(
            "array mlp",
            "parameter count does not match the MLP shape".into(),
        )
    })?;
    let grad_accum = take("grad_accum")?;
    let grad_count: Vec<u32> = take("grad_count")?.iter().map(|&c| c as u32).collect();
    if grad_accum.len() != n || grad_count.len() != n {
        return Err(bad(
            "arrays",
            "densification statistics do not match the Gaussians".into(),
        ));
    }
    let mut groups = Vec::new();
    for g in &header.adam {
        let m = take(&format!("adam_m.{}", g.name))?;
        let v = take(&format!("adam_v.{}", g.name))?;
        if m.len() != v.len() {
            return Err(bad(
                "arrays",
                format!("Adam moments of {} disagree", g.name),
            ));
        }
        groups.push(Group {
            name: g.name.clone(),
            lr: g.lr,
            width: g.width,
            m,
            v,
            t: g.t,
        });
    }
    let gi = header.groups;
    let expect = [
        (gi.means, 3 * n),
        (gi.scales, n),
        (gi.opacity, n),
        (gi.color, 3 * n),
        (gi.node_pos, 3 * node_pos.len()),
        (gi.node_rho, node_pos.len()),
        (gi.node_omega, node_pos.len()),
        (gi.mlp, mlp.num_params()),
    ];
    for (id, len) in expect {
        if groups.get(id).map(|g| g.m.len()) != Some(len) {
            return Err(bad(
                "arrays",
                format!("Adam group {id} does not match its parameters ({len})"),
            ));
        }
    }
    let mut model = Model {
        gaussians: Params {
            means,
            log_scales: LogScales::Isotropic(scales),
            rotations: vec![[1.0, 0.0, 0.0, 0.0]; n],
            opacity_logits: opacity,
            sh_degree: 0,
            sh,
        },
        nodes: Nodes {
            positions: node_pos,
            rho,
            omega,
        },
        mlp,
        pos_freqs: header.pos_freqs,
        time_freqs: header.time_freqs,
        binding: Binding {
            k: 0,
            idx: Vec::new(),
        },
        neighbours: Vec::new(),
    };
    model.rebind();
    // An older checkpoint only knows the window its settings asked for.
    let hull = header.hull.unwrap_or(HullChoice {
        times: header.config.hull_times,
        window_coverage: None,
        every_view_coverage: None,
    });
    Ok(Trainer {
        config: header.config,
        model,
        adam: Adam {
            beta1: header.beta1,
            beta2: header.beta2,
            eps: header.eps,
            groups,
        },
        groups: gi,
        iteration: header.iteration,
        rng: Rng::from_state(header.rng),
        proj: header.proj,
        extent: header.extent,
        grad_accum,
        grad_count,
        resampled: header.resampled,
        log: header.log,
        hull,
        seconds: header.seconds,
    })
}
