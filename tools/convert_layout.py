"""Rewrites a D-NeRF dataset (RGBA frames, transforms_{train,val,test}.json) in another layout
riggs reads, so that the readers and the capture normalisation can be checked against the
original: the same pictures and cameras must give the same run.

    python tools/convert_layout.py SRC DST --to nerfstudio
    python tools/convert_layout.py SRC DST --to colmap [--seed N]
    python tools/convert_layout.py SRC DST --to dnerf-every8 [--yaw DEG]
    python tools/convert_layout.py SRC DST --to colmap --no-turn

nerfstudio: RGB frames without alpha and a `masks/` folder beside them (white = object),
intrinsics as fl_x/fl_y/cx/cy, each frame's time, the splits as *_filenames.

colmap: a sparse model (`sparse/0/{cameras,images,points3D}.txt`, PINHOLE) beside `images/` and
`masks/`, with an arbitrary similarity (seeded rotation, scale and offset) applied to the world
and the poses written world-to-camera in OpenCV axes, as COLMAP's mapper leaves them. A COLMAP
model has no times or splits: riggs times its frames by their order and holds out every 8th,
so only the training frames are written, named in time order (their times must be evenly
spaced, as D-NeRF's training times are).

dnerf-every8: the D-NeRF training frames alone, with the split riggs gives a COLMAP model
(every 8th frame, i % 8 == 4, held out for testing): the reference the colmap layout is
compared against; --yaw turns its world about its up axis (Z, Blender's) by DEG degrees, and
--no-turn leaves the COLMAP world's rotation out of the similarity: together they separate
what the readers cost from what a world turned against the object's own axes costs. The `gt/`
folder is copied into each layout, moved by the same similarity.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np
from PIL import Image


def frames_of(src: Path, split: str) -> list[dict]:
    p = src / f"transforms_{split}.json"
    if not p.is_file():
        return []
    doc = json.loads(p.read_text())
    return [dict(f, camera_angle_x=doc["camera_angle_x"]) for f in doc["frames"]]


def image_path(src: Path, f: dict) -> Path:
    rel = f["file_path"]
    p = src / rel
    return p if p.suffix else p.with_suffix(".png")


def write_rgb_and_mask(src_png: Path, rgb_out: Path, mask_out: Path) -> tuple[int, int]:
    """The straight RGB of an RGBA frame and its alpha as an 8-bit mask."""
    a = np.asarray(Image.open(src_png).convert("RGBA"))
    Image.fromarray(a[..., :3]).save(rgb_out)
    Image.fromarray(a[..., 3]).save(mask_out)
    return a.shape[1], a.shape[0]


def focal(f: dict, w: int) -> float:
    return 0.5 * w / math.tan(0.5 * f["camera_angle_x"])


def to_nerfstudio(src: Path, dst: Path) -> None:
    (dst / "images").mkdir(parents=True)
    (dst / "masks").mkdir()
    frames, lists, size = [], {}, None
    for split in ["train", "val", "test"]:
        names = []
        for i, f in enumerate(frames_of(src, split)):
            name = f"{split}_{i:03d}.png"
            w, h = write_rgb_and_mask(image_path(src, f), dst / "images" / name, dst / "masks" / name)
            size = (w, h, focal(f, w))
            frames.append({"file_path": f"images/{name}", "time": f["time"], "transform_matrix": f["transform_matrix"]})
            names.append(f"images/{name}")
        if names:
            lists[f"{split}_filenames"] = names
    w, h, fl = size
    doc = {"fl_x": fl, "fl_y": fl, "cx": w / 2, "cy": h / 2, "w": w, "h": h, "camera_model": "PINHOLE",
           "frames": frames, **lists}
    (dst / "transforms.json").write_text(json.dumps(doc, indent=1))


def train_in_time_order(src: Path) -> list[dict]:
    frames = sorted(frames_of(src, "train"), key=lambda f: f["time"])
    t = np.array([f["time"] for f in frames])
    if len(t) > 2 and np.abs(np.diff(t) - (t[-1] - t[0]) / (len(t) - 1)).max() > 1e-4:
        sys.exit(f"{src}: training times are not evenly spaced; a COLMAP model cannot carry them")
    return frames


def random_similarity(seed: int) -> tuple[np.ndarray, float, np.ndarray]:
    rng = np.random.default_rng(seed)
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q, float(rng.uniform(0.2, 5.0)), rng.uniform(-4, 4, size=3)


def quat_wxyz(m: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    t = np.trace(m)
    if t > 0:
        s = 2 * math.sqrt(t + 1)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * math.sqrt(1 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0] * 4
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


def to_colmap(src: Path, dst: Path, seed: int, turn: bool) -> tuple[np.ndarray, float, np.ndarray]:
    (dst / "images").mkdir(parents=True)
    (dst / "masks").mkdir()
    (dst / "sparse" / "0").mkdir(parents=True)
    rot, scale, offset = random_similarity(seed)
    if not turn:
        rot = np.eye(3)
    lines, size = [], None
    for i, f in enumerate(train_in_time_order(src)):
        name = f"frame_{i:04d}.png"
        w, h = write_rgb_and_mask(image_path(src, f), dst / "images" / name, dst / "masks" / name)
        size = (w, h, focal(f, w))
        m = np.array(f["transform_matrix"], dtype=np.float64)
        # OpenGL camera-to-world -> OpenCV axes, then into the moved world.
        r_c2w = rot @ m[:3, :3] @ np.diag([1.0, -1.0, -1.0])
        centre = scale * (rot @ m[:3, 3]) + offset
        r_w2c = r_c2w.T
        t = -r_w2c @ centre
        q = quat_wxyz(r_w2c)
        lines.append(f"{i + 1} {' '.join(f'{v:.17g}' for v in q)} {' '.join(f'{v:.17g}' for v in t)} 1 {name}\n\n")
    w, h, fl = size
    (dst / "sparse/0/cameras.txt").write_text(f"# Camera list\n1 PINHOLE {w} {h} {fl:.17g} {fl:.17g} {w / 2} {h / 2}\n")
    (dst / "sparse/0/images.txt").write_text("# Image list\n" + "".join(lines))
    (dst / "sparse/0/points3D.txt").write_text("# 3D point list\n")
    return rot, scale, offset


def yaw(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def to_dnerf_every8(src: Path, dst: Path, yaw_deg: float) -> tuple[np.ndarray, float, np.ndarray] | None:
    turn = np.eye(4)
    turn[:3, :3] = yaw(yaw_deg)
    frames = train_in_time_order(src)
    splits = {"train": [], "test": []}
    for i, f in enumerate(frames):
        splits["test" if len(frames) >= 16 and i % 8 == 4 else "train"].append(f)
    for split, fs in splits.items():
        (dst / split).mkdir(parents=True)
        out = []
        for i, f in enumerate(fs):
            shutil.copy(image_path(src, f), dst / split / f"r_{i:03d}.png")
            m = (turn @ np.asarray(f["transform_matrix"], dtype=np.float64)).tolist()
            out.append({"file_path": f"./{split}/r_{i:03d}", "time": f["time"], "transform_matrix": m})
        doc = {"camera_angle_x": fs[0]["camera_angle_x"], "frames": out}
        (dst / f"transforms_{split}.json").write_text(json.dumps(doc, indent=1))
    return (turn[:3, :3], 1.0, np.zeros(3)) if yaw_deg else None


def copy_gt(src: Path, dst: Path, sim: tuple[np.ndarray, float, np.ndarray] | None) -> None:
    """gt/joints.json (joint heads and tails in the file's world), moved by `sim` when given."""
    g = src / "gt" / "joints.json"
    if not g.is_file():
        return
    (dst / "gt").mkdir(exist_ok=True)
    doc = json.loads(g.read_text())
    if sim is not None:
        rot, scale, offset = sim
        move = lambda a: (scale * (np.asarray(a, dtype=np.float64) @ rot.T) + offset).tolist()
        doc["rest_joint_heads"] = move(doc["rest_joint_heads"])
        for split in doc["splits"].values():
            for k in ["joint_heads", "joint_tails"]:
                if k in split:
                    split[k] = move(split[k])
    (dst / "gt" / "joints.json").write_text(json.dumps(doc))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", type=Path)
    ap.add_argument("dst", type=Path)
    ap.add_argument("--to", choices=["nerfstudio", "colmap", "dnerf-every8"], required=True)
    ap.add_argument("--seed", type=int, default=7, help="the COLMAP world's similarity")
    ap.add_argument("--no-turn", action="store_true", help="COLMAP: scale and move the world, do not turn it")
    ap.add_argument("--yaw", type=float, default=0.0, help="dnerf-every8: turn the world about Z by DEG")
    a = ap.parse_args()
    if a.dst.exists():
        shutil.rmtree(a.dst)
    sim = None
    if a.to == "nerfstudio":
        to_nerfstudio(a.src, a.dst)
    elif a.to == "colmap":
        sim = to_colmap(a.src, a.dst, a.seed, not a.no_turn)
    else:
        sim = to_dnerf_every8(a.src, a.dst, a.yaw)
    copy_gt(a.src, a.dst, sim)
    report = {"layout": a.to, "dst": str(a.dst)}
    if sim is not None:
        report["similarity"] = {"rotation": sim[0].tolist(), "scale": sim[1], "offset": sim[2].tolist()}
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
