//! CPU renderer: analytic gradients against central finite differences in f64, f32
//! against f64, the camera convention, and the hard cases (finite, correct output).

mod common;

use common::{camera, one, scene, Lcg};
use glam::Vec3;
use riggs::render::{self, LogScales, Params, Real};
use riggs::scene::{Camera, Gaussians, Scales};

/// Flat mutable views of every parameter, in a fixed order.
fn flat(p: &mut Params<f64>) -> Vec<&mut f64> {
    let mut v: Vec<&mut f64> = Vec::new();
    v.extend(p.means.iter_mut().flatten());
    match &mut p.log_scales {
        LogScales::Isotropic(s) => v.extend(s.iter_mut()),
        LogScales::Anisotropic(s) => v.extend(s.iter_mut().flatten()),
    }
    v.extend(p.rotations.iter_mut().flatten());
    v.extend(p.opacity_logits.iter_mut());
    v.extend(p.sh.iter_mut().flatten());
    v
}

fn flat_values(p: &Params<f64>) -> Vec<f64> {
    let mut c = p.clone();
    flat(&mut c).into_iter().map(|v| *v).collect()
}

fn loss(p: &Params<f64>, cam: &Camera, bg: [f64; 3], wr: &[[f64; 3]], wa: &[f64]) -> f64 {
    let out = render::forward(p, cam, bg).unwrap();
    let mut s = 0.0;
    for i in 0..wa.len() {
        s += wa[i] * out.alpha[i];
        for c in 0..3 {
            s += wr[i][c] * out.rgb[i][c];
        }
    }
    s
}

fn check_gradients(p: &Params<f64>, cam: &Camera, rotations_matter: bool) {
    let bg = [0.2, 0.5, 0.9];
    let npix = (cam.width * cam.height) as usize;
    let mut r = Lcg(99);
    let wr: Vec<[f64; 3]> = (0..npix)
        .map(|_| [r.range(-1.0, 1.0), r.range(-1.0, 1.0), r.range(-1.0, 1.0)])
        .collect();
    let wa: Vec<f64> = (0..npix).map(|_| r.range(-1.0, 1.0)).collect();
    let out = render::forward(p, cam, bg).unwrap();
    assert!(
        out.stats().visible >= p.len() / 2,
        "scene mostly visible: {:?}",
        out.stats()
    );
    let g = render::backward(p, cam, &out, &wr, &wa).unwrap();
    let analytic = flat_values(&g);
    let base = flat_values(p);
    let n_rot_start = p.len() * 3
        + match &p.log_scales {
            LogScales::Isotropic(_) => p.len(),
            LogScales::Anisotropic(_) => 3 * p.len(),
        };
    let mut worst = 0.0f64;
    let mut nonzero = 0;
    for k in 0..base.len() {
        let eps = 1e-6;
        let mut pp = p.clone();
        *flat(&mut pp)[k] = base[k] + eps;
        let mut pm = p.clone();
        *flat(&mut pm)[k] = base[k] - eps;
        let fd = (loss(&pp, cam, bg, &wr, &wa) - loss(&pm, cam, bg, &wr, &wa)) / (2.0 * eps);
        let err = (fd - analytic[k]).abs() / (1e-3 + fd.abs().max(analytic[k].abs()));
        worst = worst.max(err);
        if fd.abs() > 1e-6 {
            nonzero += 1;
        }
        assert!(
            err < 1e-4,
            "parameter {k}: finite difference {fd}, analytic {}",
            analytic[k]
        );
        let is_rot = k >= n_rot_start && k < n_rot_start + 4 * p.len();
        if is_rot && !rotations_matter {
            assert_eq!(analytic[k], 0.0, "isotropic rotation gradient must be 0");
        }
    }
    assert!(
        nonzero > base.len() / 3,
        "too few parameters move the loss: {nonzero}"
    );
    eprintln!(
        "{} parameters, worst relative error {worst:.2e}",
        base.len()
    );
}

#[test]
fn isotropic_degree0_gradients_match_finite_differences() {
    check_gradients(&scene(12, false, 0, 1), &camera(40, 34), false);
}

#[test]
fn isotropic_degree1_gradients_match_finite_differences() {
    check_gradients(&scene(10, false, 1, 2), &camera(37, 29), false);
}

#[test]
fn anisotropic_degree3_gradients_match_finite_differences() {
    check_gradients(&scene(8, true, 3, 3), &camera(35, 33), true);
}

#[test]
fn clamped_jacobian_and_alpha_gradients_match_finite_differences() {
    // A wide Gaussian far off the side of the view (clamped x/z) and opaque ones (alpha clamp).
    let mut p = scene(6, true, 2, 4);
    p.means[0] = [-3.0, 0.0, 0.0];
    if let LogScales::Anisotropic(s) = &mut p.log_scales {
        s[0] = [0.3, -0.5, 0.0];
    }
    p.opacity_logits[1] = 9.0;
    p.opacity_logits[2] = 7.0;
    check_gradients(&p, &camera(32, 30), true);
}

#[test]
fn f32_matches_f64() {
    let p64 = scene(40, true, 3, 5);
    let p32: Params<f32> = p64.cast();
    let cam = camera(64, 48);
    let o64 = render::forward(&p64, &cam, [0.1, 0.2, 0.3]).unwrap();
    let o32 = render::forward(&p32, &cam, [0.1, 0.2, 0.3]).unwrap();
    for i in 0..o64.alpha.len() {
        assert!((o64.alpha[i] - o32.alpha[i] as f64).abs() < 1e-4);
        for c in 0..3 {
            assert!((o64.rgb[i][c] - o32.rgb[i][c] as f64).abs() < 1e-4);
        }
    }
    let d_rgb = vec![[1.0, -0.5, 0.25]; o64.alpha.len()];
    let d_a = vec![0.7; o64.alpha.len()];
    let d_rgb32: Vec<[f32; 3]> = d_rgb.iter().map(|v| v.map(|e| e as f32)).collect();
    let d_a32: Vec<f32> = d_a.iter().map(|&e| e as f32).collect();
    let g64 = flat_values(&render::backward(&p64, &cam, &o64, &d_rgb, &d_a).unwrap());
    let g32 = flat_values(
        &render::backward(&p32, &cam, &o32, &d_rgb32, &d_a32)
            .unwrap()
            .cast(),
    );
    let scale = g64.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for k in 0..g64.len() {
        assert!(
            (g64[k] - g32[k]).abs() < 1e-3 * scale,
            "parameter {k}: {} vs {}",
            g64[k],
            g32[k]
        );
    }
}

fn all_finite<R: Real>(o: &render::RenderOutput<R>) -> bool {
    o.rgb
        .iter()
        .flatten()
        .chain(&o.alpha)
        .chain(&o.depth)
        .all(|v| v.is_finite())
}

fn grads_finite(p: &Params<f32>, cam: &Camera, o: &render::RenderOutput<f32>) -> Params<f32> {
    let n = o.alpha.len();
    let g = render::backward(p, cam, o, &vec![[1.0, 1.0, 1.0]; n], &vec![1.0; n]).unwrap();
    let v: Vec<f64> = flat_values(&g.cast());
    assert!(
        v.iter().all(|x| x.is_finite()),
        "gradients not finite: {v:?}"
    );
    g
}

#[test]
fn camera_convention_up_is_up_and_right_is_right() {
    let cam = Camera::look_at(32, 32, 1.0, Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, Vec3::Y);
    let o = render::forward(&one([1.0, 1.0, 0.0], -2.5, 5.0), &cam, [0.0; 3]).unwrap();
    let (uv, _) = cam.project(Vec3::new(1.0, 1.0, 0.0));
    let (u, v) = (uv.x, uv.y);
    assert!(u > 16.0 && v < 16.0);
    let best = (0..o.alpha.len())
        .max_by(|&a, &b| o.alpha[a].total_cmp(&o.alpha[b]))
        .unwrap();
    assert_eq!((best % 32) as f32, u.floor());
    assert_eq!((best / 32) as f32, v.floor());
    assert!(
        (o.depth[best] - 4.0).abs() < 1e-3,
        "depth {}",
        o.depth[best]
    );
}

#[test]
fn gaussians_at_and_behind_the_camera_are_culled() {
    let cam = camera(24, 20);
    let eye = cam.position();
    let mut p = one(eye.to_array(), 0.0, 3.0);
    let behind = eye + (eye - Vec3::ZERO).normalize();
    p.means.push(behind.to_array());
    p.log_scales = LogScales::Isotropic(vec![0.0, 0.0]);
    p.rotations.push([1.0, 0.0, 0.0, 0.0]);
    p.opacity_logits.push(3.0);
    p.sh.push([1.0, 1.0, 1.0]);
    let o = render::forward(&p, &cam, [0.25, 0.5, 0.75]).unwrap();
    assert_eq!(o.stats().visible, 0);
    assert!(o.rgb.iter().all(|c| *c == [0.25, 0.5, 0.75]));
    assert!(o.alpha.iter().all(|&a| a == 0.0));
    let g = grads_finite(&p, &cam, &o);
    assert!(g.means.iter().flatten().all(|&v| v == 0.0));
}

#[test]
fn tiny_and_huge_scales_are_finite() {
    let cam = camera(40, 40);
    let (centre, _) = cam.project(Vec3::ZERO);
    // 1e-6 of the scene: a dilated point at the centre pixel.
    let tiny = one([0.0; 3], (1e-6f32).ln(), 3.0);
    let o = render::forward(&tiny, &cam, [0.0; 3]).unwrap();
    assert!(all_finite(&o));
    let c = (centre.y.floor() as usize) * 40 + centre.x.floor() as usize;
    assert!(
        o.alpha[c] > 0.3,
        "tiny Gaussian covers its pixel: {}",
        o.alpha[c]
    );
    grads_finite(&tiny, &cam, &o);
    // 1e3 of the scene: covers the whole image with its opacity.
    let huge = one([0.0; 3], (1e3f32).ln(), 0.0);
    let o = render::forward(&huge, &cam, [0.0; 3]).unwrap();
    assert!(all_finite(&o));
    assert!(
        o.alpha.iter().all(|&a| (a - 0.5).abs() < 1e-3),
        "alpha {}",
        o.alpha[0]
    );
    grads_finite(&huge, &cam, &o);
    // Overflowing scales (exp(200) in f32) are culled, not NaN.
    let inf = one([0.0; 3], 200.0, 0.0);
    let o = render::forward(&inf, &cam, [0.0; 3]).unwrap();
    assert!(all_finite(&o));
    grads_finite(&inf, &cam, &o);
}

#[test]
fn opacity_zero_and_one() {
    let cam = camera(24, 24);
    let o = render::forward(&one([0.0; 3], -1.0, -80.0), &cam, [0.5; 3]).unwrap();
    assert!(o.alpha.iter().all(|&a| a == 0.0));
    assert_eq!(o.stats().visible, 0);
    let p = one([0.0; 3], 0.0, 80.0);
    let o = render::forward(&p, &cam, [0.5; 3]).unwrap();
    let max = o.alpha.iter().cloned().fold(0.0f32, f32::max);
    assert!((max - 0.99).abs() < 1e-6, "alpha clamps at 0.99: {max}");
    let g = grads_finite(&p, &cam, &o);
    assert_eq!(g.opacity_logits[0], 0.0, "sigmoid saturated");
}

#[test]
fn degenerate_covariance_and_rotation_are_finite() {
    let cam = camera(24, 24);
    let p = Params {
        means: vec![[0.0; 3], [0.1, 0.0, 0.0]],
        log_scales: LogScales::Anisotropic(vec![[-60.0, -1.0, -1.0], [-60.0, -60.0, -60.0]]),
        rotations: vec![[0.0; 4], [0.5, 0.5, 0.5, 0.5]],
        opacity_logits: vec![2.0, 2.0],
        sh_degree: 0,
        sh: vec![[1.0; 3], [1.0; 3]],
    };
    let o = render::forward(&p, &cam, [0.0; 3]).unwrap();
    assert!(all_finite(&o));
    assert_eq!(
        o.stats().visible,
        2,
        "flat and point Gaussians still show (dilation)"
    );
    grads_finite(&p, &cam, &o);
}

#[test]
fn hundred_thousand_gaussians_in_one_tile() {
    let cam = Camera::look_at(16, 16, 0.5, Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y);
    let mut r = Lcg(7);
    let n = 100_000;
    let g = Gaussians {
        positions: (0..n)
            .map(|_| {
                [
                    r.range(-0.8, 0.8) as f32,
                    r.range(-0.8, 0.8) as f32,
                    r.range(-0.3, 0.3) as f32,
                ]
            })
            .collect(),
        scales: Scales::Isotropic(vec![-1.5; n]),
        rotations: vec![[1.0, 0.0, 0.0, 0.0]; n],
        opacity_logits: vec![0.0; n],
        sh_degree: 0,
        sh: vec![[0.5, 0.5, 0.5]; n],
    };
    let p = Params::from(&g);
    let o = render::forward(&p, &cam, [0.0; 3]).unwrap();
    assert_eq!(o.stats().intersections, n);
    assert!(
        o.alpha.iter().all(|&a| a > 0.999 && a <= 1.0),
        "alpha {:?}",
        &o.alpha[..4]
    );
    grads_finite(&p, &cam, &o);
    assert_eq!(Gaussians::from(&p), g);
}

#[test]
fn empty_scene_and_one_pixel_image() {
    let cam = camera(1, 1);
    let empty = Params::<f32> {
        means: vec![],
        log_scales: LogScales::Isotropic(vec![]),
        rotations: vec![],
        opacity_logits: vec![],
        sh_degree: 3,
        sh: vec![],
    };
    let o = render::forward(&empty, &cam, [0.1, 0.2, 0.3]).unwrap();
    assert_eq!(o.rgb, vec![[0.1, 0.2, 0.3]]);
    let g = render::backward(&empty, &cam, &o, &[[1.0; 3]], &[1.0]).unwrap();
    assert!(g.is_empty());
    let p = one([0.0; 3], -1.0, 2.0);
    let o = render::forward(&p, &cam, [0.0; 3]).unwrap();
    assert!(o.alpha[0] > 0.5 && all_finite(&o));
    grads_finite(&p, &cam, &o);
    let zero = Camera {
        width: 0,
        height: 0,
        ..camera(4, 4)
    };
    let o = render::forward(&p, &zero, [0.0; 3]).unwrap();
    assert!(o.rgb.is_empty());
}

#[test]
fn mismatched_inputs_are_errors() {
    let cam = camera(8, 8);
    let mut p = one([0.0; 3], -1.0, 2.0);
    let o = render::forward(&p, &cam, [0.0; 3]).unwrap();
    assert!(render::backward(&p, &cam, &o, &[[0.0; 3]; 3], &[0.0; 3]).is_err());
    p.sh.push([0.0; 3]);
    assert!(render::forward(&p, &cam, [0.0; 3]).is_err());
}
