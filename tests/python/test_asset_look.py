"""The asset looks like the capture outside riggs: its proxy mesh carries a base-colour
texture, UVs, vertex colours and a PBR material in the GLB (checked by the Khronos
validator and read back from the file) and in the USD (a UsdPreviewSurface with a UsdUVTexture
whose file exists, clean under UsdValidation); Blender draws the texture from the test
cameras (tools/asset_psnr.py) close to the capture."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from conftest import TOOLS_DIR, run_riggs
from test_export_gltf import gltf_json, usd_errors, validate_gltf


@pytest.fixture
def jumping_jack(jumping_jack_run):
    return jumping_jack_run


def babylon(glb, times, out_json) -> dict:
    node = shutil.which("node")
    if node is None or not (TOOLS_DIR / "node_modules" / "@babylonjs" / "core").is_dir():
        pytest.fail("node or tools/node_modules/@babylonjs missing: run `bash tools/setup.sh`")
    proc = subprocess.run([node, str(TOOLS_DIR / "babylon_skin.mjs"), str(glb), "--times",
                           ",".join(repr(float(t)) for t in times), "--out", str(out_json)],
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        pytest.fail(f"babylon_skin.mjs failed on {glb}:\n{proc.stderr[-3000:]}")
    d = json.loads(out_json.read_text())
    for m in d["meshes"]:
        m["positions"] = np.asarray(m["positions"], dtype=np.float64).reshape(len(d["times"]), -1, 3)
    return d


def test_the_glb_carries_a_textured_pbr_material(jumping_jack):
    _, out, metrics = jumping_jack
    glb = out / "asset.glb"
    report = validate_gltf(glb)
    assert report["errors"] == 0 and report["warnings"] == 0, report["messages"][:5]
    doc = gltf_json(glb)
    prim = next(p for m in doc["meshes"] for p in m["primitives"] if p.get("mode", 4) == 4)
    for attr in ["POSITION", "NORMAL", "TEXCOORD_0", "COLOR_0", "JOINTS_0", "WEIGHTS_0"]:
        assert attr in prim["attributes"], f"{attr} missing: {sorted(prim['attributes'])}"
    mat = doc["materials"][prim["material"]]
    pbr = mat["pbrMetallicRoughness"]
    assert pbr["roughnessFactor"] == 1.0 and pbr["metallicFactor"] == 0.0
    image = doc["images"][doc["textures"][pbr["baseColorTexture"]["index"]]["source"]]
    assert image["mimeType"] == "image/png"
    s = metrics["surface"]
    assert s["method"] == "silhouettes", s
    assert s["parts"] == 1, f"the jumping jack is one body, the surface has {s['parts']} parts"
    assert s["texture_size"] in (256, 512, 1024, 2048, 4096)


def test_the_usd_binds_a_preview_surface_with_its_texture(jumping_jack):
    from pxr import Usd, UsdShade

    _, out, _ = jumping_jack
    usda = out / "asset.usda"
    assert usd_errors(usda) == []
    stage = Usd.Stage.Open(str(usda))
    mesh = next(p for p in stage.Traverse() if p.GetTypeName() == "Mesh")
    material, _ = UsdShade.MaterialBindingAPI(mesh).ComputeBoundMaterial()
    assert material, "the mesh has no bound material"
    shaders = {UsdShade.Shader(p).GetIdAttr().Get(): UsdShade.Shader(p) for p in material.GetPrim().GetChildren()}
    assert "UsdPreviewSurface" in shaders and "UsdUVTexture" in shaders, sorted(shaders)
    file_attr = shaders["UsdUVTexture"].GetInput("file").Get()
    assert file_attr.resolvedPath and (out / "asset_texture.png").is_file(), file_attr
    st = mesh.GetAttribute("primvars:st").Get()
    assert len(st) == len(mesh.GetAttribute("points").Get())


def test_blender_draws_the_texture_close_to_the_capture(jumping_jack):
    data, out, metrics = jumping_jack
    proc = subprocess.run([str(TOOLS_DIR.parent / ".venv" / "bin" / "python"), str(TOOLS_DIR / "asset_psnr.py"),
                           str(out), str(data), "--json", "--samples", "4"],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    # Against the same views' skinned PSNR: the texture must carry the colours (the grey
    # density mesh riggs wrote before read 5.2 dB below it here, IoU 0.34). At 64 px the
    # thin arms are a pixel or two wide, so the silhouettes overlap less than at full size.
    assert r["psnr_asset"] > metrics["psnr_skinned"] - 4.0, (r, metrics["psnr_skinned"])
    assert r["silhouette_iou"] > 0.6, r
    assert (out / "asset_test_0.png").is_file()
    written = json.loads((out / "metrics.json").read_text())
    assert written["psnr_asset"] == pytest.approx(r["psnr_asset"])
