"""`riggs export` checked by readers that are not riggs: the Khronos glTF-Validator,
three.js (GLTFLoader + AnimationMixer), usd-core (UsdSkel skinning, UsdValidation) and
trimesh, on the shared glTF assets (round trip) and on a hand-written Gaussian rig
(KHR_gaussian_splatting splats, rigid and skinned)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import TOOLS_DIR, run_riggs, three_skin

sys.path.insert(0, str(TOOLS_DIR))
from validate_run import usd_errors  # noqa: E402  (tools/ is not a package)

ASSETS = ["CesiumMan.glb", "RiggedFigure.glb", "RiggedSimple.glb", "SimpleSkin.gltf"]


def validate_gltf(path: Path) -> dict:
    """Runs tools/gltf_validate.mjs; a thrown validator (exit 2) fails the test."""
    node = shutil.which("node")
    if node is None or not (TOOLS_DIR / "node_modules" / "gltf-validator").is_dir():
        pytest.fail("node or tools/node_modules/gltf-validator missing: run `bash tools/setup.sh`")
    proc = subprocess.run([node, str(TOOLS_DIR / "gltf_validate.mjs"), str(path), "--json"], capture_output=True, text=True, timeout=300)
    if proc.returncode == 2:
        pytest.fail(f"glTF validator threw on {path}:\n{proc.stderr}")
    return json.loads(proc.stdout)


def export(src: Path, out: Path, *extra, times=(0.0,)) -> tuple[dict, dict]:
    """Exports `src` to out.glb/out.usda with a skinning dump at `times`; returns (report, dump)."""
    dump = out.with_suffix(".dump.json")
    proc = run_riggs(
        "export", src, "--glb", out.with_suffix(".glb"), "--usd", out.with_suffix(".usda"),
        "--json", "--dump-skinned", ",".join(repr(float(t)) for t in times), "--dump-out", dump, *extra,
    )
    report = json.loads(proc.stdout)
    d = json.loads(dump.read_text())
    d["mesh"] = np.asarray(d["mesh"], dtype=np.float64).reshape(len(d["times"]), -1, 3)
    d["splats"] = np.asarray(d["splats"], dtype=np.float64).reshape(len(d["times"]), -1, 3)
    return report, d


def usd_skinned_points(usda: Path, times_s) -> np.ndarray:
    """UsdSkel's own skinning of the stage's Mesh at times in seconds, (T, V, 3)."""
    from pxr import Usd, UsdSkel, UsdGeom

    stage = Usd.Stage.Open(str(usda))
    tcps = stage.GetTimeCodesPerSecond()
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetDefaultPrim())
    cache.Populate(root, Usd.TraverseInstanceProxies())
    bindings = cache.ComputeSkelBindings(root, Usd.TraverseInstanceProxies())
    assert len(bindings) == 1
    binding = bindings[0]
    skel_query = cache.GetSkelQuery(binding.GetSkeleton())
    (skinning_query,) = binding.GetSkinningTargets()
    mesh = UsdGeom.Mesh(skinning_query.GetPrim())
    out = []
    for t in times_s:
        tc = Usd.TimeCode(t * tcps)
        xf = skel_query.ComputeSkinningTransforms(tc)
        pts = mesh.GetPointsAttr().Get(tc)
        pts = np.asarray(pts, dtype=np.float64)
        from pxr import Vt

        arr = Vt.Vec3fArray.FromNumpy(pts.astype(np.float32))
        ok = skinning_query.ComputeSkinnedPoints(xf, arr, tc)
        assert ok, "ComputeSkinnedPoints failed"
        out.append(np.asarray(arr, dtype=np.float64))
    return np.stack(out)


def diagonal(points: np.ndarray) -> float:
    p = points.reshape(-1, 3)
    return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))


@pytest.fixture(scope="module")
def exported(shared, tmp_path_factory):
    """Each shared asset re-exported losslessly (--key-tolerance 0), with three.js and riggs
    skinning of both the original and the export at 5 times over the clip."""
    out = {}
    base = tmp_path_factory.mktemp("export")
    for name in ASSETS:
        src = shared / "data" / "gltf" / name
        stem = base / Path(name).stem
        glb = stem.with_suffix(".glb")
        orig = three_skin(src, [0.0], base / f"{name}.probe.json")
        duration = orig["clip"]["duration"] if orig["clip"] else 0.0
        times = [float(t) for t in np.linspace(0.0, duration, 5)]
        report, dump = export(src, stem, "--key-tolerance", "0", times=times)
        out[name] = dict(src=src, glb=glb, usda=stem.with_suffix(".usda"), report=report, dump=dump, times=times,
                         three_orig=three_skin(src, times, base / f"{name}.orig.json"),
                         three_new=three_skin(glb, times, base / f"{name}.new.json"))
    return out


def stacked(three: dict) -> np.ndarray:
    return np.concatenate([m["positions"] for m in three["meshes"]], axis=1)


@pytest.mark.parametrize("name", ASSETS)
def test_validator_reports_nothing(exported, name):
    r = validate_gltf(exported[name]["glb"])
    assert (r["errors"], r["warnings"]) == (0, 0), r["messages"]


@pytest.mark.parametrize("name", ASSETS)
def test_round_trip_keeps_deformation_in_three_js(exported, name):
    e = exported[name]
    a, b = stacked(e["three_orig"]), stacked(e["three_new"])
    assert a.shape == b.shape
    d = diagonal(a)
    err = np.linalg.norm(a - b, axis=-1).max()
    assert err <= 1e-5 * d, f"{name}: three.js original vs re-export differ by {err / d:.2e} of the diagonal"


@pytest.mark.parametrize("name", ASSETS)
def test_three_js_matches_riggs_skinning(exported, name):
    e = exported[name]
    ours, theirs = e["dump"]["mesh"], stacked(e["three_new"])
    d = diagonal(ours)
    err = np.linalg.norm(ours - theirs, axis=-1).max()
    assert err <= 1e-4 * d, f"{name}: three.js vs riggs skinning differ by {err / d:.2e} of the diagonal"


@pytest.mark.parametrize("name", ASSETS)
def test_usd_skinning_matches_riggs(exported, name):
    e = exported[name]
    usd = usd_skinned_points(e["usda"], e["times"])
    ours = e["dump"]["mesh"]
    d = diagonal(ours)
    err = np.linalg.norm(usd - ours, axis=-1).max()
    assert err <= 1e-4 * d, f"{name}: UsdSkel vs riggs skinning differ by {err / d:.2e} of the diagonal"


@pytest.mark.parametrize("name", ASSETS)
def test_usd_validates_and_weights_are_normalised(exported, name):
    from pxr import Usd, UsdGeom, UsdSkel

    usda = exported[name]["usda"]
    assert usd_errors(usda) == []
    stage = Usd.Stage.Open(str(usda))
    assert UsdGeom.GetStageUpAxis(stage) == "Y"
    assert stage.GetMetadata("metersPerUnit") == 1.0
    assert stage.GetDefaultPrim().IsValid()
    mesh = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    api = UsdSkel.BindingAPI(mesh)
    w = api.GetJointWeightsPrimvar()
    k = w.GetElementSize()
    assert k == api.GetJointIndicesPrimvar().GetElementSize() and k % 4 == 0
    weights = np.asarray(w.Get()).reshape(-1, k)
    assert np.all(weights >= 0)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)


@pytest.mark.parametrize("name", ASSETS)
def test_trimesh_loads_the_geometry(exported, name):
    import trimesh

    scene = trimesh.load(str(exported[name]["glb"]), force="scene")
    verts = sum(len(g.vertices) for g in scene.geometry.values())
    assert verts == exported[name]["report"]["vertices"]


def test_report_counts_keys_and_error(shared, tmp_path):
    report, _ = export(shared / "data" / "gltf" / "CesiumMan.glb", tmp_path / "c")
    assert report["keys_removed"] > 0 and report["keys_after"] < report["keys_before"]
    # The default tolerance is 1e-4 of the diagonal per key: the error as written stays small.
    assert 0.0 < report["rmse_percent_diagonal"] < 0.01
    assert report["glb"]["bytes"] == (tmp_path / "c.glb").stat().st_size


# ---------------------------------------------------------------- a Gaussian rig, by hand


def write_gaussian_rig(folder: Path, nan_weight: bool = False) -> None:
    """A 3-joint chain bending over 9 frames, 300 Gaussians (SH degree 0) along it."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(7)
    n, frames = 300, 9
    y = rng.uniform(0.0, 2.0, n)
    pos = np.stack([rng.normal(0, 0.1, n), y, rng.normal(0, 0.1, n)], axis=1).astype(np.float32)
    joints = np.array([[0, 0, 0], [0, 1, 0], [0, 2, 0]], dtype=np.float32)
    w1 = np.clip((y - 0.6) / 0.8, 0, 1)
    wj = np.stack([np.zeros(n), np.where(y < 1.2, 1, 2)], axis=1).astype(np.uint32)
    ww = np.stack([1 - w1, w1], axis=1).astype(np.float32)
    if nan_weight:
        ww[5, 0] = np.nan
    times = [i / 8 for i in range(frames)]
    rot = np.zeros((frames, 3, 4), dtype=np.float32)
    rot[..., 3] = 1
    for t in range(frames):
        for j, amp in ((1, 0.6), (2, -0.5)):
            h = 0.5 * amp * t / (frames - 1)
            rot[t, j] = [np.sin(h), 0, 0, np.cos(h)]
    tau = np.stack([np.linspace(0, 0.3, frames), np.zeros(frames), np.zeros(frames)], axis=1).astype(np.float32)
    for fname, arr in [("rest_points.f32", pos), ("faces.u32", np.zeros((0, 3), np.uint32)), ("weight_joints.u32", wj),
                       ("weights.f32", ww), ("rotations.f32", rot), ("root_translation.f32", tau)]:
        np.ascontiguousarray(arr).tofile(folder / fname)
    props = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    data = np.zeros((n, len(props)), dtype="<f4")
    data[:, :3] = pos
    data[:, 3:6] = rng.normal(0, 0.5, (n, 3))
    data[:, 6] = rng.normal(0, 1, n)
    data[:, 7:10] = np.log(rng.uniform(0.01, 0.05, (n, 3)))
    q = rng.normal(0, 1, (n, 4))
    data[:, 10:14] = q / np.linalg.norm(q, axis=1, keepdims=True)
    header = "ply\nformat binary_little_endian 1.0\nelement vertex %d\n%send_header\n" % (n, "".join(f"property float {p}\n" for p in props))
    (folder / "gaussians.ply").write_bytes(header.encode() + data.tobytes())
    meta = {
        "format": "riggs-rig", "version": 1, "elements": n, "joints": 3, "frames": frames, "k": 2, "faces": 0,
        "rest_frame": 0, "times": times, "joint_names": ["hip", "spine", "head"], "parents": [-1, 0, 1],
        "rest_joints": joints.tolist(), "gaussians": "gaussians.ply",
        "files": {"rest_points": "rest_points.f32", "faces": "faces.u32", "weight_joints": "weight_joints.u32",
                  "weights": "weights.f32", "rotations": "rotations.f32", "root_translation": "root_translation.f32"},
    }
    (folder / "rig.json").write_text(json.dumps(meta))


@pytest.mark.parametrize("layout", ["rigid", "skinned"])
def test_gaussian_rig_splats_validate(tmp_path, layout):
    write_gaussian_rig(tmp_path / "rig")
    report, _ = export(tmp_path / "rig", tmp_path / "g", "--splats", layout)
    assert report["splats"] == 300
    r = validate_gltf(tmp_path / "g.glb")
    assert (r["errors"], r["warnings"]) == (0, 0), r["messages"]
    assert r["ignored"] > 0, "splat attributes should be present (and flagged by validator issue #252)"
    doc = gltf_json(tmp_path / "g.glb")
    prims = [p for m in doc["meshes"] for p in m["primitives"] if p.get("mode") == 0]
    assert prims and all(p["extensions"]["KHR_gaussian_splatting"]["kernel"] == "ellipse" for p in prims)
    skinned = [p for p in prims if "JOINTS_0" in p["attributes"]]
    assert bool(skinned) == (layout == "skinned")


def test_gaussian_rig_usd_splats_follow_the_joints(tmp_path):
    from pxr import Usd, UsdGeom, UsdVol

    write_gaussian_rig(tmp_path / "rig")
    times = [0.0, 0.3125, 0.6875, 1.0]
    _, dump = export(tmp_path / "rig", tmp_path / "g", times=times)
    usda = tmp_path / "g.usda"
    assert usd_errors(usda) == []
    stage = Usd.Stage.Open(str(usda))
    fields = [p for p in stage.Traverse() if p.IsA(UsdVol.ParticleField3DGaussianSplat)]
    assert fields
    d = diagonal(dump["splats"])
    cache = UsdGeom.XformCache()
    for ti, t in enumerate(times):
        cache.SetTime(Usd.TimeCode(t * stage.GetTimeCodesPerSecond()))
        pts = []
        for f in fields:
            m = np.asarray(cache.GetLocalToWorldTransform(f), dtype=np.float64)
            local = np.asarray(UsdVol.ParticleField3DGaussianSplat(f).GetPositionsAttr().Get(), dtype=np.float64)
            pts.append(local @ m[:3, :3] + m[3, :3])
        pts = np.concatenate(pts)
        # Same set of points (grouping reorders them): compare sorted by nearest match.
        ours = dump["splats"][ti]
        dist = np.linalg.norm(pts[:, None, :] - ours[None, :, :], axis=-1).min(axis=1)
        assert dist.max() <= 1e-4 * d, f"t={t}: USD splats off by {dist.max() / d:.2e} of the diagonal"


def test_bad_rig_is_refused_and_nothing_written(tmp_path):
    write_gaussian_rig(tmp_path / "rig", nan_weight=True)
    proc = run_riggs("export", tmp_path / "rig", "--glb", tmp_path / "x.glb", "--usd", tmp_path / "x.usda", check=False)
    assert proc.returncode != 0
    assert "weight" in proc.stderr.lower() or "nan" in proc.stderr.lower(), proc.stderr
    assert not (tmp_path / "x.glb").exists() and not (tmp_path / "x.usda").exists()


def gltf_json(glb: Path) -> dict:
    data = glb.read_bytes()
    n = int.from_bytes(data[12:16], "little")
    return json.loads(data[20:20 + n])


def test_gaussian_rig_gets_a_watertight_proxy_mesh_within_budget(tmp_path):
    import trimesh

    write_gaussian_rig(tmp_path / "rig")
    times = [0.0, 0.5, 1.0]
    report, dump = export(tmp_path / "rig", tmp_path / "g", "--proxy-budget", "3000", times=times)
    assert 0 < report["triangles"] <= 3000
    doc = gltf_json(tmp_path / "g.glb")
    tris = [p for m in doc["meshes"] for p in m["primitives"] if p.get("mode", 4) == 4]
    assert len(tris) == 1 and "JOINTS_0" in tris[0]["attributes"]
    scene = trimesh.load(str(tmp_path / "g.glb"), force="scene", process=False)
    meshes = [g for g in scene.geometry.values() if isinstance(g, trimesh.Trimesh) and len(g.faces)]
    assert len(meshes) == 1
    assert meshes[0].is_watertight, "every proxy edge must be shared by exactly two triangles"
    r = validate_gltf(tmp_path / "g.glb")
    assert (r["errors"], r["warnings"]) == (0, 0), r["messages"]
    usd = usd_skinned_points(tmp_path / "g.usda", times)
    d = diagonal(dump["mesh"])
    err = np.linalg.norm(usd - dump["mesh"], axis=-1).max()
    assert err <= 1e-4 * d, f"UsdSkel vs riggs on the proxy differ by {err / d:.2e} of the diagonal"
