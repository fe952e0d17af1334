"""Blender's view of a GLB: import it with bpy (Blender 5.0.1 as a module) and report the
armature's bone count, the actions' keyframe counts and the evaluated (depsgraph) mesh
at given frames, converted back to glTF axes.

    python tools/blender_check.py FILE.glb --frames 0,12,24 --out OUT.json

OUT.json: {"fps", "frame_offset", "bones", "actions": [{"name", "keys"}],
           "frames": [F], "times": [F seconds], "positions": [F][V][3],
           "blender_extent": [F][3], "bone_heads_blender": [F][B][3]}
Blender is Z up: a glTF (x, y, z) arrives as (x, -z, y); positions are rotated back.
blender_extent (the evaluated mesh's bounding-box size) and bone_heads_blender (every
armature's pose-bone heads) stay in Blender's own axes, to check what stands up there.
Times are (frame - frame_offset) / fps, where frame_offset is the first frame of the
imported action (the importer puts the clip's t = 0 there).
"""

import argparse
import json
import sys


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--frames", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=a.file)
    scene = bpy.context.scene
    fps = scene.render.fps / scene.render.fps_base
    arms = [o for o in scene.objects if o.type == "ARMATURE"]
    meshes = [o for o in scene.objects if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)]
    actions = []
    first = None
    for act in bpy.data.actions:
        keys = 0
        for layer in act.layers:
            for strip in layer.strips:
                for slot in act.slots:
                    bag = strip.channelbag(slot)
                    if bag is None:
                        continue
                    for fc in bag.fcurves:
                        keys += len(fc.keyframe_points)
                        if fc.keyframe_points:
                            f0 = fc.keyframe_points[0].co[0]
                            first = f0 if first is None else min(first, f0)
        actions.append({"name": act.name, "keys": keys})
    offset = first if first is not None else 0.0
    frames = [float(f) for f in a.frames.split(",")]
    positions, extents, heads = [], [], []
    for f in frames:
        scene.frame_set(int(f // 1), subframe=f - int(f // 1))
        dg = bpy.context.evaluated_depsgraph_get()
        pts = []
        for obj in meshes:
            ev = obj.evaluated_get(dg)
            me = ev.to_mesh()
            mw = ev.matrix_world
            for v in me.vertices:
                p = mw @ v.co
                pts.append([p.x, p.z, -p.y])
            ev.to_mesh_clear()
        positions.append(pts)
        native = [[p[0], -p[2], p[1]] for p in pts]
        extents.append([max(c) - min(c) for c in zip(*native)] if native else [0.0, 0.0, 0.0])
        heads.append([list(arm.matrix_world @ pb.head) for arm in arms for pb in arm.pose.bones])
    out = {
        "fps": fps,
        "frame_offset": offset,
        "bones": sum(len(o.data.bones) for o in arms),
        "actions": actions,
        "frames": frames,
        "times": [(f - offset) / fps for f in frames],
        "positions": positions,
        "blender_extent": extents,
        "bone_heads_blender": heads,
    }
    with open(a.out, "w") as fh:
        json.dump(out, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
