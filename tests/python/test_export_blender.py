"""Blender (bpy 5.0.1) imports riggs' GLB: an armature with every skin joint as a bone,
an action with keys, and an evaluated mesh that matches riggs' own skinning within 1e-3
of the diagonal at three frames (Blender evaluates rotations per component, i.e. nlerp)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import TOOLS_DIR
from test_export_gltf import diagonal, export, gltf_json, write_gaussian_rig


def blender(glb: Path, frames, out: Path) -> dict:
    if importlib.util.find_spec("bpy") is None:
        pytest.fail("bpy missing from the test venv: run `bash tools/setup.sh`")
    proc = subprocess.run([sys.executable, str(TOOLS_DIR / "blender_check.py"), str(glb), "--frames", ",".join(map(str, frames)), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        pytest.fail(f"blender_check.py failed on {glb}:\n{proc.stderr[-3000:]}")
    return json.loads(out.read_text())


def largest_gap(theirs, ours: np.ndarray) -> float:
    """Largest distance between Blender's evaluated vertices and ours, vertex by vertex, or as
    point sets when the importer split or merged vertices."""
    theirs = np.asarray(theirs, dtype=np.float64)
    if theirs.shape == ours.shape:
        return float(np.linalg.norm(theirs - ours, axis=-1).max())
    return float(max(np.linalg.norm(theirs[:, None] - ours[None], axis=-1).min(axis=1).max(),
                     np.linalg.norm(ours[:, None] - theirs[None], axis=-1).min(axis=1).max()))


def first_key_time(glb: Path) -> float:
    doc = gltf_json(glb)
    return min(doc["accessors"][s["input"]]["min"][0] for a in doc.get("animations", []) for s in a["samplers"])


@pytest.mark.parametrize("name", ["RiggedSimple.glb", "CesiumMan.glb", "RiggedFigure.glb"])
def test_blender_imports_and_skins_like_riggs(shared, tmp_path, name):
    stem = tmp_path / "b"
    report, _ = export(shared / "data" / "gltf" / name, stem)
    glb = stem.with_suffix(".glb")
    doc = gltf_json(glb)
    t0 = first_key_time(glb)
    probe = blender(glb, [1], tmp_path / "probe.json")
    fps, off = probe["fps"], round(probe["frame_offset"])
    hi = max(doc["accessors"][s["input"]]["max"][0] for a in doc["animations"] for s in a["samplers"])
    frames = [off, off + int((hi - t0) * fps / 2), off + int((hi - t0) * fps)]
    b = blender(glb, frames, tmp_path / "b.json")
    assert b["bones"] == report["joints"]
    assert b["actions"] and max(a["keys"] for a in b["actions"]) > 0
    times = [t0 + (f - off) / fps for f in frames]
    _, dump = export(shared / "data" / "gltf" / name, stem, times=times)
    ours = dump["mesh"]
    d = diagonal(ours)
    for i, pts in enumerate(b["positions"]):
        err = largest_gap(pts, ours[i])
        assert err <= 1e-3 * d, f"{name} frame {frames[i]}: Blender vs riggs {err / d:.2e} of the diagonal"


def test_blender_imports_a_splat_rig_armature(tmp_path):
    write_gaussian_rig(tmp_path / "rig")
    report, _ = export(tmp_path / "rig", tmp_path / "g")
    b = blender(tmp_path / "g.glb", [1], tmp_path / "b.json")
    # 3 bones + 1 end joint at the leaf tip.
    assert b["bones"] == report["joints"] == 4
    assert max(a["keys"] for a in b["actions"]) > 0
