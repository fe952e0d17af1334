#!/usr/bin/env bash
# Measures riggs' current figures and rewrites docs/RESULTS.md from them.
#
#   bash tools/results.sh [--only rig,video,quick,render,export,recon,capture,layouts,teleport,fuzz] [--rows NAMES] [--out DIR]
#
# --rows snake,cesiumman re-measures only those rows of the video and quick sections, keeps the
# section's stamp, and marks each row with the commit it was measured at (NAME.commit).
#
# Sections (each writes DIR/<section>/ with its JSON and a meta.json naming the commit, the
# CPU and the date, so a section re-run alone keeps the others' stamps):
#   rig     riggs rig on the shared glTF assets and the synthetic zoo (known motion)
#   video   riggs run, default preset, on the zoo and the CesiumMan video (about an hour on 2
#           cores), each asset then drawn in Blender from the test cameras (tools/asset_psnr.py)
#   quick   riggs run --quick on the same
#   render  riggs bench render (CPU rows; wgpu rows when an adapter is found)
#   export  riggs bench export
#   recon   riggs bench recon (jumpingjack, quick and default)
#   capture tools/render_capture.py films CesiumMan (24 frames, 320 px), riggs prepare recovers
#           the cameras (tools/capture_check.py: against the truth), riggs run --quick on the
#           prepared capture and on its true cameras
#   layouts the CesiumMan video as nerfstudio and COLMAP datasets (tools/convert_layout.py),
#           quick runs at six seeds against the D-NeRF original
#   teleport the zoo filmed by a camera that jumps every frame (riggs synth --cameras teleport,
#           RigGS' protocol), quick and default runs
#   fuzz    tools/fuzz.sh all $FUZZ_SECONDS (600 unless set) per target; only when asked for
# Default: every section but fuzz. Needs ../shared for the glTF assets, the walker's BVH and CesiumMan.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
OUT="$ROOT/target/results"
ONLY="rig,video,quick,render,export,recon,capture,layouts,teleport"
ROWS=""
while [[ $# -gt 0 ]]; do
  case $1 in
    --only) ONLY=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    --rows) ROWS=$2; shift 2 ;;
    *) echo "results.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
SHARED="$ROOT/../shared"
cargo build --release
BIN="$OUT/riggs"
mkdir -p "$OUT"
# A copy, so that a rebuild during a long measurement cannot swap the binary under it.
cp target/release/riggs "$BIN"
COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- src exporters shaders Cargo.toml Cargo.lock || echo "+dirty")
CPU=$(lscpu | sed -n 's/^Model name: *//p' | head -1)
CORES=$(nproc)
want() { [[ ",$ONLY," == *",$1,"* ]]; }
stamp() {
  mkdir -p "$OUT/$1"
  printf '{"commit": "%s", "cpu": "%s", "cores": %s, "date": "%s", "command": "%s"}\n' \
    "$COMMIT" "$CPU" "$CORES" "$(date -u +%Y-%m-%dT%H:%MZ)" "$2" > "$OUT/$1/meta.json"
}
ZOO="snake jumpingjack quadruped robotarm walker"
synth_zoo() {
  for c in $ZOO; do
    [[ -f "$OUT/data/$c/transforms_train.json" ]] || "$BIN" -q synth --creature "$c" --out "$OUT/data/$c"
  done
}
timed() { # timed NAME JSON -- command...: the command's stdout to JSON, its peak memory to NAME.time
  local name=$1 json=$2; shift 3
  /usr/bin/time -f '%M %e' -o "$name.time" "$@" > "$json"
}

if want rig; then
  stamp rig "riggs rig INPUT --out DIR --json"
  synth_zoo
  for inp in "$SHARED/data/gltf/CesiumMan.glb" "$SHARED/data/gltf/RiggedFigure.glb"; do
    n=$(basename "$inp" .glb)
    "$BIN" -q rig "$inp" --out "$OUT/rig/$n" --json > "$OUT/rig/$n.json"
  done
  for c in $ZOO; do "$BIN" -q rig "$OUT/data/$c" --out "$OUT/rig/$c" --json > "$OUT/rig/$c.json"; done
fi
row() { [[ -z $ROWS || ",$ROWS," == *",$1,"* ]]; }
for preset in video quick; do
  want $preset || continue
  flag=""; [[ $preset == quick ]] && flag="--quick"
  if [[ -z $ROWS ]]; then
    stamp $preset "riggs run DATASET --out DIR $flag --json"
    rm -f "$OUT/$preset"/*.commit
  fi
  synth_zoo
  for c in $ZOO cesiumman; do
    row "$c" || continue
    data="$OUT/data/$c"; [[ $c == cesiumman ]] && data="$SHARED/data/video/cesiumman"
    rm -rf "$OUT/$preset/$c"
    timed "$OUT/$preset/$c" "$OUT/$preset/$c.json" -- "$BIN" -q run "$data" --out "$OUT/$preset/$c" $flag --json
    .venv/bin/python tools/asset_psnr.py "$OUT/$preset/$c" "$data" --json > "$OUT/$preset/$c.asset.json"
    [[ -n $ROWS ]] && echo "$COMMIT" > "$OUT/$preset/$c.commit"
  done
done
if want render; then
  stamp render "riggs bench render --sizes 200,400,800 --gaussians 10k,50k,100k --json"
  "$BIN" bench render --sizes 200,400,800 --gaussians 10k,50k,100k --json > "$OUT/render/bench.json"
fi
if want export; then
  stamp export "riggs bench export"
  "$BIN" bench export > "$OUT/export/bench.txt"
fi
if want recon; then
  stamp recon "riggs bench recon --out DIR"
  "$BIN" -q bench recon --out "$OUT/recon" > "$OUT/recon/bench.txt"
fi
if want capture; then
  stamp capture "tools/render_capture.py CesiumMan.glb --frames 24 --size 320; riggs prepare; riggs run --quick"
  c="$OUT/capture"
  rm -rf "$c/cesium" "$c/prepared" "$c"/run-*
  .venv/bin/python tools/render_capture.py "$SHARED/data/gltf/CesiumMan.glb" --out "$c/cesium" --frames 24 \
    --size 320 2>/dev/null > "$c/render.json"
  timed "$c/prepare" "$c/prepare.json" -- "$BIN" -q prepare "$c/cesium/capture.mp4" --masks "$c/cesium/masks" \
    --out "$c/prepared" --json
  .venv/bin/python tools/capture_check.py "$c/cesium" "$c/prepared" --write-gt > "$c/cameras.json"
  # Six seeds each: a 24-frame quick run's skeleton varies from seed to seed.
  for seed in 0 1 2 3 4 5; do
    for n in prepared true; do
      data="$c/prepared"; [[ $n == true ]] && data="$c/cesium"
      timed "$c/run-$n-$seed" "$c/run-$n-$seed.json" -- "$BIN" -q run "$data" --out "$c/run-$n-$seed" --quick --seed $seed --json
    done
  done
fi
if want teleport; then
  # RigGS' protocol: a camera that jumps to a new direction every frame (riggs synth --cameras teleport).
  stamp teleport "riggs synth --cameras teleport; riggs run DATASET --out DIR [--quick] --json"
  for c in $ZOO; do
    row "$c" || continue
    d="$OUT/data-teleport/$c"
    [[ -f "$d/transforms_train.json" ]] || "$BIN" -q synth --creature "$c" --cameras teleport --out "$d"
    for p in quick default; do
      flag=""; [[ $p == quick ]] && flag="--quick"
      rm -rf "$OUT/teleport/$c-$p"
      timed "$OUT/teleport/$c-$p" "$OUT/teleport/$c-$p.json" -- "$BIN" -q run "$d" --out "$OUT/teleport/$c-$p" $flag --json
    done
  done
fi
if want layouts; then
  # The CesiumMan video in the other layouts: nerfstudio against the original, COLMAP (in a
  # moved, scaled world) against the same training frames with COLMAP's split, six seeds each
  # (one run's figures move by a few tenths of a dB with the seed alone).
  stamp layouts "tools/convert_layout.py; riggs run DATASET --out DIR --quick --seed S --json"
  l="$OUT/layouts"
  for to in nerfstudio colmap dnerf-every8; do
    .venv/bin/python tools/convert_layout.py "$SHARED/data/video/cesiumman" "$l/data/$to" --to $to > "$l/$to.convert.json"
  done
  # What the readers cost apart from what a world turned against the object's axes costs.
  .venv/bin/python tools/convert_layout.py "$SHARED/data/video/cesiumman" "$l/data/colmap-unturned" --to colmap \
    --no-turn > "$l/colmap-unturned.convert.json"
  .venv/bin/python tools/convert_layout.py "$SHARED/data/video/cesiumman" "$l/data/dnerf-every8-yaw45" \
    --to dnerf-every8 --yaw 45 > "$l/dnerf-every8-yaw45.convert.json"
  # Twelve seeds for the COLMAP goal's pair (six leave the standard error of their difference
  # near 0.3 dB, the goal itself), six for the rest.
  for seed in 0 1 2 3 4 5 6 7 8 9 10 11; do
    for d in dnerf nerfstudio dnerf-every8 colmap colmap-unturned dnerf-every8-yaw45; do
      [[ $seed -ge 6 && $d != dnerf-every8 && $d != colmap ]] && continue
      data="$l/data/$d"; [[ $d == dnerf ]] && data="$SHARED/data/video/cesiumman"
      rm -rf "$l/run-$d-$seed"
      timed "$l/run-$d-$seed" "$l/$d-$seed.json" -- "$BIN" -q run "$data" --out "$l/run-$d-$seed" --quick --seed $seed --json
    done
  done
fi
if want fuzz; then
  secs=${FUZZ_SECONDS:-600}
  stamp fuzz "bash tools/fuzz.sh all $secs"
  bash tools/fuzz.sh all "$secs" || echo "results.sh: the fuzzers found inputs (fuzz/artifacts/)" >&2
  cp target/fuzz/*.json "$OUT/fuzz/"
fi
.venv/bin/python tools/results_md.py "$OUT" > docs/RESULTS.md
echo "results.sh: wrote docs/RESULTS.md from $OUT"
