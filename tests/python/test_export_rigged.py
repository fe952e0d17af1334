"""A rig made by riggs itself (`riggs synth --creature snake` -> `riggs rig`) exported with
pose-dependent detail baked as morph targets (`--detail-from`, `--morphs`), checked by the
Khronos validator, VTK's vtkGLTFReader and three.js (both apply morphs and skinning), and
by the RMSE against the capture with and without the morphs."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import run_riggs, three_skin
from test_export_gltf import diagonal, export, gltf_json, validate_gltf
from test_export_vtk import assert_vtk_matches


@pytest.fixture(scope="module")
def snake(tmp_path_factory):
    """A small snake capture and the rig riggs fits to it."""
    base = tmp_path_factory.mktemp("snake")
    run_riggs("-q", "synth", "--creature", "snake", "--frames", "12", "--size", "48", "--samples", "1", "--out", base / "data")
    run_riggs("-q", "rig", base / "data", "--out", base / "rig")
    return base


@pytest.fixture(scope="module")
def morphed(snake):
    times = [0.0, 0.35, 1.0, 1.7]
    report, dump = export(snake / "rig", snake / "m", "--detail-from", snake / "data", "--morphs", "4", times=times)
    return report, dump, snake / "m.glb"


def test_rig_export_validates_and_vtk_matches(snake, tmp_path):
    times = [0.0, 0.5, 1.2, 2.0]
    report, dump = export(snake / "rig", tmp_path / "r", times=times)
    assert report["vertices"] > 0 and report["joints"] > 1
    r = validate_gltf(tmp_path / "r.glb")
    assert (r["errors"], r["warnings"]) == (0, 0), r["messages"]
    assert_vtk_matches(tmp_path / "r.glb", dump, "snake rig")


def test_morphs_validate_and_are_animated(morphed):
    report, _, glb = morphed
    r = validate_gltf(glb)
    assert (r["errors"], r["warnings"]) == (0, 0), r["messages"]
    doc = gltf_json(glb)
    prims = [p for m in doc["meshes"] for p in m["primitives"] if "targets" in p]
    assert len(prims) == 1 and len(prims[0]["targets"]) == report["detail"]["targets"] == 4
    paths = [c["target"]["path"] for a in doc["animations"] for c in a["channels"]]
    assert "weights" in paths


def test_morphs_reduce_the_error_against_the_capture(morphed):
    d = morphed[0]["detail"]
    assert d["rmse_percent_diagonal_with"] < d["rmse_percent_diagonal_without"]
    assert 0.0 < d["energy_kept"] <= 1.0


def test_vtk_and_three_js_apply_the_morphs_like_riggs(morphed, tmp_path):
    _, dump, glb = morphed
    assert_vtk_matches(glb, dump, "snake rig with morphs")
    three = three_skin(glb, dump["times"], tmp_path / "three.json")
    theirs = np.concatenate([m["positions"] for m in three["meshes"]], axis=1)
    d = diagonal(dump["mesh"])
    err = np.linalg.norm(theirs - dump["mesh"], axis=-1).max()
    assert err <= 1e-4 * d, f"three.js vs riggs with morphs differ by {err / d:.2e} of the diagonal"


def test_detail_from_a_mismatched_capture_is_refused(snake, tmp_path):
    other = tmp_path / "other"
    run_riggs("-q", "synth", "--creature", "snake", "--frames", "6", "--size", "32", "--samples", "1", "--out", other)
    proc = run_riggs("export", snake / "rig", "--glb", tmp_path / "x.glb", "--detail-from", other, "--morphs", "2", check=False)
    assert proc.returncode != 0 and "frames" in proc.stderr, proc.stderr
    assert not (tmp_path / "x.glb").exists()


def test_preview_shows_the_written_asset_at_two_frames(snake, tmp_path):
    from PIL import Image

    png = tmp_path / "p.png"
    run_riggs("export", snake / "rig", "--glb", tmp_path / "p.glb", "--preview", png, "--preview-width", "160")
    img = np.asarray(Image.open(png).convert("RGB"), dtype=np.float64) / 255.0
    assert img.shape == (120, 320, 3)
    left, right = img[:, :160], img[:, 160:]
    for half in (left, right):
        assert (half.min(axis=-1) < 0.9).sum() > 50, "each panel should show the mesh"
        red = (half[..., 0] > 0.7) & (half[..., 1] < 0.3)
        assert red.sum() > 5, "each panel should show the skeleton"
    assert np.abs(left - right).max() > 0.5, "the two frames should differ"
