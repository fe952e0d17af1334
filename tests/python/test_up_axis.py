"""Assets stand upright whatever the dataset's world: the CesiumMan video (a Blender scene,
Z up) and a synthetic creature written Z up are read upright off their cameras, so the
exported GLB stands along glTF's +Y in three.js and along Blender's Z once Blender imports it.
Checked with three.js and bpy, never with riggs' own reader."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import read_ground_truth, run_riggs, three_skin
from test_export_blender import blender
from test_export_gltf import gltf_json

# Blender's world (Z up) in glTF's axes: (x, y, z) -> (x, z, -y).
BLENDER_TO_GLTF = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def clip_times(glb) -> list[float]:
    """Every key time of the GLB's first clip, read from its accessors."""
    doc = gltf_json(glb)
    inputs = {s["input"] for s in doc["animations"][0]["samplers"]}
    lo = min(doc["accessors"][i]["min"][0] for i in inputs)
    hi = max(doc["accessors"][i]["max"][0] for i in inputs)
    count = max(doc["accessors"][i]["count"] for i in inputs)
    return list(np.linspace(lo, hi, count))


@pytest.fixture
def cesium_run(cesium_quick_run):
    return cesium_quick_run


def skinned_joints(glb) -> np.ndarray:
    """Skin joint indices with a weight on some vertex of the GLB's triangle primitives."""
    data = glb.read_bytes()
    n = int.from_bytes(data[12:16], "little")
    doc = json.loads(data[20:20 + n])
    binary = data[20 + n + 8:]
    used = set()
    comp = {5121: np.uint8, 5123: np.uint16, 5126: np.float32}
    def read(i):
        a = doc["accessors"][i]
        v = doc["bufferViews"][a["bufferView"]]
        start = v.get("byteOffset", 0) + a.get("byteOffset", 0)
        count = a["count"] * 4
        dt = np.dtype(comp[a["componentType"]])
        stride = v.get("byteStride", 4 * dt.itemsize)
        rows = [np.frombuffer(binary, dt, 4, start + k * stride) for k in range(a["count"])]
        return np.asarray(rows).reshape(count // 4, 4)
    for m in doc["meshes"]:
        for p in m["primitives"]:
            if p.get("mode", 4) == 4 and "JOINTS_0" in p["attributes"]:
                j, w = read(p["attributes"]["JOINTS_0"]), read(p["attributes"]["WEIGHTS_0"])
                used.update(int(x) for x in j[w > 0])
    return np.asarray(sorted(used))


def test_cesium_video_is_read_z_up(cesium_run):
    _, metrics = cesium_run
    assert metrics["up"]["axis"] == "+z", metrics["up"]
    assert metrics["up"]["source"] == "camera_horizon", metrics["up"]


def test_cesium_skeleton_stands_along_gltf_y_in_three(cesium_run, shared, tmp_path):
    out, _ = cesium_run
    glb = out / "asset.glb"
    gt = json.loads((shared / "data" / "video" / "cesiumman" / "gt" / "joints.json").read_text())
    parents = gt["parents"]
    root = parents.index(-1)
    # The head: the leaf at the end of the root's longest upward chain.
    rest = np.asarray(gt["rest_joint_heads"])
    leaves = [j for j in range(len(parents)) if j not in parents]
    head = max(leaves, key=lambda j: rest[j][2])
    train = gt["splits"]["train"]
    heads = np.asarray(train["joint_heads"]) @ BLENDER_TO_GLTF.T  # (T, J, 3) in glTF axes
    duration = gt["duration_s"]
    times = [t * duration for t in train["times"]]
    keys = clip_times(glb)
    assert len(keys) >= 2
    three = three_skin(glb, times, tmp_path / "three.json")
    joints = three["meshes"][0]["joint_positions"]  # (T, J, 3)
    # The body's joints: those the mesh is skinned to. Tip joints (no weights) follow their
    # leaf's rotation, and the head's tip leans up to 16.6 degrees at the clip's end.
    body = skinned_joints(glb)
    dirs = []
    for f in range(len(times)):
        near = lambda p: body[int(np.argmin(np.linalg.norm(joints[f][body] - p, axis=1)))]
        a, b = near(heads[f, root]), near(heads[f, head])
        assert a != b, f"frame {f}: one rig joint is nearest both the pelvis and the head"
        d = joints[f, b] - joints[f, a]
        dirs.append(d / np.linalg.norm(d))
    dirs = np.asarray(dirs)
    angles = np.degrees(np.arccos(np.clip(dirs[:, 1], -1.0, 1.0)))
    mean = dirs.mean(axis=0)
    mean_angle = np.degrees(np.arccos(mean[1] / np.linalg.norm(mean)))
    # The walk leans: the truth's own pelvis-to-head is 7.9 degrees from up on average and
    # 12.4 at most, so each key gets 15 degrees and the clip's mean 10. Lying down is 90.
    assert mean_angle <= 10.0, f"root-to-head is {mean_angle:.1f} degrees from glTF +Y over the clip"
    assert angles.max() <= 15.0, f"root-to-head is {angles.max():.1f} degrees from glTF +Y at frame {angles.argmax()}"


def test_cesium_asset_stands_along_blender_z(cesium_run, tmp_path):
    out, _ = cesium_run
    b = blender(out / "asset.glb", [1, 24], tmp_path / "b.json")
    for ext in b["blender_extent"]:
        x, y, z = ext
        # The figure is 1.46 m tall, 0.9 m at most across (its walk spreads the legs).
        assert z > 1.3 * max(x, y), f"Blender extent {ext}: the asset does not stand along Z"
        assert 1.1 < z < 1.9, f"Blender height {z:.2f} m, the figure is 1.46 m"


@pytest.mark.parametrize("up", ["z", "-x"])
def test_a_creature_written_in_another_world_stands_up_in_blender(tmp_path, up):
    """The jumping jack written Z up (or -X up) imports into Blender standing along Z, as tall
    as its truth is along the written up at the clip's start (arms down: 1.75 tall, 0.56
    across)."""
    data = tmp_path / "data"
    run_riggs("synth", "--creature", "jumpingjack", "--frames", "10", "--size", "48", "--samples",
              "1", "--up", up, "--out", data, "-q")
    out = tmp_path / "run"
    run_riggs("run", data, "--out", out, "--quick", "--iterations", "300", "--finetune", "50", "-q")
    gt = read_ground_truth(data / "gt")
    axis = {"z": np.array([0.0, 0.0, 1.0]), "-x": np.array([-1.0, 0.0, 0.0])}[up]
    height = float(np.ptp(gt.points[0] @ axis))
    b = blender(out / "asset.glb", [1], tmp_path / "b.json")
    x, y, z = b["blender_extent"][0]
    assert z > 1.5 * max(x, y), f"Blender extent {(x, y, z)}: the asset does not stand along Z"
    assert 0.5 * height < z < 1.3 * height, f"Blender height {z:.2f}, the creature is {height:.2f} tall"
    heads = np.asarray(b["bone_heads_blender"][0])
    assert np.ptp(heads[:, 2]) > 0.4 * height, "the bones do not rise along Blender Z"
