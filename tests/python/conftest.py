"""Shared fixtures for the Python validators of riggs.

- `riggs`: Path of the riggs binary (RIGGS_BIN, else target/debug/riggs); `run_riggs(*args)`
  runs it and returns the CompletedProcess.
- `shared`: Path of ../shared (the project's test data beside the repo), or a skip saying so.
- `read_ground_truth(dir)`: the ground-truth folder format (ground_truth.json + raw
  little-endian binaries) as numpy arrays, sizes checked against the JSON.
- `three_skin(asset, times)`: three.js' own skinning of a glTF at given times (tools/three_skin.mjs).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
SHARED_DIR = REPO_ROOT.parent / "shared"
TOOLS_DIR = REPO_ROOT / "tools"


def riggs_path() -> Path:
    """The riggs binary under test: $RIGGS_BIN, else the dev build."""
    env = os.environ.get("RIGGS_BIN")
    return Path(env).resolve() if env else REPO_ROOT / "target" / "debug" / "riggs"


def run_riggs(*args, check: bool = True, timeout: float = 300) -> subprocess.CompletedProcess:
    """Runs riggs with `args`; with check, a non-zero exit fails the test showing stderr."""
    exe = riggs_path()
    if not exe.is_file():
        pytest.fail(f"riggs binary not found at {exe}: run `cargo build` or set RIGGS_BIN")
    cmd = [str(exe), *map(str, args)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if check and proc.returncode != 0:
        pytest.fail(
            f"`{' '.join(cmd)}` exited {proc.returncode}\n--- stdout\n{proc.stdout}\n--- stderr\n{proc.stderr}"
        )
    return proc


@pytest.fixture(scope="session")
def riggs() -> Path:
    """Path of the riggs binary; fails (not skips) when it is missing, since CI builds it."""
    exe = riggs_path()
    if not exe.is_file():
        pytest.fail(f"riggs binary not found at {exe}: run `cargo build` or set RIGGS_BIN")
    return exe


@pytest.fixture(name="run_riggs", scope="session")
def run_riggs_fixture():
    """The run_riggs helper as a fixture."""
    return run_riggs


@pytest.fixture(scope="session")
def shared() -> Path:
    """../shared relative to the repo root; skips with a clear message when it is absent."""
    if not SHARED_DIR.is_dir():
        pytest.skip(f"shared test data not found at {SHARED_DIR} (expected ../shared beside the repo)")
    return SHARED_DIR


def pytest_report_header(config):
    found = "found" if SHARED_DIR.is_dir() else "ABSENT: tests that need it are skipped"
    return [f"riggs binary: {riggs_path()}", f"shared data: {SHARED_DIR} ({found})"]


@dataclass
class GroundTruth:
    """One ground-truth folder read with numpy (see src/scene/ground_truth.rs)."""

    meta: dict
    times: np.ndarray  # (T,) float64 seconds
    joint_names: list
    parents: np.ndarray  # (J,) int, -1 = root, parents before children
    rest_joints: np.ndarray  # (J, 3)
    points: np.ndarray  # (T, N, 3) float32
    faces: np.ndarray  # (F, 3) uint32
    joint_positions: np.ndarray  # (T, J, 3) float32
    joint_transforms: np.ndarray  # (T, J, 4, 4) float32, M[row, col] (files are column-major)
    weight_joints: np.ndarray  # (N, K) uint32
    weights: np.ndarray  # (N, K) float32

    @property
    def diagonal(self) -> float:
        """Bounding-box diagonal over all frames, the scale for relative tolerances."""
        pts = self.points.reshape(-1, 3)
        return float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))


def _read_raw(path: Path, dtype: str, shape: tuple) -> np.ndarray:
    want = int(np.prod(shape)) * np.dtype(dtype).itemsize
    have = path.stat().st_size
    if have != want:
        raise AssertionError(f"{path}: {have} bytes, ground_truth.json implies {want} for shape {shape}")
    return np.fromfile(path, dtype=dtype).reshape(shape)


def read_ground_truth(folder) -> GroundTruth:
    """Reads a ground-truth folder, checking every binary's size against ground_truth.json."""
    folder = Path(folder)
    meta = json.loads((folder / "ground_truth.json").read_text())
    if meta.get("format") != "riggs-ground-truth" or meta.get("version") != 1:
        raise AssertionError(f"{folder}/ground_truth.json: format/version {meta.get('format')}/{meta.get('version')}")
    t, n, j, k = (int(meta[key]) for key in ("frames", "elements", "joints", "k"))
    files = meta["files"]
    faces_path = folder / files["faces"]
    face_bytes = faces_path.stat().st_size
    if face_bytes % 12:
        raise AssertionError(f"{faces_path}: {face_bytes} bytes is not a whole number of u32 triangles")
    times = np.asarray(meta["times"], dtype=np.float64)
    if times.shape != (t,):
        raise AssertionError(f"{folder}/ground_truth.json: {times.size} times for {t} frames")
    transforms = _read_raw(folder / files["joint_transforms"], "<f4", (t, j, 4, 4))
    return GroundTruth(
        meta=meta,
        times=times,
        joint_names=list(meta["joint_names"]),
        parents=np.asarray(meta["parents"], dtype=np.int64),
        rest_joints=np.asarray(meta["rest_joints"], dtype=np.float64).reshape(j, 3),
        points=_read_raw(folder / files["points"], "<f4", (t, n, 3)),
        faces=_read_raw(faces_path, "<u4", (face_bytes // 12, 3)),
        joint_positions=_read_raw(folder / files["joint_positions"], "<f4", (t, j, 3)),
        joint_transforms=np.swapaxes(transforms, -1, -2),
        weight_joints=_read_raw(folder / files["weight_joints"], "<u4", (n, k)),
        weights=_read_raw(folder / files["weights"], "<f4", (n, k)),
    )


def three_skin(asset, times, out_json, clip=None) -> dict:
    """Runs tools/three_skin.mjs; returns its JSON with each mesh's "positions" as (T, V, 3)
    and "joint_positions" as (T, J, 3) float64 arrays."""
    node = shutil.which("node")
    script = TOOLS_DIR / "three_skin.mjs"
    if node is None or not (TOOLS_DIR / "node_modules" / "three").is_dir():
        pytest.fail("node or tools/node_modules/three missing: run `bash tools/setup.sh`")
    cmd = [node, str(script), str(asset), "--times", ",".join(repr(float(x)) for x in times), "--out", str(out_json)]
    if clip is not None:
        cmd += ["--clip", str(clip)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        pytest.fail(f"three_skin.mjs failed ({proc.returncode}) on {asset}:\n{proc.stderr}")
    data = json.loads(Path(out_json).read_text())
    for mesh in data["meshes"]:
        for key in ("positions", "joint_positions"):
            mesh[key] = np.asarray(mesh[key], dtype=np.float64).reshape(len(data["times"]), -1, 3)
    return data


@pytest.fixture(scope="session")
def cesium_quick_run(shared, tmp_path_factory):
    """`riggs run --quick` on the CesiumMan video (with a short fine-tune): (run folder, metrics)."""
    out = tmp_path_factory.mktemp("cesium-quick")
    proc = run_riggs("run", shared / "data" / "video" / "cesiumman", "--out", out, "--quick",
                     "--finetune", "100", "--json", "-q", timeout=1800)
    return out, json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def jumping_jack_run(tmp_path_factory):
    """A small jumping-jack video and a short quick run on it: (dataset, run folder, metrics)."""
    root = tmp_path_factory.mktemp("jumping-jack")
    data = root / "data"
    run_riggs("synth", "--creature", "jumpingjack", "--frames", "16", "--size", "64", "--samples", "1",
              "--out", data, "-q")
    out = root / "run"
    proc = run_riggs("run", data, "--out", out, "--quick", "--iterations", "1200", "--finetune", "100",
                     "--json", "-q", timeout=900)
    return data, out, json.loads(proc.stdout)


def riggs_dump(src, glb, times, *extra) -> dict:
    """`riggs export SRC --glb GLB --dump-skinned TIMES`: riggs' own skinning of the file as
    written, with "mesh" (T, V, 3) and "joints" (T, J, 3) arrays."""
    dump = Path(glb).with_suffix(".dump.json")
    run_riggs("export", src, "--glb", glb, "--dump-skinned", ",".join(repr(float(t)) for t in times),
              "--dump-out", dump, "--json", *extra)
    d = json.loads(dump.read_text())
    d["mesh"] = np.asarray(d["mesh"], dtype=np.float64).reshape(len(times), -1, 3)
    d["joints"] = np.asarray(d["joints"], dtype=np.float64).reshape(len(times), -1, 3)
    return d
