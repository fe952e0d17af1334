"""`riggs sample` against independent skinning of the same glTF files.

three.js (GLTFLoader + AnimationMixer, tools/three_skin.mjs) and VTK's vtkGLTFReader evaluate
each shared asset at the times riggs sampled; every skinned vertex must agree within 1e-5 of
the bounding-box diagonal, and every joint origin too.
"""

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from conftest import read_ground_truth, run_riggs, three_skin

ASSETS = ["CesiumMan.glb", "RiggedFigure.glb", "RiggedSimple.glb", "SimpleSkin.gltf"]
# Frame counts the issue states: the clip's first key to its last at 24 fps.
KNOWN_FRAMES = {"CesiumMan.glb": 49, "RiggedFigure.glb": 31}
FPS = 24.0
TOL = 1e-5  # of the bounding-box diagonal


def gltf_json(path: Path) -> dict:
    """The JSON part of a .glb or .gltf."""
    data = path.read_bytes()
    if data[:4] == b"glTF":
        length, kind = struct.unpack_from("<II", data, 12)
        assert kind == 0x4E4F534A, f"{path}: first GLB chunk is not JSON"
        return json.loads(data[20 : 20 + length])
    return json.loads(data)


def first_clip_range(path: Path) -> tuple:
    """(first key, last key) in seconds of the file's first animation, from accessor min/max."""
    doc = gltf_json(path)
    anim = doc["animations"][0]
    inputs = {anim["samplers"][c["sampler"]]["input"] for c in anim["channels"]}
    return (
        min(doc["accessors"][i]["min"][0] for i in inputs),
        max(doc["accessors"][i]["max"][0] for i in inputs),
    )


@pytest.fixture(scope="module")
def gltf_dir(shared):
    return shared / "data" / "gltf"


@pytest.fixture(scope="module", params=ASSETS)
def sampled(request, gltf_dir, tmp_path_factory):
    """(asset path, riggs ground truth, three.js result at the same times)."""
    asset = gltf_dir / request.param
    work = tmp_path_factory.mktemp(asset.stem)
    run_riggs("sample", asset, "--fps", FPS, "--out", work / "gt")
    gt = read_ground_truth(work / "gt")
    three = three_skin(asset, gt.times, work / "three.json")
    return asset, gt, three


def test_frame_times_span_the_clip(sampled):
    asset, gt, _ = sampled
    first, last = first_clip_range(asset)
    t = gt.times
    if asset.name in KNOWN_FRAMES:
        assert len(t) == KNOWN_FRAMES[asset.name]
    # Key times are float32: RiggedSimple's span is 48.99999 frames, which is 49.
    assert len(t) == int(np.floor((last - first) * FPS + 1e-3)) + 1
    assert t[0] == pytest.approx(first, abs=1e-6)
    np.testing.assert_allclose(t, first + np.arange(len(t)) / FPS, atol=1e-5)
    assert t[-1] <= last + 1e-5


def test_skinned_vertices_match_three_js(sampled):
    asset, gt, three = sampled
    ref = np.concatenate([m["positions"] for m in three["meshes"]], axis=1)
    assert gt.points.shape == ref.shape, f"{asset.name}: riggs {gt.points.shape} vs three.js {ref.shape}"
    pts = ref.reshape(-1, 3)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    assert diag > 0
    err = np.abs(gt.points.astype(np.float64) - ref).max(axis=(1, 2)) / diag
    worst = int(err.argmax())
    assert err[worst] <= TOL, f"{asset.name}: frame {worst} (t={gt.times[worst]:.4f}) off by {err[worst]:.2e} of the diagonal"


def test_joint_positions_match_three_js(sampled):
    asset, gt, three = sampled
    ref = three["meshes"][0]["joint_positions"]  # (T, J, 3) in skin order
    assert gt.joint_positions.shape == ref.shape
    pts = np.concatenate([m["positions"] for m in three["meshes"]], axis=1).reshape(-1, 3)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    # riggs may reorder joints (parents first), so pair each with the three.js bone whose
    # track it follows best over the whole clip; coincident joints then pair either way.
    d = np.linalg.norm(gt.joint_positions[:, :, None, :].astype(np.float64) - ref[:, None, :, :], axis=-1).max(axis=0)
    assert d.min(axis=1).max() / diag <= TOL, f"{asset.name}: a joint is off by {d.min(axis=1).max() / diag:.2e}"


def test_ground_truth_is_consistent(sampled):
    asset, gt, _ = sampled
    j = len(gt.joint_names)
    assert gt.parents.shape == (j,)
    for i, p in enumerate(gt.parents):
        assert -1 <= p < i, f"{asset.name}: joint {i} has parent {p}, not before it"
    assert np.all(gt.weight_joints < j)
    np.testing.assert_allclose(gt.weights.sum(axis=1), 1.0, atol=1e-5)
    assert np.all(gt.weights >= 0)
    # The stored skinning matrices reproduce the stored points by linear blend skinning.
    rest = gt.points[0].astype(np.float64)
    m0 = gt.joint_transforms[0].astype(np.float64)
    blend0 = np.einsum("nk,nkab->nab", gt.weights, m0[gt.weight_joints])
    rest_h = np.linalg.solve(blend0, np.c_[rest, np.ones(len(rest))][..., None])[..., 0]
    last = np.einsum("nk,nkab->nab", gt.weights, gt.joint_transforms[-1].astype(np.float64)[gt.weight_joints])
    got = np.einsum("nab,nb->na", last, rest_h)[:, :3]
    pts = gt.points.reshape(-1, 3)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    assert np.abs(got - gt.points[-1]).max() / diag <= 1e-4


def vtk_skinned_points(asset: Path, t: float) -> np.ndarray:
    """Skinned vertex positions from VTK's vtkGLTFReader at time t (first animation)."""
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkGLTFReader()
    reader.SetFileName(str(asset))
    reader.ApplyDeformationsToGeometryOn()
    reader.UpdateInformation()
    reader.EnableAnimation(0)
    reader.UpdateInformation()
    reader.UpdateTimeStep(t)
    out = reader.GetOutput()
    it = out.NewIterator()
    it.InitTraversal()
    parts = []
    while not it.IsDoneWithTraversal():
        block = it.GetCurrentDataObject()
        if block is not None and block.GetNumberOfPoints() > 0:
            parts.append(vtk_to_numpy(block.GetPoints().GetData()).astype(np.float64))
        it.GoToNextItem()
    return np.concatenate(parts)


def test_cesiumman_matches_vtk(gltf_dir, tmp_path):
    asset = gltf_dir / "CesiumMan.glb"
    run_riggs("sample", asset, "--fps", FPS, "--out", tmp_path / "gt")
    gt = read_ground_truth(tmp_path / "gt")
    pts = gt.points.reshape(-1, 3)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    for frame in (0, len(gt.times) // 3, len(gt.times) - 1):
        ref = vtk_skinned_points(asset, float(gt.times[frame]))
        assert ref.shape == gt.points[frame].shape
        err = np.abs(ref - gt.points[frame]).max() / diag
        assert err <= TOL, f"frame {frame}: VTK and riggs differ by {err:.2e} of the diagonal"


def test_three_js_and_vtk_agree(gltf_dir, tmp_path):
    """The two references agree with each other, off keys too, independently of riggs."""
    asset = gltf_dir / "CesiumMan.glb"
    times = [0.0, 0.37, 1.01, 2.0]
    three = three_skin(asset, times, tmp_path / "three.json")["meshes"][0]["positions"]
    pts = three.reshape(-1, 3)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    for i, t in enumerate(times):
        err = np.abs(vtk_skinned_points(asset, t) - three[i]).max() / diag
        assert err <= 1e-6, f"t={t}: three.js and VTK differ by {err:.2e} of the diagonal"


def test_read_ground_truth_refuses_truncated_file(gltf_dir, tmp_path):
    run_riggs("sample", gltf_dir / "SimpleSkin.gltf", "--out", tmp_path / "gt")
    points = tmp_path / "gt" / "points.f32"
    points.write_bytes(points.read_bytes()[:-4])
    with pytest.raises(AssertionError, match="points.f32"):
        read_ground_truth(tmp_path / "gt")
