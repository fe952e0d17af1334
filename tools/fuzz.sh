#!/usr/bin/env bash
# Runs one of riggs' libFuzzer targets (fuzz/fuzz_targets/) for a number of seconds, or every
# target in turn with `all`.
#
#   bash tools/fuzz.sh [--record] [--prebuilt] TARGET|all SECONDS
#
# --record appends each run's figures (seconds as it ran: an interrupted run counts what it did), with the commit, CPU and date, to docs/fuzz_runs.jsonl
# (checked in: the long runs add up over sessions toward each target's total; tools/results_md.py
# totals them in docs/RESULTS.md). --prebuilt runs the target binaries cargo-fuzz last built
# instead of rebuilding, so a long run can go on beside other cargo builds.
#
# Needs the nightly toolchain and cargo-fuzz (tools/setup.sh installs cargo-fuzz). The corpus
# lives in fuzz/corpus/TARGET (git-ignored), seeded on first use from files riggs writes itself
# (a tiny synthetic dataset, its ground truth, a rig, a GLB, Gaussian PLY, frames) and from
# ../shared/data when it is beside the checkout. Limits mirror a user's machine: 1 s per input,
# 2 GiB of memory, debug assertions on. A crash, hang or out-of-memory leaves its input in
# fuzz/artifacts/TARGET/ and fails the script; check it in under tests/data/fuzz/TARGET/ once
# fixed (tests/fuzz_regressions.rs replays it). Each run's figures (executions, coverage,
# features, corpus size) go to target/fuzz/TARGET.json.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
TARGETS="gltf gaussian_ply mesh_ply obj bvh dnerf nerfstudio colmap ground_truth rig_folder frame_image"
RECORD=0 PREBUILT=0
while [[ $# -gt 0 && $1 == --* ]]; do
  case $1 in
    --record) RECORD=1 ;;
    --prebuilt) PREBUILT=1 ;;
    *) echo "fuzz.sh: unknown option $1" >&2; exit 2 ;;
  esac
  shift
done
[[ $# -eq 2 ]] || { echo "usage: tools/fuzz.sh [--record] [--prebuilt] TARGET|all SECONDS (targets: $TARGETS)" >&2; exit 2; }
WHICH=$1 SECONDS_EACH=$2
[[ $WHICH == all ]] && WHICH=$TARGETS
for t in $WHICH; do
  [[ " $TARGETS " == *" $t "* ]] || { echo "fuzz.sh: unknown target $t (targets: $TARGETS)" >&2; exit 2; }
done
command -v cargo-fuzz >/dev/null || { echo "fuzz.sh: cargo-fuzz missing (run tools/setup.sh)" >&2; exit 2; }
SHARED="$ROOT/../shared/data"
SEEDS="$ROOT/target/fuzz/seeds"
STATS="$ROOT/target/fuzz"
mkdir -p "$STATS"
COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- src exporters fuzz/src fuzz/fuzz_targets Cargo.lock || echo "+dirty")
CPU=$(lscpu | sed -n 's/^Model name: *//p' | head -1)

make_seeds() {
  # What riggs itself writes, from a tiny synthetic video (16 px, 4 frames).
  [[ -f "$SEEDS/.done" ]] && return
  rm -rf "$SEEDS" && mkdir -p "$SEEDS"
  # The dev build (what tools/test.sh has already built): the seeds need no speed.
  cargo build -q
  local bin=target/debug/riggs
  "$bin" -q synth --creature jumpingjack --size 16 --frames 4 --samples 1 --out "$SEEDS/data"
  "$bin" -q run "$SEEDS/data" --out "$SEEDS/run" --quick --iterations 100 --finetune 10 >/dev/null
  touch "$SEEDS/.done"
}

seed() { # seed TARGET: fill fuzz/corpus/TARGET when it is empty
  local t=$1 c="fuzz/corpus/$1"
  mkdir -p "$c"
  [[ -n "$(ls -A "$c")" ]] && return
  make_seeds
  local py=.venv/bin/python
  case $t in
    gltf)
      cp "$SEEDS/run/asset.glb" "$c/riggs.glb"
      for f in "$SHARED"/gltf/*.gl*; do [[ -f $f ]] && cp "$f" "$c/"; done ;;
    gaussian_ply) cp "$SEEDS/run/recon/gaussians.ply" "$c/" ;;
    mesh_ply)
      printf 'ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n' > "$c/tri.ply" ;;
    obj) printf 'v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1/1 3/2 4/3\nf -1 -2 -3\n' > "$c/tet.obj" ;;
    bvh)
      [[ -f "$SHARED/bvh/walk.bvh" ]] && head -c 200000 "$SHARED/bvh/walk.bvh" > "$c/walk.bvh"
      printf 'HIERARCHY\nROOT hip\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT knee\n {\n  OFFSET 0 -1 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 -1 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.033\n0 0 0 0 0 0 10 0 0\n0 0 0 5 0 0 20 0 0\n' > "$c/tiny.bvh" ;;
    dnerf) "$py" tools/fuzz_pack.py "$SEEDS/data" "$c/tiny-dataset" --max-bytes 65536 ;;
    nerfstudio)
      printf '{"fl_x": 4, "fl_y": 4.5, "cx": 2, "cy": 2, "w": 4, "h": 4, "camera_model": "OPENCV", "k1": 0.1, "p2": 0.01, "fps": 24,\n "frames": [{"file_path": "images/a.png", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,3],[0,0,0,1]]},\n  {"file_path": "images/a.png", "mask_path": "masks/a.png", "transform_matrix": [[0,0,1,3],[0,1,0,0],[-1,0,0,0],[0,0,0,1]]}]}\n' > "$c/opencv.json"
      printf '{"fl_x": 4, "camera_model": "OPENCV_FISHEYE", "k1": 0.05, "k4": 0.001, "train_filenames": ["images/a.png"], "test_filenames": ["./images/a.png"], "applied_transform": [[0,1,0,0],[1,0,0,0],[0,0,-1,0]], "ply_file_path": "points.ply",\n "frames": [{"file_path": "images/a.png", "time": 0, "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,3],[0,0,0,1]]}, {"file_path": "images/a.png", "time": 1, "mask_path": "masks/b.png", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,2],[0,0,0,1]]}]}\n' > "$c/fisheye.json" ;;
    colmap)
      # Two cameras 3 units from the origin, looking at it, in COLMAP's text and binary forms.
      local m="$SEEDS/colmap" && mkdir -p "$m/txt/sparse" "$m/bin/sparse"
      printf '# Camera list\n1 OPENCV 4 4 4 4 2 2 0.1 0.01 0.001 0\n' > "$m/txt/sparse/cameras.txt"
      printf '# Image list\n1 1 0 0 0 0 0 3 1 frame_0.png\n\n2 0.7071068 0 0.7071068 0 0 0 3 1 frame_1.png\n\n' > "$m/txt/sparse/images.txt"
      "$py" - "$m/bin/sparse" <<'PY'
import struct, sys
d = sys.argv[1]
open(f"{d}/cameras.bin", "wb").write(struct.pack("<QIiQQ4d", 1, 1, 1, 4, 4, 4, 4, 2, 2))
imgs = struct.pack("<Q", 2)
for i, (q, name) in enumerate([((1, 0, 0, 0), b"frame_0.png"), ((0.7071068, 0, 0.7071068, 0), b"frame_1.png")]):
    imgs += struct.pack("<I4d3dI", i + 1, *q, 0, 0, 3, 1) + name + b"\0" + struct.pack("<Q", 0)
open(f"{d}/images.bin", "wb").write(imgs)
PY
      "$py" tools/fuzz_pack.py "$m/txt" "$c/txt-model"
      "$py" tools/fuzz_pack.py "$m/bin" "$c/bin-model" ;;
    ground_truth) "$py" tools/fuzz_pack.py "$SEEDS/data/gt" "$c/tiny-gt" ;;
    rig_folder) "$py" tools/fuzz_pack.py "$SEEDS/run/rig" "$c/tiny-rig" --max-bytes 65536 ;;
    frame_image) cp "$SEEDS/data/train/r_000.png" "$c/" ;;
  esac
}

dict_of() { # the dictionary flag of TARGET, relative to fuzz/
  case $1 in
    gltf) echo "-dict=dicts/gltf.dict" ;;
    dnerf | nerfstudio | ground_truth | rig_folder) echo "-dict=dicts/json.dict" ;;
  esac
}

failed=()
for t in $WHICH; do
  seed "$t"
  mkdir -p "fuzz/artifacts/$t"
  before=$(ls "fuzz/artifacts/$t" | wc -l)
  log="$STATS/$t.log"
  echo "fuzz.sh: $t for $SECONDS_EACH s"
  set +e
  flags=(-max_total_time="$SECONDS_EACH" -timeout=1 -rss_limit_mb=2048 -malloc_limit_mb=2048
    -print_final_stats=1 -artifact_prefix="artifacts/$t/")
  # shellcheck disable=SC2207
  flags+=($(dict_of "$t"))
  started=$(date +%s)
  if [[ $PREBUILT -eq 1 ]]; then
    bin="target/x86_64-unknown-linux-gnu/release/$t"
    [[ -x "fuzz/$bin" ]] || { echo "fuzz.sh: --prebuilt but fuzz/$bin is not built" >&2; exit 2; }
    built_at=$(cat "fuzz/target/.built-$t" 2>/dev/null || echo unknown)
    (cd fuzz && "./$bin" "corpus/$t" "${flags[@]}") > "$log" 2>&1
  else
    built_at=$COMMIT
    (cd fuzz && cargo +nightly fuzz run "$t" "corpus/$t" -- "${flags[@]}") > "$log" 2>&1
  fi
  rc=$?
  ran=$(( $(date +%s) - started ))
  [[ $PREBUILT -eq 1 ]] || echo "$COMMIT" > "fuzz/target/.built-$t"
  set -e
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  cov=$(grep -oE 'cov: [0-9]+' "$log" | tail -1 | grep -oE '[0-9]+' || true)
  ft=$(grep -oE 'ft: [0-9]+' "$log" | tail -1 | grep -oE '[0-9]+' || true)
  corpus=$(ls "fuzz/corpus/$t" | wc -l)
  crashes=$(( $(ls "fuzz/artifacts/$t" | wc -l) - before ))
  printf '{"target": "%s", "seconds": %s, "executions": %s, "coverage": %s, "features": %s, "corpus": %s, "artifacts": %s, "exit": %s}\n' \
    "$t" "$SECONDS_EACH" "${runs:-0}" "${cov:-0}" "${ft:-0}" "$corpus" "$crashes" "$rc" > "$STATS/$t.json"
  cat "$STATS/$t.json"
  if [[ $RECORD -eq 1 ]]; then
    printf '{"target": "%s", "commit": "%s", "cpu": "%s", "date": "%s", "seconds": %s, "executions": %s, "coverage": %s, "corpus": %s, "found": %s}\n' \
      "$t" "$built_at" "$CPU" "$(date -u +%Y-%m-%dT%H:%MZ)" "$ran" "${runs:-0}" "${cov:-0}" "$corpus" "$crashes" \
      >> docs/fuzz_runs.jsonl
  fi
  if [[ $rc -ne 0 ]]; then
    failed+=("$t")
    grep -E 'ERROR|panicked|SUMMARY' "$log" | head -5 >&2 || true
  fi
done
if [[ ${#failed[@]} -gt 0 ]]; then
  echo "fuzz.sh: failures in ${failed[*]} (inputs in fuzz/artifacts/, logs in target/fuzz/)" >&2
  exit 1
fi
