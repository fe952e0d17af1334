"""Exported assets in game engines, checked with the engines' own loaders: Babylon.js (npm, in
node on a NullEngine, CPU skinning) skins the meshes as riggs does, and Godot 3.2 (Debian's
godot3-server: its editor imports the GLB headless, its runtime plays the clip) has riggs'
skeleton, clip length and bone poses. Imported at 240 fps without Godot's track optimizer the
poses agree to 1e-4 of the diagonal; with Godot's default import (15 fps, lossy optimizer) they
drift between keys by a few percent, which is why the README tells Godot users to change it.
Babylon.js in headless Chromium draws the splats as `riggs render` does, posed by the clip.
Assets: a zoo creature and the CesiumMan video from `riggs run`, and a sliding robot arm."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import TOOLS_DIR, riggs_dump, run_riggs
from test_asset_look import babylon
from test_export_gltf import gltf_json

TIMES = [0.0, 0.23, 0.51, 0.77, 1.04, 1.31]


@pytest.fixture(scope="module")
def arm_rig(tmp_path_factory):
    base = tmp_path_factory.mktemp("engine-arm")
    run_riggs("-q", "synth", "--creature", "robotarm", "--size", "32", "--samples", "1", "--out", base / "data")
    run_riggs("-q", "rig", base / "data", "--out", base / "rig")
    assert json.loads((base / "rig" / "metrics.json").read_text())["sliding_joints"] == 1
    return base / "rig"


def godot(glb, times, out_json, exact: bool) -> dict:
    if shutil.which("godot3-server") is None:
        pytest.fail("godot3-server missing: run `bash tools/setup.sh`")
    cmd = [sys.executable, str(TOOLS_DIR / "godot_check.py"), str(glb), "--times", ",".join(map(str, times)),
           "--out", str(out_json)] + (["--exact"] if exact else [])
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    if proc.returncode != 0:
        pytest.fail(f"godot_check.py failed on {glb}:\n{proc.stderr[-3000:]}")
    return json.loads(out_json.read_text())


def rig_sources(request):
    """(name, rig folder) of each asset: resolved lazily so the shared-data one can skip."""
    which = request.param
    if which == "zoo":
        return request.getfixturevalue("jumping_jack_run")[1] / "rig"
    if which == "cesium":
        return request.getfixturevalue("cesium_quick_run")[0] / "rig"
    return request.getfixturevalue("arm_rig")


@pytest.fixture(params=["zoo", "cesium", "arm"])
def rig(request):
    return rig_sources(request)


def test_babylon_skins_like_riggs(rig, tmp_path):
    glb = tmp_path / "a.glb"
    ours = riggs_dump(rig, glb, TIMES)
    b = babylon(glb, TIMES, tmp_path / "b.json")
    theirs = b["meshes"][0]["positions"]
    assert theirs.shape == ours["mesh"].shape
    err = np.linalg.norm(theirs - ours["mesh"], axis=-1).max()
    assert err <= 1e-4 * ours["diagonal"], f"Babylon vs riggs: {err / ours['diagonal']:.2e} of the diagonal"
    # Babylon's bones stand where riggs' joints do.
    names = ours["joint_names"]
    for bone in b["bones"]:
        j = names.index(bone["name"])
        gap = np.linalg.norm(np.asarray(bone["positions"]) - ours["joints"][:, j], axis=-1).max()
        assert gap <= 1e-4 * ours["diagonal"], f"bone {bone['name']}: {gap / ours['diagonal']:.2e}"


@pytest.mark.parametrize("exact", [True, False], ids=["240fps", "default-import"])
def test_godot_has_the_skeleton_clip_and_poses(rig, tmp_path, exact):
    # At 240 fps Godot keeps a sample every 1/240 s and interpolates linearly between them,
    # which bends fast turns by up to 1.3e-4 of the diagonal (CesiumMan); on its samples it
    # is riggs' clip, so the exact import is compared there.
    times = [round(t * 240) / 240 for t in TIMES] if exact else TIMES
    glb = tmp_path / "a.glb"
    ours = riggs_dump(rig, glb, times)
    doc_report = json.loads(run_riggs("info", glb, "--json").stdout)
    g = godot(glb, times, tmp_path / "g.json", exact)
    names = ours["joint_names"]
    assert sorted(g["bones"]) == sorted(names), (g["bones"], names)
    assert len(g["animations"]) == 1
    seconds = doc_report["clips"][0]["seconds"]
    assert abs(g["length"] - seconds) < 1e-3, (g["length"], seconds)
    assert g["tracks"] >= 1
    d = ours["diagonal"]
    worst = 0.0
    for ti in range(len(times)):
        for bi, bone in enumerate(g["bones"]):
            j = names.index(bone)
            worst = max(worst, float(np.linalg.norm(np.asarray(g["bone_origins"][ti][bi]) - ours["joints"][ti, j])))
    if exact:
        assert worst <= 1e-5 * d, f"Godot at 240 fps vs riggs: {worst / d:.2e} of the diagonal"
    else:
        # Godot's default import resamples at 15 fps and compresses tracks: close, not exact
        # (2.7 % of the diagonal on the jumping jack).
        assert worst <= 0.1 * d, f"Godot's default import vs riggs: {worst / d:.2e} of the diagonal"
    # The hierarchy and the rest pose: every bone's parent, and its rest origin where the
    # file's node transforms put the joint.
    parent_of, rest_of = node_rest(gltf_json(glb))
    for bi, bone in enumerate(g["bones"]):
        p = g["parents"][bi]
        assert (g["bones"][p] if p >= 0 else None) == parent_of[bone], bone
        gap = np.linalg.norm(np.asarray(g["rest_origins"][bi]) - rest_of[bone])
        assert gap <= 1e-5 * d, f"rest of {bone}: {gap / d:.2e} of the diagonal"


def node_rest(doc) -> tuple[dict, dict]:
    """Parent joint name and rest world origin of each skin joint, from the nodes' TRS."""
    nodes = doc["nodes"]
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}

    def local(n):
        m = np.eye(4)
        x, y, z, w = n.get("rotation", [0.0, 0.0, 0.0, 1.0])
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        m[:3, :3] = r * np.asarray(n.get("scale", [1.0, 1.0, 1.0]))
        m[:3, 3] = n.get("translation", [0.0, 0.0, 0.0])
        return m

    def world(i):
        return world(parent[i]) @ local(nodes[i]) if i in parent else local(nodes[i])

    joints = doc["skins"][0]["joints"]
    names = {i: nodes[i]["name"] for i in joints}
    parent_of = {names[i]: names.get(parent.get(i)) for i in joints}
    rest_of = {names[i]: world(i)[:3, 3] for i in joints}
    return parent_of, rest_of


@pytest.fixture(params=["zoo", "cesium"])
def splat_run(request):
    """(dataset, run folder) of a `riggs run` whose asset carries rigid-layout splats."""
    if request.param == "zoo":
        data, out, _ = request.getfixturevalue("jumping_jack_run")
        return data, out
    out, _ = request.getfixturevalue("cesium_quick_run")
    return request.getfixturevalue("shared") / "data" / "video" / "cesiumman", out


def test_chromium_babylon_draws_the_splats_as_riggs_does(splat_run, tmp_path):
    """Babylon.js in headless Chromium (its KHR_gaussian_splatting loader and splat renderer,
    software WebGL) against `riggs render` of the same GLB, from a test camera at two test
    times: each pair matches (PSNR >= 30 dB) and the two times differ, so the splats move
    with their joints in the viewer too."""
    from PIL import Image

    data, run = splat_run
    metrics = json.loads((run / "metrics.json").read_text())
    split = "test" if (data / "transforms_test.json").is_file() else "val"
    tf = json.loads((data / f"transforms_{split}.json").read_text())
    rot = np.asarray(metrics["up"]["rotation_rows"], dtype=np.float64)
    duration = metrics["duration_seconds"]
    bg = ",".join(str(c) for c in metrics.get("background", [1.0, 1.0, 1.0]))
    frames = sorted(tf["frames"], key=lambda f: f.get("time", 0.0))
    # The earliest and the latest test frame: poses far apart.
    picks = [frames[0], frames[-1]]
    c2w = np.asarray(picks[0]["transform_matrix"], dtype=np.float64)
    eye = rot @ c2w[:3, 3]
    look = -(rot @ c2w[:3, :3])[:, 2]
    target = eye + look * np.linalg.norm(eye)
    xyz = lambda v: ",".join(f"{x:.6f}" for x in v)  # noqa: E731
    fov = float(tf["camera_angle_x"])
    size = "256"
    glb = run / "asset.glb"
    ours, theirs = [], []
    for k, fr in enumerate(picks):
        t = fr.get("time", 0.0) * duration
        r_png, b_png = tmp_path / f"riggs_{k}.png", tmp_path / f"babylon_{k}.png"
        run_riggs("render", glb, "--out", r_png, "--size", size, f"--eye={xyz(eye)}", f"--target={xyz(target)}",
                  "--fov", repr(math.degrees(fov)), "--time", repr(t), "--background", bg)
        proc = subprocess.run([sys.executable, str(TOOLS_DIR / "babylon_splats.py"), str(glb), "--out", str(b_png),
                               "--size", size, f"--eye={xyz(eye)}", f"--target={xyz(target)}", "--fov", repr(fov),
                               "--time", repr(t), "--bg", bg], capture_output=True, text=True, timeout=400)
        if proc.returncode != 0:
            pytest.fail(f"babylon_splats.py failed on {glb}:\n{proc.stderr[-3000:]}")
        info = json.loads(proc.stdout)
        assert info["meshes"] >= 1 and info["splats"] >= metrics["export"]["splats"], info
        load = lambda p: np.asarray(Image.open(p).convert("RGB"), dtype=np.float64) / 255.0  # noqa: E731
        ours.append(load(r_png))
        theirs.append(load(b_png))
    psnr = lambda a, b: float(-10.0 * np.log10(max(((a - b) ** 2).mean(), 1e-12)))  # noqa: E731
    matched = [psnr(o, b) for o, b in zip(ours, theirs)]
    moved = psnr(theirs[0], theirs[1])
    crossed = psnr(ours[0], theirs[1])
    print(f"{data.name}: Babylon vs riggs {matched} dB at {size} px; Babylon t0 vs t1 {moved:.2f}, "
          f"riggs t0 vs Babylon t1 {crossed:.2f}")
    assert min(matched) >= 30.0, f"Babylon vs riggs at the two times: {matched} dB"
    assert moved < min(matched) - 3.0 and crossed < min(matched) - 3.0, (
        f"the splats barely move between the times: Babylon t0 vs t1 {moved:.1f} dB, "
        f"riggs t0 vs Babylon t1 {crossed:.1f} dB, matched {matched}")
