//! Clips sampled into frames: frame counts and times, the ground truth of one clip, and
//! the clip picker.

use crate::scene::{GroundTruth, Sequence, Skeleton, SparseWeights};
use glam::DMat4;
use riggs_exporters::{Clip, SkinnedAsset};

/// Most frames one clip is sampled into.
pub const MAX_SAMPLED_FRAMES: usize = 1_000_000;
/// Most f32 values (vertices, joint positions and matrices over all frames) one sampled
/// ground truth may hold: 2 GiB, so a long clip of a big mesh is refused before allocating.
const MAX_SAMPLED_VALUES: usize = 1 << 29;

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
