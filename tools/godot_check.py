"""Godot's view of a GLB: imported by Godot 3.2's own scene importer (the editor, headless),
then loaded and played by the headless runtime, which samples every bone's global pose.

    python tools/godot_check.py FILE.glb --times 0,0.5,1 --out OUT.json [--exact]

Default import settings are Godot's (clips resampled at 15 fps, the lossy track optimizer on);
--exact imports at 240 fps with the optimizer off, which is what riggs' README asks Godot users
to set. OUT.json: {"bones": [names], "parents": [index or -1], "rest_origins": [[x,y,z]],
"animations": [names], "length": s, "tracks": n, "times": [t], "bone_origins": [T][B][3]}, in
Godot's world (Y up, right-handed, like glTF).

Godot 3.2's editor does not exit after `--editor --quit` in a headless session, so the import
runs until its checksum file appears and is then stopped.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SCRIPT = """extends SceneTree

func find(node, cls):
\tif node.is_class(cls):
\t\treturn node
\tfor c in node.get_children():
\t\tvar r = find(c, cls)
\t\tif r != null:
\t\t\treturn r
\treturn null

func _init():
\tvar args = OS.get_cmdline_args()
\tvar out_path = args[args.size() - 2]
\tvar times = []
\tfor t in args[args.size() - 1].split(","):
\t\ttimes.append(float(t))
\tvar scene = load("res://asset.glb").instance()
\tget_root().add_child(scene)
\tvar skel = find(scene, "Skeleton")
\tvar player = find(scene, "AnimationPlayer")
\tvar names = []
\tvar parents = []
\tvar rests = []
\tfor i in range(skel.get_bone_count()):
\t\tnames.append(skel.get_bone_name(i))
\t\tparents.append(skel.get_bone_parent(i))
\t\t# get_bone_rest is relative to the parent bone: compose up the chain.
\t\tvar r = skel.get_bone_rest(i)
\t\tvar p = skel.get_bone_parent(i)
\t\twhile p >= 0:
\t\t\tr = skel.get_bone_rest(p) * r
\t\t\tp = skel.get_bone_parent(p)
\t\tr = skel.global_transform * r
\t\trests.append([r.origin.x, r.origin.y, r.origin.z])
\tvar anims = player.get_animation_list()
\tvar anim = player.get_animation(anims[0])
\tvar samples = []
\tplayer.play(anims[0])
\tfor t in times:
\t\tplayer.seek(t, true)
\t\tvar row = []
\t\tfor i in range(skel.get_bone_count()):
\t\t\tvar g = skel.global_transform * skel.get_bone_global_pose(i)
\t\t\trow.append([g.origin.x, g.origin.y, g.origin.z])
\t\tsamples.append(row)
\tvar f = File.new()
\tf.open(out_path, File.WRITE)
\tf.store_string(JSON.print({"bones": names, "parents": parents, "rest_origins": rests,
\t\t"animations": anims, "length": anim.length, "tracks": anim.get_track_count(),
\t\t"times": times, "bone_origins": samples}))
\tf.close()
\tquit()
"""


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--times", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--exact", action="store_true")
    a = ap.parse_args()
    godot = shutil.which("godot3-server")
    if godot is None:
        print("godot_check: godot3-server not found (tools/setup.sh installs it)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as d:
        proj = Path(d)
        shutil.copy(a.file, proj / "asset.glb")
        (proj / "project.godot").write_text('config_version=4\n[application]\nconfig/name="riggs check"\n')
        (proj / "check.gd").write_text(SCRIPT)
        if a.exact:
            (proj / "asset.glb.import").write_text(
                '[remap]\n\nimporter="scene"\n\n[params]\n\nanimation/fps=240\nanimation/optimizer/enabled=false\n')
        imp = subprocess.Popen([godot, "--path", str(proj), "--editor", "--quit"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            deadline = time.time() + 300
            while not list((proj / ".import").glob("asset.glb-*.md5")):
                if imp.poll() is not None or time.time() > deadline:
                    print("godot_check: the import did not finish", file=sys.stderr)
                    return 2
                time.sleep(0.5)
            time.sleep(1.0)
        finally:
            imp.kill()
            imp.wait()
        out = Path(a.out).resolve()
        run = subprocess.run([godot, "--path", str(proj), "-s", "check.gd", str(out), a.times],
                             capture_output=True, text=True, timeout=300)
        if run.returncode != 0 or not out.is_file():
            print(f"godot_check: the runtime failed:\n{run.stderr[-2000:]}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
