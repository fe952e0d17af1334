//! Hand-built assets for the unit tests: a cylinder bending at its middle joint.

use crate::asset::*;

/// A 2-joint cylinder (height 2 along +Y, bending about Z at y = 1) with a mesh, splats
/// (SH degree 1) and a 1 s clip moving the root and bending the second joint.
pub fn bending_cylinder() -> SkinnedAsset {
    let (rings, seg) = (9usize, 8usize);
    let mut positions = Vec::new();
    let mut joints = Vec::new();
    let mut weights = Vec::new();
    for r in 0..rings {
        let y = 2.0 * r as f32 / (rings - 1) as f32;
        let w1 = ((y - 0.7) / 0.6).clamp(0.0, 1.0);
        for s in 0..seg {
            let a = s as f32 / seg as f32 * std::f32::consts::TAU;
            positions.push([0.2 * a.cos(), y, 0.2 * a.sin()]);
            joints.extend([0u16, 1]);
            weights.extend([1.0 - w1, w1]);
        }
    }
    let mut indices = Vec::new();
    for r in 0..rings - 1 {
        for s in 0..seg {
            let (a, b) = ((r * seg + s) as u32, (r * seg + (s + 1) % seg) as u32);
            let (c, d) = (a + seg as u32, b + seg as u32);
            indices.extend([a, c, b, b, c, d]);
        }
    }
    let n = 12;
    let splats = Splats {
        positions: (0..n)
            .map(|i| [0.0, 2.0 * i as f32 / (n - 1) as f32, 0.1])
            .collect(),
        rotations: vec![[0.0, 0.0, 0.38268343, 0.9238795]; n],
        scales: vec![[0.05, 0.1, 0.02]; n],
        opacities: (0..n).map(|i| i as f32 / (n - 1) as f32).collect(),
        sh_degree: 1,
        sh: (0..n * 4)
            .map(|i| [0.1 * (i % 4) as f32, 0.5, -0.3])
            .collect(),
        influences: Influences {
            k: 2,
            joints: (0..n)
                .flat_map(|i| if i < n / 2 { [0, 1] } else { [1, 0] })
                .collect(),
            weights: (0..n).flat_map(|_| [0.75, 0.25]).collect(),
        },
    };
    let keys = 11;
    let times: Vec<f32> = (0..keys).map(|i| i as f32 / (keys - 1) as f32).collect();
    let bend = times
        .iter()
        .map(|t| {
            let h = 0.5 * std::f32::consts::FRAC_PI_2 * t;
            [0.0, 0.0, h.sin(), h.cos()]
        })
        .collect();
    let root_t = times.iter().map(|t| [0.5 * t, 0.0, 0.0]).collect();
    let mut a = SkinnedAsset {
        name: "cylinder".into(),
        joints: vec![
            Joint {
                name: "root".into(),
                parent: None,
                rest: Trs::default(),
            },
            Joint {
                name: "tip".into(),
                parent: Some(0),
                rest: Trs {
                    translation: [0.0, 1.0, 0.0],
                    ..Trs::default()
                },
            },
        ],
        inverse_binds: Vec::new(),
        mesh: Some(ProxyMesh {
            positions,
            indices,
            influences: Influences {
                k: 2,
                joints,
                weights,
            },
            ..ProxyMesh::default()
        }),
        splats: Some(splats),
        clips: vec![Clip {
            name: "bend".into(),
            channels: vec![
                Channel {
                    joint: 1,
                    times: times.clone(),
                    values: ChannelValues::Rotation(bend),
                },
                Channel {
                    joint: 0,
                    times,
                    values: ChannelValues::Translation(root_t),
                },
            ],
            morph_weights: None,
        }],
    };
    a.inverse_binds = a.inverse_binds_from_rest();
    a
}
