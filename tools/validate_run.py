"""Validates the assets of finished `riggs run` folders with the same readers the tests use:
the Khronos glTF-Validator on asset.glb (tools/gltf_validate.mjs) and UsdValidation plus a
UsdSkel skinning query on asset.usda.

    .venv/bin/python tools/validate_run.py RUN_DIR [RUN_DIR ...]

Prints one line per folder and exits 1 when any asset has a validation error.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

TOOLS = Path(__file__).resolve().parent


def gltf_report(glb: Path) -> dict:
    """The validator's report (errors and warnings once the documented splat exception is set aside)."""
    proc = subprocess.run(["node", str(TOOLS / "gltf_validate.mjs"), str(glb), "--json"], capture_output=True, text=True, timeout=600)
    if proc.returncode == 2:
        return {"errors": 1, "warnings": 0, "messages": [proc.stderr.strip()]}
    return json.loads(proc.stdout)


def usd_errors(usda: Path) -> list[str]:
    """UsdValidation errors on the stage (warnings are allowed)."""
    from pxr import Usd, UsdValidation

    stage = Usd.Stage.Open(str(usda))
    reg = UsdValidation.ValidationRegistry()
    ctx = UsdValidation.ValidationContext(reg.GetOrLoadAllValidators())
    return [f"{e.GetName()}: {e.GetMessage()}" for e in ctx.Validate(stage) if e.GetType() == UsdValidation.ValidationErrorType.Error]


def usd_report(usda: Path) -> dict:
    """UsdValidation errors, and whether UsdSkel can skin every skinned mesh at the first key."""
    from pxr import Usd, UsdSkel, Vt

    errors = usd_errors(usda)
    stage = Usd.Stage.Open(str(usda))
    cache = UsdSkel.Cache()
    skinned = 0
    for prim in stage.Traverse():
        if not prim.IsA(UsdSkel.Root):
            continue
        root = UsdSkel.Root(prim)
        cache.Populate(root, Usd.PrimDefaultPredicate)
        for binding in cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate):
            skel_query = cache.GetSkelQuery(binding.GetSkeleton())
            xf = skel_query.ComputeSkinningTransforms(Usd.TimeCode.EarliestTime())
            for target in binding.GetSkinningTargets():
                pts = Vt.Vec3fArray(list(target.GetPrim().GetAttribute("points").Get()))
                if not target.ComputeSkinnedPoints(xf, pts, Usd.TimeCode.EarliestTime()):
                    errors.append(f"{target.GetPrim().GetPath()}: UsdSkel could not skin it")
                skinned += 1
    if skinned == 0:
        errors.append("no skinned prim found")
    return {"errors": errors, "skinned_prims": skinned}


def main(folders: list[str]) -> int:
    bad = 0
    for f in map(Path, folders):
        glb, usda = f / "asset.glb", f / "asset.usda"
        if not glb.is_file() or not usda.is_file():
            print(f"{f}: asset.glb or asset.usda missing")
            bad += 1
            continue
        g = gltf_report(glb)
        u = usd_report(usda)
        ok = g["errors"] == 0 and g["warnings"] == 0 and not u["errors"]
        bad += not ok
        print(
            f"{f}: glTF {g['errors']} errors, {g['warnings']} warnings ({g.get('ignored', 0)} splat attributes set aside); "
            f"USD {len(u['errors'])} errors, {u['skinned_prims']} skinned prims {'OK' if ok else 'FAILED'}"
        )
        if not ok:
            for m in [m for m in g.get("messages") or [] if m.get("severity", 0) <= 1][:5] + u["errors"][:5]:
                print(f"    {m}")
    return 1 if bad else 0


if __name__ == "__main__":
    if len(sys.argv) < 2:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1:]))
