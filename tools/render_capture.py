"""A handheld-like capture of a skinned, animated glTF for testing riggs' real-capture path:
Blender (the `bpy` module in .venv) imports the asset, stands it in a textured static room
(procedural walls, floor and props, so COLMAP finds features on the background), and renders
it with Cycles from a camera that walks a smooth arc around it with a slight shake, then the
object alone (everything else held out) for its mask.

    .venv/bin/python tools/render_capture.py ASSET.glb --out DIR [--frames 48] [--size 400]
        [--fps 30] [--samples 16] [--seed 0]

Writes DIR/capture.mp4 (H.264, --fps), DIR/frames/frame_NNNNN.png (the same frames, lossless),
DIR/masks/frame_NNNNN.png (white = object), DIR/transforms.json (nerfstudio layout: the true
pinhole cameras, OpenGL camera-to-world in Blender's Z-up world, mask_path per frame, fps), so
DIR is the capture read with its true cameras, and DIR/gt/joints.json (joint_names, parents,
duration_s and splits.train.{times, joint_heads}: world joint origins per frame, the layout
riggs reads for ../shared/data/video/cesiumman). Clip time is capture time (frame / fps) from the clip's
first key, wrapping at its end.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import shutil
import subprocess
import sys
import time
from pathlib import Path


def material(bpy, name: str, kind: str, scale: float, a, b):
    """A procedural diffuse material: two colours mixed by a noise, checker or voronoi texture."""
    m = bpy.data.materials.new(name)
    tree = m.node_tree if m.node_tree else None
    if tree is None:
        m.use_nodes = True
        tree = m.node_tree
    nodes, links = tree.nodes, tree.links
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    tex = nodes.new({"noise": "ShaderNodeTexNoise", "checker": "ShaderNodeTexChecker",
                     "voronoi": "ShaderNodeTexVoronoi"}[kind])
    tex.inputs["Scale"].default_value = scale
    mix = nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.inputs[6].default_value = (*a, 1.0)
    mix.inputs[7].default_value = (*b, 1.0)
    out = tex.outputs["Fac"] if "Fac" in tex.outputs else tex.outputs["Distance"]
    links.new(out, mix.inputs[0])
    links.new(mix.outputs[2], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.8
    return m


def plane(bpy, name, loc, rot, size, mat):
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=loc, rotation=rot)
    o = bpy.context.active_object
    o.name = name
    o.scale = (size[0], size[1], 1.0)
    o.data.materials.append(mat)
    return o


def room(bpy, centre, rng: random.Random):
    """Floor, four walls and a few boxes around `centre` (x, y), all textured."""
    cx, cy = centre
    objs = []
    floor = material(bpy, "floor", "checker", 6.0, (0.55, 0.5, 0.45), (0.2, 0.18, 0.16))
    objs.append(plane(bpy, "floor", (cx, cy, 0.0), (0, 0, 0), (10, 10), floor))
    for k, (dx, dy) in enumerate([(0, 5), (0, -5), (5, 0), (-5, 0)]):
        rot = (math.pi / 2, 0, math.atan2(dy, dx) + math.pi / 2)
        mat = material(bpy, f"wall{k}", ["noise", "voronoi"][k % 2], 3.0 + 2 * k,
                       (rng.random(), rng.random(), rng.random()), (0.9, 0.9, 0.85))
        objs.append(plane(bpy, f"wall{k}", (cx + dx, cy + dy, 2.0), rot, (10, 4), mat))
    for k in range(6):
        a = 2 * math.pi * k / 6 + rng.uniform(-0.3, 0.3)
        r = rng.uniform(2.0, 3.8)
        s = rng.uniform(0.3, 0.7)
        bpy.ops.mesh.primitive_cube_add(size=s, location=(cx + r * math.cos(a), cy + r * math.sin(a), s / 2),
                                        rotation=(0, 0, rng.uniform(0, math.pi)))
        o = bpy.context.active_object
        o.data.materials.append(material(bpy, f"box{k}", ["voronoi", "checker", "noise"][k % 3], 8.0,
                                         (rng.random(), rng.random(), rng.random()),
                                         (rng.random(), rng.random(), rng.random())))
        objs.append(o)
    return objs


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("glb", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--size", type=int, default=400)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    if not a.glb.is_file():
        sys.exit(f"render_capture: {a.glb}: no such file")
    if a.frames < 2 or a.size < 16 or a.fps <= 0:
        sys.exit("render_capture: want --frames >= 2, --size >= 16, --fps > 0")
    if shutil.which("ffmpeg") is None:
        sys.exit("render_capture: ffmpeg not found (Debian package ffmpeg)")
    import bpy
    import mathutils

    rng = random.Random(a.seed)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(a.glb))
    scene = bpy.context.scene
    arm = next((o for o in scene.objects if o.type == "ARMATURE"), None)
    if arm is None or arm.animation_data is None or arm.animation_data.action is None:
        sys.exit(f"render_capture: {a.glb} has no animated armature")
    subject = [o for o in scene.objects if o.type == "MESH"]
    f0, f1 = arm.animation_data.action.frame_range
    scene_fps = scene.render.fps / scene.render.fps_base
    clip_s = max((f1 - f0) / scene_fps, 1e-6)

    def at_capture(i: int):
        f = f0 + ((i / a.fps) % clip_s) * scene_fps
        scene.frame_set(int(math.floor(f)), subframe=f - math.floor(f))

    # The subject's box over the clip, from its evaluated meshes.
    lo = mathutils.Vector((1e9,) * 3)
    hi = mathutils.Vector((-1e9,) * 3)
    for i in range(0, a.frames, max(1, a.frames // 8)):
        at_capture(i)
        dg = bpy.context.evaluated_depsgraph_get()
        for o in subject:
            ev = o.evaluated_get(dg)
            for v in ev.to_mesh().vertices:
                w = ev.matrix_world @ v.co
                lo = mathutils.Vector(map(min, lo, w))
                hi = mathutils.Vector(map(max, hi, w))
            ev.to_mesh_clear()
    centre = (lo + hi) / 2
    height = hi.z - lo.z
    props = room(bpy, (centre.x, centre.y), rng)
    world = bpy.data.worlds.new("world")
    world.color = (0.5, 0.5, 0.5)
    scene.world = world
    bpy.ops.object.light_add(type="SUN", location=(0, 0, 5), rotation=(0.6, 0.2, 0.8))
    bpy.context.active_object.data.energy = 2.0
    bpy.ops.object.light_add(type="AREA", location=(centre.x, centre.y, 3.8))
    bpy.context.active_object.data.energy = 150.0
    bpy.context.active_object.data.size = 4.0

    cam_data = bpy.data.cameras.new("capture")
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.angle_x = math.radians(60.0)
    cam_data.clip_start, cam_data.clip_end = 0.01, 100.0
    cam = bpy.data.objects.new("capture", cam_data)
    scene.collection.objects.link(cam)
    scene.camera = cam
    # The subject about two thirds of the frame's height.
    radius = 1.3 * height + 0.3
    start = rng.uniform(0, 2 * math.pi)
    phases = [rng.uniform(0, 2 * math.pi) for _ in range(9)]

    def pose(i: int) -> mathutils.Matrix:
        s = i / (a.frames - 1)
        az = start + math.radians(110.0) * s
        shake = [0.015 * math.sin(2 * math.pi * (1.7 + 0.3 * k) * s * 4 + phases[k]) for k in range(6)]
        eye = mathutils.Vector((centre.x + radius * math.cos(az) + shake[0],
                                centre.y + radius * math.sin(az) + shake[1],
                                lo.z + 0.9 * height + 0.15 * math.sin(math.pi * s) + shake[2]))
        target = centre + mathutils.Vector(shake[3:6]) * 4
        rot = (target - eye).to_track_quat("-Z", "Y")
        roll = mathutils.Quaternion((0, 0, 1), math.radians(1.0) * math.sin(6 * s + phases[6]))
        return mathutils.Matrix.Translation(eye) @ (rot @ roll).to_matrix().to_4x4()

    r = scene.render
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = a.samples
    # Denoised: render noise would give COLMAP features that match nothing.
    scene.cycles.use_denoising = True
    scene.cycles.max_bounces = 3
    r.resolution_x = r.resolution_y = a.size
    r.resolution_percentage = 100
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGBA"
    scene.view_settings.view_transform = "Standard"
    out = a.out
    for sub in ["frames", "masks", "gt"]:
        (out / sub).mkdir(parents=True, exist_ok=True)
    f_px = 0.5 * a.size / math.tan(cam_data.angle_x / 2)
    frames, heads, times = [], [], []
    bones = arm.pose.bones
    names = [b.name for b in bones]
    parents = [names.index(b.parent.name) if b.parent else -1 for b in bones]
    t_start = time.time()
    for i in range(a.frames):
        at_capture(i)
        cam.matrix_world = pose(i)
        name = f"frame_{i:05d}.png"
        # The frame: room and subject.
        for o in props:
            o.is_holdout = False
        r.film_transparent = False
        r.filepath = str(out / "frames" / name)
        bpy.ops.render.render(write_still=True)
        # The mask: the subject alone, everything else held out (occlusion kept).
        for o in props:
            o.is_holdout = True
        r.film_transparent = True
        samples = scene.cycles.samples
        scene.cycles.samples = 4
        tmp = out / "masks" / f".{name}"
        r.filepath = str(tmp)
        bpy.ops.render.render(write_still=True)
        scene.cycles.samples = samples
        img = bpy.data.images.load(str(tmp))
        px = list(img.pixels)
        w, h = img.size
        mask = bpy.data.images.new("mask", w, h, alpha=False)
        vals = []
        for k in range(w * h):
            v = 1.0 if px[4 * k + 3] > 0.5 else 0.0
            vals.extend((v, v, v, 1.0))
        mask.pixels = vals
        mask.filepath_raw = str(out / "masks" / name)
        mask.file_format = "PNG"
        mask.save()
        bpy.data.images.remove(mask)
        bpy.data.images.remove(img)
        tmp.unlink()
        m = cam.matrix_world
        frames.append({"file_path": f"frames/{name}", "mask_path": f"masks/{name}",
                       "time": i / (a.frames - 1),
                       "transform_matrix": [list(row) for row in m]})
        times.append(i / (a.frames - 1))
        heads.append([list(arm.matrix_world @ b.head) for b in bones])
        print(f"render_capture: frame {i + 1}/{a.frames} ({time.time() - t_start:.0f} s)", file=sys.stderr)
    duration = (a.frames - 1) / a.fps
    (out / "transforms.json").write_text(json.dumps({
        "fl_x": f_px, "fl_y": f_px, "cx": a.size / 2, "cy": a.size / 2, "w": a.size, "h": a.size,
        "camera_model": "PINHOLE", "fps": a.fps, "frames": frames}, indent=1))
    (out / "gt" / "joints.json").write_text(json.dumps({
        "description": f"joint origins of {a.glb.name} in the capture's Blender world (Z up)",
        "joint_names": names, "parents": parents, "fps": a.fps, "duration_s": duration,
        "splits": {"train": {"times": times, "joint_heads": heads}}}))
    subprocess.run(["ffmpeg", "-loglevel", "error", "-y", "-framerate", str(a.fps), "-i",
                    str(out / "frames" / "frame_%05d.png"), "-c:v", "libx264", "-pix_fmt", "yuv420p",
                    "-crf", "16", str(out / "capture.mp4")], check=True)
    print(json.dumps({"frames": a.frames, "size": a.size, "seconds": round(time.time() - t_start, 1),
                      "out": str(out)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
