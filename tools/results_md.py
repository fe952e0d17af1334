"""Writes docs/RESULTS.md (to stdout) from the measurements tools/results.sh leaves in a folder,
and refreshes the README's summary table (between its `<!-- results -->` and
`<!-- /results -->` markers) from the default-preset video runs.

    .venv/bin/python tools/results_md.py target/results > docs/RESULTS.md

Every table says which commit and CPU produced it (the section's meta.json); sections that were
not measured are left out.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ZOO = ["snake", "jumpingjack", "quadruped", "robotarm", "walker"]


def meta_line(d: Path) -> str:
    m = json.loads((d / "meta.json").read_text())
    return f"Commit `{m['commit']}`, {m['cpu']} ({m['cores']} cores), {m['date']}: `{m['command']}`."


def last_json(p: Path) -> dict:
    """The last line of a file as JSON: tools that also log to stdout (Blender) print their
    report last."""
    return json.loads(p.read_text().strip().splitlines()[-1])


def num(v, fmt="{:.2f}"):
    return "-" if v is None else fmt.format(v)


def rig_section(d: Path) -> list[str]:
    out = ["## Rigging from known motion", "", meta_line(d),
           "RMSE and distances in % of the bounding-box diagonal; GT moving: joints whose transform moves.", "",
           "| input | joints | GT moving | RMSE | held-out | CD-J2J | CD-J2B | CD-B2B | leaves reached | s |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name in ["CesiumMan", "RiggedFigure", *ZOO]:
        p = d / f"{name}.json"
        if not p.is_file():
            continue
        m = json.loads(p.read_text())
        joints = f"{m['joints']}" + (f" ({m['sliding_joints']} sliding)" if m.get("sliding_joints") else "")
        out.append(f"| {name} | {joints} | {num(m.get('gt_moving_joints'), '{}')} | {num(m['rmse_pct'], '{:.3f}')} "
                   f"| {num(m.get('rmse_heldout_pct'), '{:.3f}')} | {num(m.get('cd_j2j_pct'))} | {num(m.get('cd_j2b_pct'))} "
                   f"| {num(m.get('cd_b2b_pct'))} | {num(m.get('leaf_recall'), '{:.2f}')} | {m['seconds']:.2f} |")
    return out + [""]


def row_label(d: Path, name: str) -> str:
    """The row's name, with its commit when it was re-measured later than its section
    (tools/results.sh --rows leaves NAME.commit beside the row)."""
    c = d / f"{name}.commit"
    return f"{name} (at `{c.read_text().strip()}`)" if c.is_file() else name


def video_rows(d: Path):
    """(name, run metrics, asset metrics or {}) of each measured video of a section."""
    for name in [*ZOO, "cesiumman"]:
        p = d / f"{name}.json"
        if not p.is_file() or p.stat().st_size == 0:
            continue
        a = {}
        ap = d / f"{name}.asset.json"
        if ap.is_file() and ap.stat().st_size:
            a = last_json(ap)
        yield name, json.loads(p.read_text()), a


def video_section(d: Path, title: str) -> list[str]:
    out = [f"## {title}", "", meta_line(d),
           "Test PSNR/SSIM on the held-out cameras; skinned: the exported rig driving the Gaussians "
           "(in brackets before RigGS stage 2); asset: the exported GLB's textured mesh drawn by Blender from "
           "the same cameras (tools/asset_psnr.py), with its silhouette IoU against the masks and its "
           "connected parts; joints against the truth's moving joints; CD-J2J in % of the "
           "diagonal; s: the whole run; MiB: peak resident memory.", "",
           "| dataset | node dB | node SSIM | skinned dB (before) | skinned SSIM | asset dB | IoU | parts | joints / GT moving | CD-J2J | leaves reached | farthest leaf | s | MiB |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, m, a in video_rows(d):
        mib = "-"
        t = d / f"{name}.time"
        if t.is_file():
            kb = t.read_text().split()[0]
            mib = f"{int(kb) / 1024:.0f}"
        gt = m["rig"].get("gt_moving_joints")
        parts = m.get("surface", {}).get("parts")
        label = row_label(d, name)
        out.append(f"| {label} | {num(m['psnr_nodes'])} | {num(m['ssim_nodes'], '{:.3f}')} | {num(m['psnr_skinned'])} "
                   f"({num(m['psnr_skinned_before_finetune'])}) | {num(m['ssim_skinned'], '{:.3f}')} | {num(a.get('psnr_asset'))} "
                   f"| {num(a.get('silhouette_iou'), '{:.3f}')} | {num(parts, '{}')} | {m['joints']} / {num(gt, '{}')} "
                   f"| {num(m.get('cd_j2j_pct'))} | {num(m.get('leaf_recall'), '{:.2f}')} | {num(m.get('leaf_worst_pct'))} "
                   f"| {m['seconds']:.0f} | {mib} |")
    return out + [""]


def render_section(d: Path) -> list[str]:
    doc = json.loads((d / "bench.json").read_text())
    out = ["## Renderer", "", meta_line(d),
           f"wgpu adapter: {doc.get('adapter') or 'none'}. Per frame: forward, backward, and the CPU's "
           "projection, binning (depth sort + tiles) and blend; peak resident memory.", "",
           "| size | Gaussians | backend | threads | fwd ms | bwd ms | fwd+bwd ms | proj ms | bin ms | blend ms | MiB |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in doc["rows"]:
        cpu = r["backend"] == "cpu"
        part = lambda k: f"{r[k]:.2f}" if cpu else "-"
        out.append(f"| {r['width']}x{r['height']} | {r['gaussians']} | {r['backend']} | {r['threads']} | {r['forward_ms']:.2f} "
                   f"| {r['backward_ms']:.2f} | {r['forward_ms'] + r['backward_ms']:.2f} | {part('project_ms')} | {part('bin_ms')} "
                   f"| {part('blend_ms')} | {r['peak_mib']:.0f} |")
    return out + [""]


def text_section(d: Path, title: str, what: str) -> list[str]:
    return [f"## {title}", "", meta_line(d), what, "", "```text", (d / "bench.txt").read_text().rstrip(), "```", ""]


def fuzz_section(d: Path) -> list[str]:
    out = ["## Fuzzing", "", meta_line(d),
           "Each reader's libFuzzer target (fuzz/), 1 s per input, 2 GiB of memory, debug assertions on; "
           "coverage: libFuzzer's edge count at the end; found: inputs that crashed, hung or ran out of "
           "memory in this run (each fixed and replayed by tests/fuzz_regressions.rs).", "",
           "| target | seconds | executions | coverage | features | corpus | found |",
           "| --- | --- | --- | --- | --- | --- | --- |"]
    for p in sorted(d.glob("*.json")):
        if p.name == "meta.json":
            continue
        r = json.loads(p.read_text())
        name = f"{r['target']} (at `{r['commit']}`)" if r.get("commit") else r["target"]
        out.append(f"| {name} | {r['seconds']} | {r['executions']:,} | {r['coverage']} | {r['features']} "
                   f"| {r['corpus']} | {r['artifacts']} |")
    return out + [""]


def fuzz_totals_section(runs: Path) -> list[str]:
    """Every recorded run (tools/fuzz.sh --record) summed per target: the long runs add up."""
    rows = [json.loads(line) for line in runs.read_text().splitlines() if line.strip()]
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["target"], []).append(r)
    out = ["## Fuzzing, every recorded run", "",
           f"All runs in `docs/fuzz_runs.jsonl` ({len(rows)} runs, {rows[0]['date'][:10]} to {rows[-1]['date'][:10]}, "
           f"{', '.join(sorted({r['cpu'] for r in rows}))}), summed per target; each run went on from the corpus the "
           "last one left. Goal per target: 10 million executions or one hour in total, nothing found open. "
           "Coverage and corpus: the latest run's.", "",
           "| target | runs | seconds | executions | commits | coverage | corpus | found |",
           "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for t in sorted(by):
        rs = by[t]
        secs = sum(r["seconds"] for r in rs)
        execs = sum(r["executions"] for r in rs)
        commits = ", ".join(dict.fromkeys(f"`{r['commit']}`" for r in rs))
        met = " (goal met)" if secs >= 3600 or execs >= 10_000_000 else ""
        out.append(f"| {t} | {len(rs)} | {secs:,}{met} | {execs:,} | {commits} | {rs[-1]['coverage']} "
                   f"| {rs[-1]['corpus']} | {sum(r['found'] for r in rs)} |")
    return out + [""]


def capture_section(d: Path) -> list[str]:
    cams = json.loads((d / "cameras.json").read_text())
    prep = json.loads((d / "prepare.json").read_text())
    render = last_json(d / "render.json")
    out = ["## A rendered handheld capture through riggs prepare", "", meta_line(d),
           f"CesiumMan filmed in a textured room by tools/render_capture.py ({render['frames']} frames, "
           f"{render['size']} px, {render['seconds']} s of Cycles); `riggs prepare` on its MP4 and masks: "
           f"{prep['registered']} of {prep['frames']} frames registered by COLMAP in "
           f"{sum(s for _, s in prep['seconds']):.1f} s. Its cameras against the true ones "
           "(tools/capture_check.py), after a similarity alignment of the centres (Umeyama): rotation "
           f"{cams['rotation_deg_mean']:.2f} degrees mean, {cams['rotation_deg_max']:.2f} max; centres "
           f"{cams['centre_pct_mean']:.2f} % of the camera path mean, {cams['centre_pct_max']:.2f} max. The path is "
           "nearly planar, which leaves that alignment's turn about the path's long axis to noise: a similarity "
           f"whose rotation is fitted to the cameras' orientations too is turned {cams['alignments_differ_deg']:.1f} "
           f"degrees from it, and after it the rotation error is {cams['rotation_deg_mean_pose_aligned']:.2f} degrees "
           f"mean, {cams['rotation_deg_max_pose_aligned']:.2f} max, centres {cams['centre_pct_mean_pose_aligned']:.2f} % "
           f"mean, {cams['centre_pct_max_pose_aligned']:.2f} max; between pairs of frames (no alignment) the "
           f"rotation error is {cams['relative_rotation_deg_mean']:.2f} degrees mean, "
           f"{cams['relative_rotation_deg_max']:.2f} max. `riggs run --quick` on both; the prepared run's CD-J2J "
           "against the true joints moved into its world by the pose-aligned similarity (`capture_check.py "
           f"--write-gt`). Seeds {seeds_text(d, 'run-true-')}: mean (min-max). Goal: within 1 dB and 1 point of "
           "CD-J2J of the true cameras' run.", "",
           "| cameras | node dB | skinned dB | joints | CD-J2J | s |", "| --- | --- | --- | --- | --- | --- |"]
    for name in ["prepared", "true"]:
        rs = [last_json(p) for p in sorted(d.glob(f"run-{name}-[0-9]*.json"))]
        out.append(f"| {name} | {spread(rs, 'psnr_nodes')} | {spread(rs, 'psnr_skinned')} | {spread(rs, 'joints', '{:.0f}')} "
                   f"| {spread(rs, 'cd_j2j_pct')} | {spread(rs, 'seconds', '{:.0f}')} |")
    return out + [""]


def seeds_text(d: Path, prefix: str) -> str:
    """The seeds of the reports d/PREFIX<seed>.json, as "0 to 5" or "0, 2"."""
    seeds = sorted(int(p.stem[len(prefix):]) for p in d.glob(f"{prefix}[0-9]*.json"))
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]} to {seeds[-1]}"
    return ", ".join(map(str, seeds))


def values(rs: list[dict], key: str) -> list:
    """`key` of every run that has it."""
    return [r[key] for r in rs if r.get(key) is not None]


def mean(rs: list[dict], key: str):
    """Mean of `key` over runs, None when none has it."""
    v = values(rs, key)
    return sum(v) / len(v) if v else None


def spread(rs: list[dict], key: str, fmt: str = "{:.2f}") -> str:
    """Mean (min-max) of `key` over runs, "-" when none has it."""
    v = values(rs, key)
    if not v:
        return "-"
    return f"{fmt.format(mean(rs, key))} ({fmt.format(min(v))}-{fmt.format(max(v))})"


def teleport_section(d: Path) -> list[str]:
    out = ["## The zoo on RigGS' camera protocol (teleporting cameras)", "", meta_line(d),
           "`riggs synth --cameras teleport`: every frame's camera (train and test) drawn uniformly on the band "
           "between 10 and 45 degrees of elevation, as in D-NeRF's synthetic scenes, 200x200, 60 training times. "
           "Test PSNR/SSIM on the held-out cameras; CPU, 2 threads. Targets (default preset): node-driven at least "
           "33 dB and skinned at least 32 dB within 20 minutes.", "",
           "| creature | preset | node dB | node SSIM | skinned dB | skinned SSIM | joints / GT moving | CD-J2J | s |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in ZOO:
        for p in ["quick", "default"]:
            f = d / f"{c}-{p}.json"
            if not f.is_file():
                continue
            r = last_json(f)
            out.append(f"| {c} | {p} | {num(r['psnr_nodes'])} | {num(r['ssim_nodes'], '{:.3f}')} | {num(r['psnr_skinned'])} "
                       f"| {num(r['ssim_skinned'], '{:.3f}')} | {r['joints']} / {num(r['rig'].get('gt_moving_joints'), '{}')} "
                       f"| {num(r.get('cd_j2j_pct'))} | {r['seconds']:.0f} |")
    return out + [""]


def layouts_section(d: Path) -> list[str]:
    """The same video read from several layouts, several seeds each: mean (min-max), and each
    layout's difference from its reference with the standard error of that difference."""
    def runs(name):
        return [last_json(p) for p in sorted(d.glob(f"{name}-[0-9]*.json"))]

    out = ["## The same video from other layouts", "", meta_line(d),
           "The CesiumMan video rewritten by tools/convert_layout.py: as nerfstudio (RGB frames and a masks folder, "
           "the original splits and times), and as a COLMAP text model (the training frames only, in a world "
           "turned, scaled and moved by a seeded similarity) beside the D-NeRF training frames with COLMAP's "
           "split (every 8th held out), which is its reference; colmap-unturned: the same similarity without its "
           "rotation; dnerf-every8-yaw45: the reference's world turned 45 degrees about its up axis. `riggs run "
           "--quick` at seeds 0, 1, ... (the seeds column): mean (min-max); diff: the layout's mean minus its "
           "reference's, +- the standard error of that difference (one run's PSNR moves by a few tenths of a dB "
           "with the seed alone). Goal: within 0.3 dB.", "",
           "| layout | reference | seeds | node dB | skinned dB | diff node / skinned | joints | CD-J2J | s |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    refs = {"dnerf": None, "nerfstudio": "dnerf", "dnerf-every8": None, "colmap": "dnerf-every8",
            "colmap-unturned": "dnerf-every8", "dnerf-every8-yaw45": "dnerf-every8"}
    seen = {}
    for name, ref in refs.items():
        rs = runs(name)
        if not rs:
            continue
        seen[name] = rs
        diff = "-"
        if ref in seen:
            parts = []
            for key in ("psnr_nodes", "psnr_skinned"):
                a, b = values(rs, key), values(seen[ref], key)
                if not (a and b):
                    break
                se = (variance(a) / len(a) + variance(b) / len(b)) ** 0.5
                parts.append(f"{mean(rs, key) - mean(seen[ref], key):+.2f} +- {se:.2f}")
            if len(parts) == 2:
                diff = " / ".join(parts)
        out.append(f"| {name} | {ref or '-'} | {len(rs)} | {spread(rs, 'psnr_nodes')} | {spread(rs, 'psnr_skinned')} "
                   f"| {diff} | {spread(rs, 'joints', '{:.0f}')} | {spread(rs, 'cd_j2j_pct')} "
                   f"| {spread(rs, 'seconds', '{:.0f}')} |")
    return out + [""]


def variance(v: list) -> float:
    """Sample variance (n - 1), 0 for fewer than two values."""
    if len(v) < 2:
        return 0.0
    m = sum(v) / len(v)
    return sum((x - m) ** 2 for x in v) / (len(v) - 1)


def readme_table(d: Path) -> list[str]:
    """The README's short table: the default preset's video runs."""
    m = json.loads((d / "meta.json").read_text())
    out = [f"Commit `{m['commit']}`, {m['cpu']} ({m['cores']} cores), {m['date'][:10]}; test-view PSNR, "
           "CD-J2J in % of the diagonal, leaves: the truth's leaf joints with a rig joint within 5 %.", "",
           "| video | node dB | skinned dB | asset dB | joints / moving | CD-J2J | leaves | minutes |",
           "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, r, a in video_rows(d):
        out.append(f"| {row_label(d, name)} | {num(r['psnr_nodes'], '{:.1f}')} | {num(r['psnr_skinned'], '{:.1f}')} "
                   f"| {num(a.get('psnr_asset'), '{:.1f}')} | {r['joints']} / {num(r['rig'].get('gt_moving_joints'), '{}')} "
                   f"| {num(r.get('cd_j2j_pct'), '{:.1f}')} | {num(r.get('leaf_recall'), '{:.2f}')} | {r['seconds'] / 60:.1f} |")
    return out


def refresh_readme(readme: Path, table: list[str]) -> None:
    text = readme.read_text()
    begin, end = "<!-- results -->", "<!-- /results -->"
    if begin not in text or end not in text:
        return
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    readme.write_text(head + begin + "\n" + "\n".join(table) + "\n" + end + tail)


def main() -> int:
    root = Path(sys.argv[1])
    lines = ["# Results", "",
             "Current figures only, regenerated by `bash tools/results.sh` (which runs every command below "
             "and rewrites this file); each table names the commit and the CPU it was measured on. Times "
             "from different machines are not comparable. What was tried and not kept is in "
             "[EXPERIMENTS.md](EXPERIMENTS.md).", ""]
    if (root / "rig" / "meta.json").is_file():
        lines += rig_section(root / "rig")
    if (root / "video" / "meta.json").is_file():
        lines += video_section(root / "video", "Videos, default preset (200 px, 9000 iterations)")
    if (root / "quick" / "meta.json").is_file():
        lines += video_section(root / "quick", "Videos, quick preset (100 px, 3000 iterations)")
    if (root / "recon" / "meta.json").is_file():
        lines += text_section(root / "recon", "Reconstruction speed against error",
                              "Test PSNR of the jumping jack against iterations and training seconds, every preset "
                              "tested on the same 200x200 views.")
    if (root / "render" / "meta.json").is_file():
        lines += render_section(root / "render")
    if (root / "export" / "meta.json").is_file():
        lines += text_section(root / "export", "Export", "100k splats, 50 joints x 200 frames to GLB and USDA.")
    if (root / "capture" / "meta.json").is_file():
        lines += capture_section(root / "capture")
    if (root / "teleport" / "meta.json").is_file():
        lines += teleport_section(root / "teleport")
    if (root / "layouts" / "meta.json").is_file():
        lines += layouts_section(root / "layouts")
    if (root / "video" / "meta.json").is_file():
        refresh_readme(Path(__file__).resolve().parent.parent / "README.md", readme_table(root / "video"))
    if (root / "fuzz" / "meta.json").is_file():
        lines += fuzz_section(root / "fuzz")
    runs = Path(__file__).resolve().parent.parent / "docs" / "fuzz_runs.jsonl"
    if runs.is_file():
        lines += fuzz_totals_section(runs)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
