"""How an exported asset looks, measured in Blender: the GLB of a `riggs run` folder imported
with Blender's own glTF importer, drawn by Cycles from the dataset's test cameras at the test
times with emission-only shading (so the figure is about the texture, not the light), and
compared with the test images exactly as riggs takes its test PSNR: composited on the
dataset's background at the run's test resolution.

    .venv/bin/python tools/asset_psnr.py RUN_DIR DATASET [--samples 8] [--views N] [--json]

Adds to RUN_DIR/metrics.json: psnr_asset, ssim_asset (whole image), psnr_asset_masked (pixels
inside the test masks), silhouette_iou (the render's coverage against the masks) and
asset_views; writes RUN_DIR/asset_test_*.png (render beside truth). Prints the figures.
Camera conventions: the dataset's cameras are OpenGL camera-to-world in the dataset's world;
riggs turned that world upright (metrics.json "up".rotation_rows) before writing the Y-up
GLB, and Blender's importer turns glTF's Y-up into its Z-up as (x, y, z) -> (x, -z, y).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

GLTF_TO_BLENDER = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])


def load_rgba(path: Path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGBA"), dtype=np.float64) / 255.0


def downscale(img: np.ndarray, f: int) -> np.ndarray:
    """riggs' downscale: box average of premultiplied colour, coverage averaged."""
    if f <= 1:
        return img
    h, w = img.shape[0] // f, img.shape[1] // f
    x = img[: h * f, : w * f].reshape(h, f, w, f, 4)
    a = x[..., 3].sum(axis=(1, 3))
    rgb = (x[..., :3] * x[..., 3:4]).sum(axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        rgb = np.where(a[..., None] > 0, rgb / a[..., None], 0.0)
    return np.concatenate([rgb, (a / (f * f))[..., None]], axis=-1)


def composite(img: np.ndarray, bg) -> np.ndarray:
    return img[..., :3] * img[..., 3:4] + np.asarray(bg) * (1.0 - img[..., 3:4])


def psnr(a: np.ndarray, b: np.ndarray, mask=None) -> float:
    d = (a - b) ** 2
    mse = d[mask].mean() if mask is not None else d.mean()
    return float(min(99.0, -10.0 * math.log10(max(mse, 1e-30))))


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Mean SSIM over pixels and channels with riggs' window (Gaussian sigma 1.5, radius 5,
    zero-padded)."""
    r = 5
    k = np.exp(-((np.arange(2 * r + 1) - r) ** 2) / (2 * 1.5**2))
    k /= k.sum()

    def blur(x):
        pad = np.pad(x, ((r, r), (r, r)))
        t = sum(k[i] * pad[:, i : i + x.shape[1]] for i in range(2 * r + 1))
        return sum(k[i] * t[i : i + x.shape[0], :] for i in range(2 * r + 1))

    c1, c2 = 0.01**2, 0.03**2
    out = []
    for c in range(3):
        x, y = a[..., c], b[..., c]
        mx, my = blur(x), blur(y)
        sxx, syy, sxy = blur(x * x) - mx * mx, blur(y * y) - my * my, blur(x * y) - mx * my
        s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
        out.append(s.mean())
    return float(np.mean(out))


def emission_only(bpy):
    """Every material becomes its base colour (texture or vertex colour) as pure emission."""
    for mat in bpy.data.materials:
        if not mat.use_nodes:
            continue
        nt = mat.node_tree
        bsdf = next((n for n in nt.nodes if n.type == "BSDF_PRINCIPLED"), None)
        out = next((n for n in nt.nodes if n.type == "OUTPUT_MATERIAL"), None)
        if bsdf is None or out is None:
            continue
        src = bsdf.inputs["Base Color"]
        emit = nt.nodes.new("ShaderNodeEmission")
        emit.inputs["Strength"].default_value = 1.0
        if src.is_linked:
            nt.links.new(src.links[0].from_socket, emit.inputs["Color"])
        else:
            emit.inputs["Color"].default_value = src.default_value
        nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("dataset")
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--views", type=int, default=0, help="most test views (0: all)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    run, ds = Path(a.run), Path(a.dataset)
    metrics_path = run / "metrics.json"
    metrics = json.loads(metrics_path.read_text())
    split = "test" if (ds / "transforms_test.json").is_file() else "val"
    tf = json.loads((ds / f"transforms_{split}.json").read_text())
    frames = tf["frames"]
    if a.views:
        step = max(1, math.ceil(len(frames) / a.views))
        frames = frames[::step]
    rot = np.asarray(metrics["up"]["rotation_rows"], dtype=np.float64)
    to_blender = GLTF_TO_BLENDER @ rot
    duration = metrics["duration_seconds"]
    test_w, test_h = metrics["test_size"]
    bg = metrics.get("background", [1.0, 1.0, 1.0])

    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(run / "asset.glb"))
    scene = bpy.context.scene
    # Splats import as point meshes the importer cannot draw as Gaussians: leave only the
    # skinned surface visible.
    for o in scene.objects:
        if o.type == "MESH" and not any(m.type == "ARMATURE" for m in o.modifiers):
            o.hide_render = True
    emission_only(bpy)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = a.samples
    scene.cycles.use_denoising = False
    scene.cycles.max_bounces = 0
    scene.render.film_transparent = True
    scene.render.filter_size = 1.0
    scene.view_settings.view_transform = "Standard"
    scene.render.resolution_x, scene.render.resolution_y = test_w, test_h
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    scene.render.image_settings.color_depth = "16"
    fps = scene.render.fps / scene.render.fps_base
    first = None
    for act in bpy.data.actions:
        for layer in act.layers:
            for strip in layer.strips:
                for slot in act.slots:
                    bag = strip.channelbag(slot)
                    for fc in bag.fcurves if bag else []:
                        if fc.keyframe_points:
                            f0 = fc.keyframe_points[0].co[0]
                            first = f0 if first is None else min(first, f0)
    offset = first or 0.0
    cam_data = bpy.data.cameras.new("test")
    cam = bpy.data.objects.new("test", cam_data)
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.angle_x = tf["camera_angle_x"]
    cam_data.clip_start, cam_data.clip_end = 1e-3, 1e4

    import mathutils

    tmp = run / ".asset_psnr"
    tmp.mkdir(exist_ok=True)
    rows = []
    for i, fr in enumerate(frames):
        m = np.asarray(fr["transform_matrix"], dtype=np.float64)
        r = to_blender @ m[:3, :3]
        t = to_blender @ m[:3, 3]
        mw = np.eye(4)
        mw[:3, :3], mw[:3, 3] = r, t
        cam.matrix_world = mathutils.Matrix(mw.tolist())
        f = fr.get("time", 0.0) * duration * fps + offset
        scene.frame_set(int(math.floor(f)), subframe=f - math.floor(f))
        out = tmp / f"{i:03d}.png"
        scene.render.filepath = str(out)
        bpy.ops.render.render(write_still=True)
        rendered = load_rgba(out)
        truth_img = ds / (fr["file_path"] + ("" if fr["file_path"].endswith(".png") else ".png"))
        truth = load_rgba(truth_img)
        f_down = max(1, truth.shape[1] // test_w)
        truth = downscale(truth, f_down)[:test_h, :test_w]
        a_rgb, b_rgb = composite(rendered, bg), composite(truth, bg)
        mask_t, mask_r = truth[..., 3] > 0.5, rendered[..., 3] > 0.5
        union = (mask_t | mask_r).sum()
        rows.append({
            "psnr": psnr(a_rgb, b_rgb),
            "ssim": ssim(a_rgb, b_rgb),
            "psnr_masked": psnr(a_rgb, b_rgb, mask_t) if mask_t.any() else None,
            "iou": float((mask_t & mask_r).sum() / union) if union else 1.0,
        })
        if i < 3:
            from PIL import Image

            both = np.concatenate([a_rgb, b_rgb], axis=1)
            Image.fromarray((np.clip(both, 0, 1) * 255 + 0.5).astype(np.uint8)).save(run / f"asset_test_{i}.png")
    mean = lambda k: float(np.mean([r[k] for r in rows if r[k] is not None]))
    result = {
        "psnr_asset": mean("psnr"),
        "ssim_asset": mean("ssim"),
        "psnr_asset_masked": mean("psnr_masked"),
        "silhouette_iou": mean("iou"),
        "asset_views": len(rows),
    }
    metrics.update(result)
    metrics_path.write_text(json.dumps(metrics, indent=2))
    print(json.dumps(result) if a.json else
          f"asset PSNR {result['psnr_asset']:.2f} dB (masked {result['psnr_asset_masked']:.2f}), SSIM "
          f"{result['ssim_asset']:.4f}, silhouette IoU {result['silhouette_iou']:.3f} over {len(rows)} views")
    return 0


if __name__ == "__main__":
    sys.exit(main())
