"""How well COLMAP (through `riggs prepare`) recovered a rendered capture's cameras: the
prepared dataset's camera centres aligned to the true ones by a similarity (Umeyama), then the
largest rotation error in degrees and the largest centre error in % of the true camera path's
extent, over frames matched by file name.

    .venv/bin/python tools/capture_check.py CAPTURE_DIR PREPARED_DIR [--write-gt]

CAPTURE_DIR is what tools/render_capture.py wrote (its transforms.json holds the true cameras);
PREPARED_DIR what `riggs prepare` wrote. Prints one JSON object. --write-gt also writes the
true joints, moved into the prepared world by the inverse of the same alignment, as
PREPARED_DIR/gt/joints.json, so that `riggs run` on the prepared capture scores its skeleton
(CD-J2J) against the truth in its own world.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def umeyama(src: np.ndarray, dst: np.ndarray):
    """Scale s, rotation R, translation t minimising |s R src + t - dst|^2."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, d, vt = np.linalg.svd(b.T @ a / len(src))
    fix = np.eye(3)
    fix[2, 2] = np.sign(np.linalg.det(u @ vt))
    r = u @ fix @ vt
    s = (d * np.diag(fix)).sum() / (a ** 2).sum(1).mean()
    return s, r, md - s * r @ ms


def poses(transforms: dict) -> dict:
    """File name -> (centre, rotation) of each frame."""
    out = {}
    for f in transforms["frames"]:
        m = np.asarray(f["transform_matrix"], dtype=np.float64)
        out[Path(f["file_path"]).name] = (m[:3, 3], m[:3, :3])
    return out


def compare(truth: dict, got: dict) -> dict:
    names = sorted(set(truth) & set(got))
    ct = np.array([truth[n][0] for n in names])
    cg = np.array([got[n][0] for n in names])
    s, r, t = umeyama(cg, ct)
    aligned = (s * (r @ cg.T)).T + t
    extent = np.linalg.norm(ct.max(0) - ct.min(0))
    rot = [np.degrees(np.arccos(np.clip((np.trace((r @ got[n][1]).T @ truth[n][1]) - 1) / 2, -1, 1)))
           for n in names]
    return {"similarity": (s, r, t), "frames": len(names), "rotation_deg_max": float(max(rot)), "rotation_deg_mean": float(np.mean(rot)),
            "centre_pct_max": float(100 * np.linalg.norm(aligned - ct, axis=1).max() / extent),
            "centre_pct_mean": float(100 * np.linalg.norm(aligned - ct, axis=1).mean() / extent)}


def write_gt(cap: Path, prep: Path, sim) -> None:
    """The true joints in the prepared world: x_prepared = R^T (x_true - t) / s."""
    s, r, t = sim
    doc = json.loads((cap / "gt" / "joints.json").read_text())
    for split in doc["splits"].values():
        heads = np.asarray(split["joint_heads"], dtype=np.float64)
        split["joint_heads"] = (((heads - t) @ r) / s).tolist()
    (prep / "gt").mkdir(exist_ok=True)
    (prep / "gt" / "joints.json").write_text(json.dumps(doc))


def main() -> int:
    args = [a for a in sys.argv[1:] if a != "--write-gt"]
    if len(args) != 2:
        sys.exit(__doc__)
    cap, prep = Path(args[0]), Path(args[1])
    truth = poses(json.loads((cap / "transforms.json").read_text()))
    got = poses(json.loads((prep / "transforms.json").read_text()))
    report = compare(truth, got)
    sim = report.pop("similarity")
    if "--write-gt" in sys.argv:
        write_gt(cap, prep, sim)
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
