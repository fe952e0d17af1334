"""`riggs info ASSET --json` reports each shared glTF asset's real figures.

The figures come from the assets themselves (skin joint count, POSITION count, clip length);
RiggedSimple's clip length is its last key, read from the file rather than written here.
"""

import json

import pytest

from conftest import run_riggs
from test_gltf_sampler import first_clip_range

EXPECTED = {
    # asset: (joints, vertices, clip seconds or None to read it from the file)
    "CesiumMan.glb": (19, 3273, 2.0),
    "RiggedFigure.glb": (19, 370, 1.25),
    "RiggedSimple.glb": (2, 96, None),
    "SimpleSkin.gltf": (2, 10, 5.5),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_info_reports_real_figures(shared, name):
    asset = shared / "data" / "gltf" / name
    joints, vertices, seconds = EXPECTED[name]
    if seconds is None:
        first, last = first_clip_range(asset)
        seconds = last - first
    proc = run_riggs("info", asset, "--json")
    info = json.loads(proc.stdout)
    assert info["kind"] == "gltf"
    assert info["joints"] == joints
    assert info["vertices"] == vertices
    assert len(info["clips"]) >= 1
    clip = info["clips"][0]
    assert set(clip) >= {"name", "seconds", "keys"}
    assert clip["seconds"] == pytest.approx(seconds, abs=1e-5)
    assert isinstance(clip["keys"], int) and clip["keys"] >= 2


def test_info_on_missing_file_fails_cleanly(tmp_path):
    proc = run_riggs("info", tmp_path / "nope.glb", "--json", check=False)
    assert proc.returncode != 0
    assert "nope.glb" in proc.stderr
    assert "panicked" not in proc.stderr
