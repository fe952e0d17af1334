"""A rig with a sliding (prismatic) joint, made by riggs itself (`riggs synth --creature
robotarm` -> `riggs rig`: the forearm telescopes), exported and read back by the Khronos
validator, three.js, UsdSkel and Blender: the slide is a translation channel on a non-root
joint, and every reader must move the vertices as riggs does and as the capture did."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import run_riggs, three_skin
from test_export_blender import blender, largest_gap
from test_export_gltf import diagonal, export, gltf_json, usd_skinned_points, validate_gltf

# Ground-truth frames compared (of the synth default's 60 over 2 s).
FRAMES = [0, 15, 30, 45]


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    """The robot arm capture, its rig and the rig's export with a skinning dump at FRAMES."""
    base = tmp_path_factory.mktemp("arm")
    run_riggs("-q", "synth", "--creature", "robotarm", "--size", "32", "--samples", "1", "--out", base / "data")
    run_riggs("-q", "rig", base / "data", "--out", base / "rig")
    gt = json.loads((base / "data" / "gt" / "ground_truth.json").read_text())
    times = [gt["times"][f] for f in FRAMES]
    report, dump = export(base / "rig", base / "a", "--key-tolerance", "0", times=times)
    return dict(base=base, gt=gt, times=times, report=report, dump=dump, glb=base / "a.glb", usda=base / "a.usda")


def test_the_rig_slides_and_the_glb_keys_the_slide_on_a_child_joint(arm):
    header = json.loads((arm["base"] / "rig" / "rig.json").read_text())
    assert header["files"].get("slides") == "slides.f32"
    metrics = json.loads((arm["base"] / "rig" / "metrics.json").read_text())
    # One slide where the arm has one; with it, the joints stay within 1.5x its 6 moving ones.
    assert metrics["sliding_joints"] == 1 and metrics["joints"] <= 9, metrics
    r = validate_gltf(arm["glb"])
    assert (r["errors"], r["warnings"]) == (0, 0), r["messages"]
    doc = gltf_json(arm["glb"])
    children = {c for n in doc["nodes"] for c in n.get("children", [])}
    skin_joints = set(doc["skins"][0]["joints"])
    moved = {c["target"]["node"] for a in doc["animations"] for c in a["channels"] if c["target"]["path"] == "translation"}
    # tau on the skeleton's root, the slide on a joint that has a parent joint.
    assert any(n in children and n in skin_joints and doc["skins"][0]["joints"].index(n) > 0 for n in moved), moved


def test_riggs_follows_the_capture_through_the_slide(arm):
    n, frames = arm["gt"]["elements"], arm["gt"]["frames"]
    pts = np.fromfile(arm["base"] / "data" / "gt" / "points.f32", dtype="<f4").reshape(frames, n, 3)[FRAMES]
    ours = arm["dump"]["mesh"]
    assert ours.shape == pts.shape
    d = diagonal(pts)
    err = np.linalg.norm(ours - pts, axis=-1)
    assert np.sqrt((err**2).mean()) <= 1e-3 * d, f"RMSE {np.sqrt((err**2).mean()) / d:.2e} of the diagonal"


def test_three_js_and_usdskel_move_the_slide_like_riggs(arm, tmp_path):
    ours = arm["dump"]["mesh"]
    d = diagonal(ours)
    three = three_skin(arm["glb"], arm["times"], tmp_path / "three.json")
    theirs = np.concatenate([m["positions"] for m in three["meshes"]], axis=1)
    err = np.linalg.norm(ours - theirs, axis=-1).max()
    assert err <= 1e-4 * d, f"three.js vs riggs {err / d:.2e} of the diagonal"
    usd = usd_skinned_points(arm["usda"], arm["times"])
    err = np.linalg.norm(usd - ours, axis=-1).max()
    assert err <= 1e-4 * d, f"UsdSkel vs riggs {err / d:.2e} of the diagonal"


def test_blender_moves_the_slide_like_riggs(arm, tmp_path):
    probe = blender(arm["glb"], [1], tmp_path / "probe.json")
    fps, off = probe["fps"], round(probe["frame_offset"])
    # Blender samples whole frames: compare at the frames nearest the dumped times.
    frames = [off + round(t * fps) for t in arm["times"]]
    b = blender(arm["glb"], frames, tmp_path / "b.json")
    _, dump = export(arm["base"] / "rig", tmp_path / "again", "--key-tolerance", "0", times=[(f - off) / fps for f in frames])
    ours = dump["mesh"]
    d = diagonal(ours)
    for i, pts in enumerate(b["positions"]):
        err = largest_gap(pts, ours[i])
        assert err <= 1e-3 * d, f"frame {frames[i]}: Blender vs riggs {err / d:.2e} of the diagonal"
