//! `SkinnedAsset` -> `.usda` text: SkelRoot / Skeleton / SkelAnimation / skinned Mesh,
//! and splats as `ParticleField3DGaussianSplat` prims.
//!
//! UsdSkel does not deform particle fields, so splats always go rigid here: a tree of
//! Xforms mirrors the joint tree, each animated with its joint's local TRS (translate,
//! orient, scale; USD slerps `orient` like glTF's LINEAR rotation), and each joint's
//! splats sit under its Xform in that joint's bind-local frame (the inverse bind applied).
//! Only the first clip is written (a Skeleton has one animation source).
//! Quaternions are (w, x, y, z) in USD; bindTransforms are the inverse of glTF's IBMs;
//! glTF column-major floats are USD row-major matrices element for element.

use crate::asset::{Clip, SkinnedAsset};
use crate::check::{check, CheckError};
use crate::{as_written, ExportOptions, SplatLayout, UpAxis};
use glam::{DMat4, DQuat, DVec3};
use rayon::prelude::*;
use std::fmt::Write;

/// Writes `asset` as `.usda` text after running every check; nothing is produced on error.
/// `texture` is where the mesh material's base-colour PNG will be, relative to the file (the
/// caller writes it); without one the material has no texture, only its vertex colours.
pub fn write_usda(
    asset: &SkinnedAsset,
    opts: &ExportOptions,
    texture: Option<&str>,
) -> Result<String, CheckError> {
    check(asset)?;
    // USD has no quantised weights; float prep keeps the same top-k as the GLB.
    let a = as_written(
        asset,
        &ExportOptions {
            splats: if opts.splats == SplatLayout::None {
                SplatLayout::None
            } else {
                SplatLayout::Rigid
            },
            weight_format: crate::WeightFormat::Float,
            ..*opts
        },
    );
    let root = ident(&a.name, "Asset");
    let names = unique_idents(a.joints.iter().map(|j| j.name.as_str()));
    let mut paths: Vec<String> = Vec::with_capacity(a.joints.len());
    for (j, joint) in a.joints.iter().enumerate() {
        let p = match joint.parent {
            Some(p) => format!("{}/{}", paths[p], names[j]),
            None => names[j].clone(),
        };
        paths.push(p);
    }
    let clip = a.clips.first();
    let times = clip.map(sample_times).unwrap_or_default();
    let tcps = time_codes_per_second(&times);
    let (start, end) = match (times.first(), times.last()) {
        (Some(s), Some(e)) => (code(*s, tcps), code(*e, tcps)),
        _ => (0.0, 0.0),
    };
    let mut s = String::with_capacity(1 << 16);
    let _ = write!(
        s,
        "#usda 1.0\n(\n    defaultPrim = \"{root}\"\n    doc = \"Written by riggs\"\n    endTimeCode = {end}\n    metersPerUnit = {}\n    startTimeCode = {start}\n    timeCodesPerSecond = {tcps}\n    upAxis = \"{}\"\n)\n\n",
        opts.scale,
        if opts.up == UpAxis::Z { "Z" } else { "Y" }
    );
    let _ = writeln!(
        s,
        "def SkelRoot \"{root}\" (\n    kind = \"component\"\n)\n{{"
    );
    let tokens = token_list(&paths);

    // Skeleton.
    let _ = writeln!(s, "    def Skeleton \"Skeleton\" (\n        prepend apiSchemas = [\"SkelBindingAPI\"]\n    )\n    {{");
    let binds: Vec<DMat4> = a
        .inverse_binds
        .iter()
        .map(|ib| DMat4::from_cols_array(&ib.map(|v| v as f64)).inverse())
        .collect();
    let _ = writeln!(
        s,
        "        uniform matrix4d[] bindTransforms = [{}]",
        mats(&binds)
    );
    let _ = writeln!(s, "        uniform token[] joints = [{tokens}]");
    let rest: Vec<DMat4> = a.joints.iter().map(|j| j.rest.matrix()).collect();
    let _ = writeln!(
        s,
        "        uniform matrix4d[] restTransforms = [{}]",
        mats(&rest)
    );
    if clip.is_some() {
        let _ = writeln!(s, "        rel skel:animationSource = </{root}/Animation>");
    }
    let _ = writeln!(s, "    }}\n");

    // Animation: every joint's local TRS at the union of key times.
    let locals: Vec<Vec<crate::asset::Trs>> = match clip {
        Some(c) => times.par_iter().map(|t| a.local_at(c, *t)).collect(),
        None => Vec::new(),
    };
    if clip.is_some() {
        let _ = writeln!(s, "    def SkelAnimation \"Animation\"\n    {{");
        let _ = writeln!(s, "        uniform token[] joints = [{tokens}]");
        let sample = |s: &mut String, name: &str, f: &dyn Fn(&crate::asset::Trs, &mut String)| {
            let _ = writeln!(s, "        {name}.timeSamples = {{");
            for (t, l) in times.iter().zip(&locals) {
                let _ = write!(s, "            {}: [", code(*t, tcps));
                for (j, trs) in l.iter().enumerate() {
                    if j > 0 {
                        s.push_str(", ");
                    }
                    f(trs, s);
                }
                s.push_str("],\n");
            }
            s.push_str("        }\n");
        };
        sample(&mut s, "float3[] translations", &|l, s| {
            tuple(s, &l.translation)
        });
        sample(&mut s, "quatf[] rotations", &|l, s| {
            let r = l.rotation;
            tuple(s, &[r[3], r[0], r[1], r[2]])
        });
        sample(&mut s, "half3[] scales", &|l, s| tuple(s, &l.scale));
        let _ = writeln!(s, "    }}\n");
    }

    // Skinned mesh.
    if let Some(m) = a.mesh.as_ref().filter(|m| !m.positions.is_empty()) {
        let k = m.influences.k;
        let schemas = if m.material.is_some() {
            "\"SkelBindingAPI\", \"MaterialBindingAPI\""
        } else {
            "\"SkelBindingAPI\""
        };
        let _ = writeln!(
            s,
            "    def Mesh \"Mesh\" (\n        prepend apiSchemas = [{schemas}]\n    )\n    {{"
        );
        let (lo, hi) = bounds(&m.positions);
        let _ = writeln!(
            s,
            "        float3[] extent = [{}, {}]",
            tuple_str(&lo),
            tuple_str(&hi)
        );
        let _ = writeln!(
            s,
            "        int[] faceVertexCounts = [{}]",
            join((0..m.indices.len() / 3).map(|_| "3".to_string()))
        );
        let _ = writeln!(
            s,
            "        int[] faceVertexIndices = [{}]",
            join(m.indices.iter().map(|i| i.to_string()))
        );
        let _ = writeln!(s, "        point3f[] points = [{}]", vec3s(&m.positions));
        let _ = writeln!(
            s,
            "        matrix4d primvars:skel:geomBindTransform = {}",
            mat(&DMat4::IDENTITY)
        );
        let _ = writeln!(
            s,
            "        int[] primvars:skel:jointIndices = [{}] (\n            elementSize = {k}\n            interpolation = \"vertex\"\n        )",
            join(m.influences.joints.iter().map(|j| j.to_string()))
        );
        let _ = writeln!(
            s,
            "        float[] primvars:skel:jointWeights = [{}] (\n            elementSize = {k}\n            interpolation = \"vertex\"\n        )",
            floats(&m.influences.weights)
        );
        if !m.normals.is_empty() {
            let _ = writeln!(
                s,
                "        normal3f[] normals = [{}] (\n            interpolation = \"vertex\"\n        )",
                vec3s(&m.normals)
            );
        }
        if !m.uvs.is_empty() {
            // USD's st has its origin at the bottom left, glTF's UVs at the top left.
            let st: Vec<[f32; 2]> = m.uvs.iter().map(|t| [t[0], 1.0 - t[1]]).collect();
            let _ = writeln!(
                s,
                "        texCoord2f[] primvars:st = [{}] (\n            interpolation = \"vertex\"\n        )",
                par_tuples(&st)
            );
        }
        if !m.colors.is_empty() {
            let _ = writeln!(
                s,
                "        color3f[] primvars:displayColor = [{}] (\n            interpolation = \"vertex\"\n        )",
                vec3s(&m.colors)
            );
        }
        if let Some(mat) = &m.material {
            let name = ident(&mat.name, "Material");
            let _ = writeln!(
                s,
                "        rel material:binding = </{root}/Materials/{name}>"
            );
        }
        let _ = writeln!(s, "        rel skel:skeleton = </{root}/Skeleton>");
        let _ = writeln!(
            s,
            "        uniform token subdivisionScheme = \"none\"\n    }}\n"
        );
        if let Some(mat) = &m.material {
            material(
                &mut s,
                &root,
                mat,
                texture.filter(|_| !mat.base_color_png.is_empty()),
            );
        }
    }

    // Splats under a joint-mirroring Xform tree.
    if let Some(sp) = a.splats.as_ref().filter(|s| !s.positions.is_empty()) {
        let nj = a.joints.len();
        let mut groups = vec![Vec::new(); nj];
        for (i, j) in sp.influences.joints.iter().enumerate() {
            groups[*j as usize].push(i);
        }
        let mut children = vec![Vec::new(); nj];
        for (j, joint) in a.joints.iter().enumerate() {
            if let Some(p) = joint.parent {
                children[p].push(j);
            }
        }
        // Joints with splats in their subtree.
        let mut needed = groups.iter().map(|g| !g.is_empty()).collect::<Vec<_>>();
        for j in (0..nj).rev() {
            if let Some(p) = a.joints[j].parent {
                if needed[j] {
                    needed[p] = true;
                }
            }
        }
        let _ = writeln!(s, "    def Scope \"Splats\"\n    {{");
        let ctx = SplatCtx {
            a: &a,
            names: &names,
            groups: &groups,
            children: &children,
            needed: &needed,
            times: &times,
            locals: &locals,
            tcps,
        };
        for (j, joint) in a.joints.iter().enumerate() {
            if joint.parent.is_none() && needed[j] {
                splat_xform(&mut s, &ctx, j, 2);
            }
        }
        let _ = writeln!(s, "    }}");
    }
    s.push_str("}\n");
    Ok(s)
}

/// A UsdPreviewSurface material under `/{root}/Materials`: diffuse colour from the texture
/// (read through the mesh's `st`) or from the vertex colours.
fn material(s: &mut String, root: &str, m: &crate::asset::Material, texture: Option<&str>) {
    let name = ident(&m.name, "Material");
    let base = format!("/{root}/Materials/{name}");
    let _ = writeln!(s, "    def Scope \"Materials\"\n    {{");
    let _ = writeln!(s, "        def Material \"{name}\"\n        {{");
    let _ = writeln!(
        s,
        "            token outputs:surface.connect = <{base}/Surface.outputs:surface>"
    );
    let _ = writeln!(s, "            def Shader \"Surface\"\n            {{\n                uniform token info:id = \"UsdPreviewSurface\"");
    match texture {
        Some(_) => {
            let _ = writeln!(
                s,
                "                color3f inputs:diffuseColor.connect = <{base}/BaseColor.outputs:rgb>"
            );
        }
        None => {
            let _ = writeln!(
                s,
                "                color3f inputs:diffuseColor.connect = <{base}/VertexColor.outputs:result>"
            );
        }
    }
    let _ = writeln!(s, "                float inputs:metallic = {}", m.metallic);
    let _ = writeln!(
        s,
        "                float inputs:roughness = {}",
        m.roughness
    );
    let _ = writeln!(s, "                token outputs:surface\n            }}");
    match texture {
        Some(file) => {
            let _ = writeln!(s, "            def Shader \"BaseColor\"\n            {{\n                uniform token info:id = \"UsdUVTexture\"");
            let _ = writeln!(s, "                asset inputs:file = @{file}@");
            let _ = writeln!(
                s,
                "                float2 inputs:st.connect = <{base}/St.outputs:result>"
            );
            let _ = writeln!(s, "                token inputs:sourceColorSpace = \"sRGB\"\n                token inputs:wrapS = \"clamp\"\n                token inputs:wrapT = \"clamp\"\n                float3 outputs:rgb\n            }}");
            let _ = writeln!(s, "            def Shader \"St\"\n            {{\n                uniform token info:id = \"UsdPrimvarReader_float2\"\n                string inputs:varname = \"st\"\n                float2 outputs:result\n            }}");
        }
        None => {
            let _ = writeln!(s, "            def Shader \"VertexColor\"\n            {{\n                uniform token info:id = \"UsdPrimvarReader_float3\"\n                string inputs:varname = \"displayColor\"\n                float3 outputs:result\n            }}");
        }
    }
    let _ = writeln!(s, "        }}\n    }}\n");
}

struct SplatCtx<'a> {
    a: &'a SkinnedAsset,
    names: &'a [String],
    groups: &'a [Vec<usize>],
    children: &'a [Vec<usize>],
    needed: &'a [bool],
    times: &'a [f32],
    locals: &'a [Vec<crate::asset::Trs>],
    tcps: f64,
}

fn splat_xform(s: &mut String, c: &SplatCtx, j: usize, depth: usize) {
    let pad = "    ".repeat(depth);
    let rest = c.a.joints[j].rest;
    let _ = writeln!(s, "{pad}def Xform \"{}\"\n{pad}{{", c.names[j]);
    let ops: [(&str, &dyn Fn(&crate::asset::Trs) -> String); 3] = [
        ("float3 xformOp:translate", &|l| tuple_str(&l.translation)),
        ("quatf xformOp:orient", &|l| {
            tuple_str(&[l.rotation[3], l.rotation[0], l.rotation[1], l.rotation[2]])
        }),
        ("float3 xformOp:scale", &|l| tuple_str(&l.scale)),
    ];
    for (name, f) in ops {
        let _ = writeln!(s, "{pad}    {name} = {}", f(&rest));
        if !c.times.is_empty() {
            let _ = writeln!(s, "{pad}    {}.timeSamples = {{", name);
            for (t, l) in c.times.iter().zip(c.locals) {
                let _ = writeln!(s, "{pad}        {}: {},", code(*t, c.tcps), f(&l[j]));
            }
            let _ = writeln!(s, "{pad}    }}");
        }
    }
    let _ = writeln!(s, "{pad}    uniform token[] xformOpOrder = [\"xformOp:translate\", \"xformOp:orient\", \"xformOp:scale\"]");
    let idx = &c.groups[j];
    if let Some(sp) = c.a.splats.as_ref().filter(|_| !idx.is_empty()) {
        let ib = DMat4::from_cols_array(&c.a.inverse_binds[j].map(|v| v as f64));
        let (ib_scale, ib_rot, _) = ib.to_scale_rotation_translation();
        let pos: Vec<[f32; 3]> = idx
            .iter()
            .map(|&i| f3(ib.transform_point3(d3(sp.positions[i]))))
            .collect();
        let rot: Vec<[f32; 4]> = idx
            .iter()
            .map(|&i| {
                let r = sp.rotations[i];
                let q = (ib_rot
                    * DQuat::from_xyzw(r[0] as f64, r[1] as f64, r[2] as f64, r[3] as f64))
                .normalize();
                [q.w as f32, q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        let scl: Vec<[f32; 3]> = idx
            .iter()
            .map(|&i| {
                let v = sp.scales[i];
                [
                    (v[0] as f64 * ib_scale.x) as f32,
                    (v[1] as f64 * ib_scale.y) as f32,
                    (v[2] as f64 * ib_scale.z) as f32,
                ]
            })
            .collect();
        let op: Vec<f32> = idx.iter().map(|&i| sp.opacities[i]).collect();
        let cnt = (sp.sh_degree as usize + 1).pow(2);
        let sh: Vec<[f32; 3]> = idx
            .iter()
            .flat_map(|&i| sp.sh[i * cnt..(i + 1) * cnt].iter().copied())
            .collect();
        let (lo, hi) = bounds(&pos);
        let _ = writeln!(
            s,
            "{pad}    def ParticleField3DGaussianSplat \"splats\"\n{pad}    {{"
        );
        let _ = writeln!(
            s,
            "{pad}        float3[] extent = [{}, {}]",
            tuple_str(&lo),
            tuple_str(&hi)
        );
        let _ = writeln!(s, "{pad}        point3f[] positions = [{}]", vec3s(&pos));
        let _ = writeln!(s, "{pad}        quatf[] orientations = [{}]", vec4s(&rot));
        let _ = writeln!(s, "{pad}        float3[] scales = [{}]", vec3s(&scl));
        let _ = writeln!(s, "{pad}        float[] opacities = [{}]", floats(&op));
        let _ = writeln!(
            s,
            "{pad}        uniform int radiance:sphericalHarmonicsDegree = {}",
            sp.sh_degree
        );
        let _ = writeln!(
            s,
            "{pad}        float3[] radiance:sphericalHarmonicsCoefficients = [{}]",
            vec3s(&sh)
        );
        let _ = writeln!(s, "{pad}    }}");
    }
    for &ch in &c.children[j] {
        if c.needed[ch] {
            splat_xform(s, c, ch, depth + 1);
        }
    }
    let _ = writeln!(s, "{pad}}}");
}

/// Sorted union of the key times of every channel (and morph weights) of `clip`.
pub fn sample_times(clip: &Clip) -> Vec<f32> {
    let mut t: Vec<f32> = clip
        .channels
        .iter()
        .flat_map(|c| c.times.iter().copied())
        .chain(
            clip.morph_weights
                .iter()
                .flat_map(|m| m.times.iter().copied()),
        )
        .collect();
    t.sort_by(f32::total_cmp);
    t.dedup();
    t
}

/// The time code of `t` seconds, snapped to an integer frame when only f32 rounding
/// separates it from one.
fn code(t: f32, tcps: f64) -> f64 {
    let c = t as f64 * tcps;
    if (c - c.round()).abs() <= 4.0 * f32::EPSILON as f64 * c.abs().max(1.0) {
        c.round()
    } else {
        c
    }
}

/// Frames per second suggested by the key spacing (the rounded inverse of the median
/// step, 24 without steps); time codes may be fractional so any value is exact.
fn time_codes_per_second(times: &[f32]) -> f64 {
    let mut d: Vec<f64> = times.windows(2).map(|w| (w[1] - w[0]) as f64).collect();
    if d.is_empty() {
        return 24.0;
    }
    d.sort_by(f64::total_cmp);
    (1.0 / d[d.len() / 2]).round().clamp(1.0, 1000.0)
}

/// A valid USD identifier from a name (non-identifier characters -> `_`).
fn ident(name: &str, fallback: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() {
        s = fallback.into();
    }
    if s.starts_with(|c: char| c.is_ascii_digit()) {
        s.insert(0, '_');
    }
    s
}

/// Identifiers for all names, made unique with a numeric suffix where sanitising collides.
fn unique_idents<'a>(names: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut seen = std::collections::HashSet::new();
    names
        .enumerate()
        .map(|(i, n)| {
            let mut id = ident(n, "joint");
            if !seen.insert(id.clone()) {
                id = format!("{id}_{i}");
                seen.insert(id.clone());
            }
            id
        })
        .collect()
}

fn token_list(paths: &[String]) -> String {
    join(paths.iter().map(|p| format!("\"{p}\"")))
}

fn join(items: impl Iterator<Item = String>) -> String {
    items.collect::<Vec<_>>().join(", ")
}

/// Shortest text that reads back as exactly `v` (zmij, the formatter serde_json uses:
/// several times faster than `Display` for floats, which dominates the splat arrays).
fn num(s: &mut String, v: f32) {
    let mut b = zmij::Buffer::new();
    s.push_str(b.format(v));
}

fn tuple(s: &mut String, v: &[f32]) {
    s.push('(');
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        num(s, *x);
    }
    s.push(')');
}

fn tuple_str(v: &[f32]) -> String {
    let mut s = String::new();
    tuple(&mut s, v);
    s
}

/// Formats many tuples in parallel chunks (the splat arrays are the bulk of the file).
fn par_tuples<const N: usize>(v: &[[f32; N]]) -> String {
    let parts: Vec<String> = v
        .par_chunks(4096)
        .map(|c| {
            let mut s = String::with_capacity(c.len() * N * 12);
            for (i, x) in c.iter().enumerate() {
                if i > 0 {
                    s.push_str(", ");
                }
                tuple(&mut s, x);
            }
            s
        })
        .collect();
    parts.join(", ")
}

fn vec3s(v: &[[f32; 3]]) -> String {
    par_tuples(v)
}

fn vec4s(v: &[[f32; 4]]) -> String {
    par_tuples(v)
}

fn floats(v: &[f32]) -> String {
    let parts: Vec<String> = v
        .par_chunks(8192)
        .map(|c| {
            let mut s = String::with_capacity(c.len() * 12);
            for (i, x) in c.iter().enumerate() {
                if i > 0 {
                    s.push_str(", ");
                }
                num(&mut s, *x);
            }
            s
        })
        .collect();
    parts.join(", ")
}

/// USD matrix text: rows are glTF's columns, so the column-major array is written in order.
fn mat(m: &DMat4) -> String {
    let c = m.to_cols_array();
    let mut s = String::from("(");
    for r in 0..4 {
        if r > 0 {
            s.push_str(", ");
        }
        s.push('(');
        for k in 0..4 {
            if k > 0 {
                s.push_str(", ");
            }
            let _ = write!(s, "{}", c[r * 4 + k]);
        }
        s.push(')');
    }
    s.push(')');
    s
}

fn mats(m: &[DMat4]) -> String {
    join(m.iter().map(mat))
}

fn bounds(p: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for v in p {
        for a in 0..3 {
            lo[a] = lo[a].min(v[a]);
            hi[a] = hi[a].max(v[a]);
        }
    }
    (lo, hi)
}

fn d3(v: [f32; 3]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

fn f3(v: DVec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::bending_cylinder;

    #[test]
    fn stage_has_metadata_skeleton_and_binding() {
        let u = write_usda(&bending_cylinder(), &ExportOptions::default(), None).unwrap();
        for needle in [
            "defaultPrim = \"cylinder\"",
            "upAxis = \"Y\"",
            "metersPerUnit = 1",
            "timeCodesPerSecond = 10",
            "startTimeCode = 0",
            "endTimeCode = 10",
            "def SkelRoot \"cylinder\"",
            "uniform token[] joints = [\"root\", \"root/tip\"]",
            "rel skel:animationSource = </cylinder/Animation>",
            "elementSize = 4",
            "rel skel:skeleton = </cylinder/Skeleton>",
            "def ParticleField3DGaussianSplat \"splats\"",
            "uniform int radiance:sphericalHarmonicsDegree = 1",
        ] {
            assert!(u.contains(needle), "missing {needle}");
        }
    }

    #[test]
    fn bind_transforms_invert_the_ibms_and_quats_are_wxyz() {
        let mut a = bending_cylinder();
        a.joints[1].rest.translation = [0.0, 1.0, 0.0];
        let u = write_usda(&a, &ExportOptions::default(), None).unwrap();
        // Joint 1's bind has its translation in the last row: (0, 1, 0, 1).
        assert!(u.contains("((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 1, 0, 1))"));
        // First rotation sample of the tip is identity, written (w, x, y, z) = (1, 0, 0, 0).
        let rot = u.split("quatf[] rotations.timeSamples").nth(1).unwrap();
        assert!(rot
            .trim_start()
            .starts_with("= {\n            0: [(1.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)]"));
    }

    #[test]
    fn z_up_and_scale_go_into_stage_metadata() {
        let o = ExportOptions {
            up: UpAxis::Z,
            scale: 0.01,
            ..Default::default()
        };
        let u = write_usda(&bending_cylinder(), &o, None).unwrap();
        assert!(u.contains("upAxis = \"Z\"") && u.contains("metersPerUnit = 0.01"));
    }

    #[test]
    fn identifiers_are_sanitised_and_unique() {
        let ids = unique_idents(["a b", "a_b", "3x", ""].into_iter());
        assert_eq!(ids, vec!["a_b", "a_b_1", "_3x", "joint"]);
    }

    #[test]
    fn a_failed_check_writes_nothing() {
        let mut a = bending_cylinder();
        a.mesh.as_mut().unwrap().influences.weights[0] = -1.0;
        assert!(write_usda(&a, &ExportOptions::default(), None).is_err());
    }
}
