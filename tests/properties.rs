//! Property tests of the export path on seeded random rigs: random joint trees at scales
//! 1e-4 to 1e4, rotation keys with random signs and turns up to nearly 180 degrees between
//! keys, sliding joints, and weights that do not sum to one. Each rig is written as GLB and
//! read back by riggs' reader, and the file must reproduce the motion as written (within f32
//! rounding of the scene's size) at the keys and between them.

#[path = "common/lcg.rs"]
mod lcg;

use glam::{DQuat, DVec3};
use lcg::Lcg;
use riggs_exporters::{
    as_written, write_glb, Channel, ChannelValues, Clip, ExportOptions, Influences, Joint,
    ProxyMesh, SkinnedAsset, Trs,
};

/// A random unit quaternion (uniform on the sphere of rotations).
fn random_quat(r: &mut Lcg) -> DQuat {
    let (u1, u2, u3) = (r.next(), r.next(), r.next());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    DQuat::from_xyzw(
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
        b * (tau * u3).cos(),
    )
}

fn arr(q: DQuat) -> [f32; 4] {
    [q.x as f32, q.y as f32, q.z as f32, q.w as f32]
}

/// A random rig of scene size `scale`: a tree of 1-10 joints, a mesh of points near them
/// with 1-6 influences each (summing to one, or anywhere in 0.3..3 unless `normalised`), and one clip whose rotation keys turn
/// by up to `max_turn` radians between keys with random signs, plus a sliding joint.
fn random_rig(seed: u64, scale: f64, max_turn: f64, normalised: bool) -> SkinnedAsset {
    let mut r = Lcg(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    let n = 1 + (r.next() * 10.0) as usize;
    let joints: Vec<Joint> = (0..n)
        .map(|j| Joint {
            name: format!("j{j}"),
            parent: (j > 0).then(|| (r.next() * j as f64) as usize),
            rest: Trs {
                translation: [0, 1, 2].map(|_| (scale * r.range(-0.5, 0.5)) as f32),
                rotation: arr(random_quat(&mut r)),
                scale: [1.0; 3],
            },
        })
        .collect();
    let mut a = SkinnedAsset {
        name: format!("rig{seed}"),
        joints,
        ..Default::default()
    };
    a.inverse_binds = a.inverse_binds_from_rest();
    let rest = a.rest_world();
    let verts = 30;
    let k = 1 + (r.next() * 6.0) as usize;
    let mut positions = Vec::new();
    let mut inf = Influences {
        k,
        joints: Vec::new(),
        weights: Vec::new(),
    };
    for _ in 0..verts {
        let j = (r.next() * n as f64) as usize;
        let c = rest[j].w_axis.truncate();
        let p = c + DVec3::new(r.range(-0.2, 0.2), r.range(-0.2, 0.2), r.range(-0.2, 0.2)) * scale;
        positions.push(p.as_vec3().to_array());
        let total = if normalised { 1.0 } else { r.range(0.3, 3.0) };
        let raw: Vec<f64> = (0..k).map(|_| r.range(0.05, 1.0)).collect();
        let sum: f64 = raw.iter().sum();
        for (s, w) in raw.iter().enumerate() {
            inf.joints.push(((j + s) % n) as u16);
            inf.weights.push((w / sum * total) as f32);
        }
    }
    let indices = (0..verts as u32 - 2)
        .flat_map(|i| [i, i + 1, i + 2])
        .collect();
    a.mesh = Some(ProxyMesh {
        positions,
        indices,
        influences: inf,
        ..Default::default()
    });
    let keys = 2 + (r.next() * 6.0) as usize;
    let times: Vec<f32> = (0..keys).map(|i| i as f32 * 0.25).collect();
    let mut channels = Vec::new();
    for j in 0..n {
        let mut q = random_quat(&mut r);
        let values = (0..keys)
            .map(|_| {
                let axis = random_quat(&mut r) * DVec3::X;
                q = DQuat::from_axis_angle(axis, r.range(0.0, max_turn)) * q;
                // Either sign is the same rotation; the writer must not take the long way.
                arr(if r.next() < 0.5 { -q } else { q })
            })
            .collect();
        channels.push(Channel {
            joint: j,
            times: times.clone(),
            values: ChannelValues::Rotation(values),
        });
    }
    let slide = (r.next() * n as f64) as usize;
    let t0 = a.joints[slide].rest.translation;
    channels.push(Channel {
        joint: slide,
        times: times.clone(),
        values: ChannelValues::Translation(
            (0..keys)
                .map(|i| {
                    let d = (scale * 0.1 * i as f64) as f32;
                    [t0[0] + d, t0[1], t0[2] - d]
                })
                .collect(),
        ),
    });
    a.clips = vec![Clip {
        name: "motion".into(),
        channels,
        morph_weights: None,
    }];
    a
}

/// Times at every key and halfway between keys.
fn sample_times(clip: &Clip) -> Vec<f32> {
    let (lo, hi) = clip.range().unwrap();
    let n = ((hi - lo) / 0.125).round() as usize;
    (0..=n).map(|i| lo + i as f32 * 0.125).collect()
}

/// The worst distance between two point lists.
fn worst(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(p, q)| (DVec3::from(p.map(f64::from)) - DVec3::from(q.map(f64::from))).length())
        .fold(0.0, f64::max)
}

#[test]
fn random_rigs_survive_the_glb_round_trip_at_every_scale() {
    let dir = std::env::temp_dir().join(format!("riggs-props-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let opts = ExportOptions::default();
    for (i, scale) in [1e-4, 1e-2, 1.0, 1e2, 1e4].into_iter().enumerate() {
        for seed in 0..12u64 {
            let a = random_rig(seed * 7 + i as u64, scale, 3.1, true);
            let want = as_written(&a, &opts);
            let p = dir.join(format!("r{i}-{seed}.glb"));
            std::fs::write(&p, write_glb(&a, &opts).unwrap()).unwrap();
            let back = riggs::io::gltf::read(&p).unwrap().asset;
            std::fs::remove_file(&p).unwrap();
            assert_eq!(
                back.joints.len(),
                a.joints.len(),
                "seed {seed} scale {scale}"
            );
            let clip = &want.clips[0];
            let back_clip = &back.clips[0];
            // f32 positions of a tree up to ten joints deep, each a few `scale`s long.
            let tol = 2e-5 * scale;
            for t in sample_times(clip) {
                let e = worst(
                    &want.skinned_mesh(clip, t),
                    &back.skinned_mesh(back_clip, t),
                );
                assert!(
                    e <= tol,
                    "seed {seed}, scale {scale}, t {t}: mesh off by {e:e} (tolerance {tol:e})"
                );
                let joints = |x: &SkinnedAsset, c: &Clip| -> Vec<[f32; 3]> {
                    let world = x.world_at(c, t);
                    let mut v: Vec<(String, [f32; 3])> = x
                        .joints
                        .iter()
                        .zip(world)
                        .map(|(j, m)| (j.name.clone(), m.w_axis.truncate().as_vec3().to_array()))
                        .collect();
                    v.sort_by(|p, q| p.0.cmp(&q.0));
                    v.into_iter().map(|x| x.1).collect()
                };
                let e = worst(&joints(&want, clip), &joints(&back, back_clip));
                assert!(
                    e <= tol,
                    "seed {seed}, scale {scale}, t {t}: joints off by {e:e}"
                );
            }
        }
    }
    let _ = std::fs::remove_dir(&dir);
}

#[test]
fn weights_that_do_not_sum_to_one_are_refused_or_normalised() {
    // The writer refuses them (a file whose weights do not sum to one skins differently in
    // every engine); dropping influences past the kept four renormalises the rest.
    let a = random_rig(3, 1.0, 1.0, false);
    let raw = &a.mesh.as_ref().unwrap().influences;
    assert!(raw
        .weights
        .chunks(raw.k)
        .any(|v| (v.iter().sum::<f32>() - 1.0).abs() > 0.2));
    let err = write_glb(&a, &ExportOptions::default()).unwrap_err();
    assert!(err.to_string().contains("sum"), "{err}");
    let mut six = random_rig(5, 1.0, 1.0, true);
    six.mesh.as_mut().unwrap().influences.k = 6;
    let m = six.mesh.as_mut().unwrap();
    m.influences.joints = (0..m.positions.len() * 6)
        .map(|i| (i % 6 % six.joints.len()) as u16)
        .collect();
    m.influences.weights = vec![1.0 / 6.0; m.positions.len() * 6];
    let w = as_written(&six, &ExportOptions::default());
    let inf = &w.mesh.as_ref().unwrap().influences;
    for v in inf.weights.chunks(inf.k) {
        let s: f32 = v.iter().sum();
        assert!((s - 1.0).abs() < 1e-6, "weights {v:?} sum to {s}");
    }
}

#[test]
fn rotations_between_keys_take_the_short_way_even_near_a_half_turn() {
    // Keys 179 degrees apart with opposite signs: halfway is 89.5 degrees from either.
    for seed in 0..50u64 {
        let mut r = Lcg(seed + 1);
        let q0 = random_quat(&mut r);
        let axis = random_quat(&mut r) * DVec3::Z;
        let turn = 179f64.to_radians();
        let q1 = DQuat::from_axis_angle(axis, turn) * q0;
        let mut a = random_rig(seed, 1.0, 0.1, true);
        a.clips[0].channels = vec![Channel {
            joint: 0,
            times: vec![0.0, 1.0],
            values: ChannelValues::Rotation(vec![arr(q0), arr(-q1)]),
        }];
        let w = as_written(&a, &ExportOptions::default());
        let mid = w.local_at(&w.clips[0], 0.5)[0].rotation;
        let mid = DQuat::from_xyzw(mid[0] as f64, mid[1] as f64, mid[2] as f64, mid[3] as f64);
        let half = mid.angle_between(q0);
        assert!(
            (half - 0.5 * turn).abs() < 1e-4,
            "seed {seed}: halfway is {:.3} degrees from the first key",
            half.to_degrees()
        );
    }
}
