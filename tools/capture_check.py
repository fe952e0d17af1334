"""How well COLMAP (through `riggs prepare`) recovered a rendered capture's cameras, over
frames matched by file name: the prepared dataset's camera centres aligned to the true ones by a
similarity (Umeyama), then the rotation error in degrees and the centre error in % of the true
camera path's extent (mean and max); the same after a similarity whose rotation is fitted to the
cameras' orientations as well ("pose-aligned"); and the relative rotation error between every
pair of frames, which needs no alignment.

A handheld path around an object is nearly planar, and centres on a plane (or a line) leave the
alignment's turn about the path's long axis to noise: on the rendered CesiumMan capture the
centres-only fit is turned 4.9 degrees from the orientations' fit while the cameras' own
rotations agree with the truth to 1 degree. The pose-aligned similarity is the one that moves
the true joints (--write-gt).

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


def nearest_rotation(m: np.ndarray):
    """The rotation nearest m (a reflection folded out of the smallest singular direction),
    and m's singular values signed as that rotation uses them."""
    u, d, vt = np.linalg.svd(m)
    fix = np.eye(3)
    fix[2, 2] = np.sign(np.linalg.det(u @ vt))
    return u @ fix @ vt, d * np.diag(fix)


def umeyama(src: np.ndarray, dst: np.ndarray):
    """Scale s, rotation R, translation t minimising |s R src + t - dst|^2."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    r, d = nearest_rotation(b.T @ a / len(src))
    s = d.sum() / (a ** 2).sum(1).mean()
    return s, r, md - s * r @ ms


def angle(r: np.ndarray) -> float:
    """The angle of rotation matrix r in degrees."""
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))


def pose_similarity(cg: np.ndarray, ct: np.ndarray, rg: list, rt: list):
    """Scale s, rotation R, translation t with R the rotation nearest every R_true R_got^T
    (the orientations fix it whatever the centres' layout), s and t then the least squares fit
    of the centres."""
    r, _ = nearest_rotation(sum(b @ a.T for a, b in zip(rg, rt)))
    a, b = cg - cg.mean(0), ct - ct.mean(0)
    s = float(np.sum(b * (a @ r.T)) / np.sum(a * a))
    return s, r, ct.mean(0) - s * r @ cg.mean(0)


def poses(transforms: dict) -> dict:
    """File name -> (centre, rotation) of each frame."""
    out = {}
    for f in transforms["frames"]:
        m = np.asarray(f["transform_matrix"], dtype=np.float64)
        out[Path(f["file_path"]).name] = (m[:3, 3], m[:3, :3])
    return out


def errors(sim, names: list, truth: dict, got: dict, extent: float) -> tuple:
    """Rotation errors (degrees) and centre errors (% of extent) of got moved by sim."""
    s, r, t = sim
    rot = [angle((r @ got[n][1]).T @ truth[n][1]) for n in names]
    centre = [100 * np.linalg.norm(s * r @ got[n][0] + t - truth[n][0]) / extent for n in names]
    return rot, centre


def compare(truth: dict, got: dict) -> dict:
    names = sorted(set(truth) & set(got))
    ct = np.array([truth[n][0] for n in names])
    cg = np.array([got[n][0] for n in names])
    extent = np.linalg.norm(ct.max(0) - ct.min(0))
    report = {"frames": len(names)}
    centres = umeyama(cg, ct)
    posed = pose_similarity(cg, ct, [got[n][1] for n in names], [truth[n][1] for n in names])
    for tag, sim in (("", centres), ("_pose_aligned", posed)):
        rot, centre = errors(sim, names, truth, got, extent)
        report |= {f"rotation_deg_max{tag}": max(rot), f"rotation_deg_mean{tag}": float(np.mean(rot)),
                   f"centre_pct_max{tag}": max(centre), f"centre_pct_mean{tag}": float(np.mean(centre))}
    rel = [angle((got[a][1].T @ got[b][1]).T @ (truth[a][1].T @ truth[b][1]))
           for i, a in enumerate(names) for b in names[i + 1:]]
    report |= {"relative_rotation_deg_mean": float(np.mean(rel)) if rel else 0.0,
               "relative_rotation_deg_max": float(max(rel)) if rel else 0.0,
               "alignments_differ_deg": angle(centres[1].T @ posed[1]), "similarity": posed}
    return report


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
