"""The real-capture path end to end: Blender films CesiumMan walking in a textured room with a
handheld-like camera (tools/render_capture.py: an MP4, its masks, the true cameras and joints),
`riggs prepare` turns the MP4 into a dataset with COLMAP's cameras, and those cameras are
checked against the truth after a similarity alignment fitted to the cameras' orientations and
centres, and frame to frame; then
`riggs run --quick` runs on the prepared capture and on the same capture read with its true
cameras. Bad videos get clear errors and leave nothing behind."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from conftest import TOOLS_DIR, run_riggs

sys.path.insert(0, str(TOOLS_DIR))
from capture_check import compare, poses  # noqa: E402  (tools/ is not a package)

# At 200 px COLMAP registered 17 of the 24 frames; at 320 every one.
FRAMES, SIZE = 24, 320


@pytest.fixture(scope="module")
def capture(shared, tmp_path_factory):
    for tool in ("ffmpeg", "colmap"):
        if shutil.which(tool) is None:
            pytest.fail(f"{tool} missing: run `bash tools/setup.sh`")
    out = tmp_path_factory.mktemp("capture") / "cesium"
    proc = subprocess.run([sys.executable, str(TOOLS_DIR / "render_capture.py"),
                           str(shared / "data" / "gltf" / "CesiumMan.glb"), "--out", str(out),
                           "--frames", str(FRAMES), "--size", str(SIZE)],
                          capture_output=True, text=True, timeout=1200)
    if proc.returncode != 0:
        pytest.fail(f"render_capture.py failed:\n{proc.stderr[-3000:]}")
    return out


@pytest.fixture(scope="module")
def prepared(capture):
    ds = capture.parent / "prepared"
    proc = run_riggs("-q", "prepare", capture / "capture.mp4", "--masks", capture / "masks", "--out", ds,
                     "--json", timeout=900)
    return ds, json.loads(proc.stdout)


def test_prepare_recovers_the_true_cameras(capture, prepared):
    ds, report = prepared
    assert report["frames"] == FRAMES and report["registered"] == FRAMES, report
    for f in ["transforms.json", "cameras.png", "sparse/0"]:
        assert (ds / f).exists(), f
    truth = json.loads((capture / "transforms.json").read_text())
    got = json.loads((ds / "transforms.json").read_text())
    assert len(got["frames"]) == FRAMES
    c = compare(poses(truth), poses(got))
    assert c["frames"] == FRAMES
    rot_err, centre_err = c["rotation_deg_max_pose_aligned"], c["centre_pct_max_pose_aligned"]
    rel_err = c["relative_rotation_deg_max"]
    print(f"COLMAP vs truth over {FRAMES} frames: rotation {rot_err:.3f} deg (pose-aligned; "
          f"{c['rotation_deg_max']:.3f} aligned by the centres alone), {rel_err:.3f} deg between frames, "
          f"centres {centre_err:.3f} % of the path")
    # The path is nearly planar, so the centres alone leave the alignment's turn about its
    # long axis loose (measured 4.9 degrees); the orientations fix it. Guards, not goals.
    assert rot_err < 4.0, f"rotation error {rot_err:.2f} deg"
    assert rel_err < 4.0, f"relative rotation error {rel_err:.2f} deg"
    assert centre_err < 5.0, f"centre error {centre_err:.2f} % of the camera path"
    info = json.loads(run_riggs("info", ds, "--json").stdout)
    assert info["kind"] == "nerfstudio" and info["cameras"] == FRAMES
    # COLMAP's scale is nobody's: riggs says so rather than export it as metres.
    assert "arbitrary" in info["units"], info["units"]


def test_run_on_the_prepared_capture_matches_the_true_cameras(capture, prepared, tmp_path):
    ds, _ = prepared
    # The true joints moved into the prepared world by the cameras' pose alignment.
    subprocess.run([sys.executable, str(TOOLS_DIR / "capture_check.py"), str(capture), str(ds), "--write-gt"],
                   check=True, capture_output=True)
    psnr, cd = {}, {}
    for name, data in [("prepared", ds), ("true", capture)]:
        proc = run_riggs("-q", "run", data, "--out", tmp_path / name, "--quick", "--iterations", "1500",
                         "--finetune", "200", "--json", timeout=1200)
        m = json.loads(proc.stdout.strip().splitlines()[-1])
        psnr[name], cd[name] = m["psnr_skinned"], m["cd_j2j_pct"]
        assert m["joints"] >= 2, m
    print(f"skinned test PSNR, prepared vs true cameras: {psnr['prepared']:.2f} / {psnr['true']:.2f} dB; "
          f"CD-J2J {cd['prepared']:.2f} / {cd['true']:.2f} %")
    # Both skeletons are scored against the truth, each in its own world.
    assert cd["prepared"] is not None and cd["true"] is not None, cd
    assert cd["prepared"] < 20 and cd["true"] < 20, cd
    # Measured 39.76 against 39.83 dB: the goal is within 1 dB.
    assert psnr["prepared"] > psnr["true"] - 1.0, psnr


def test_bad_videos_are_clear_errors_and_leave_nothing(tmp_path):
    if shutil.which("ffmpeg") is None or shutil.which("colmap") is None:
        pytest.fail("ffmpeg or colmap missing: run `bash tools/setup.sh`")
    fake = tmp_path / "notavideo.mp4"
    fake.write_text("hello")
    out = tmp_path / "ds"
    proc = run_riggs("prepare", fake, "--key", "green", "--out", out, check=False)
    assert proc.returncode != 0 and "reading the video" in proc.stderr, proc.stderr
    assert not out.exists() and not list(tmp_path.glob(".ds*"))
    # A flat grey video: frames come out, but COLMAP finds nothing to register.
    flat = tmp_path / "flat.mp4"
    subprocess.run(["ffmpeg", "-v", "error", "-f", "lavfi", "-i", "color=c=gray:s=64x64:d=1:r=10",
                    "-pix_fmt", "yuv420p", str(flat)], check=True)
    proc = run_riggs("prepare", flat, "--key", "green", "--out", out, check=False)
    assert proc.returncode != 0 and "COLMAP" in proc.stderr, proc.stderr
    assert not out.exists() and not list(tmp_path.glob(".ds*"))
    proc = run_riggs("prepare", flat, "--out", out, check=False)
    assert proc.returncode != 0 and "--masks" in proc.stderr and "--key" in proc.stderr, proc.stderr
