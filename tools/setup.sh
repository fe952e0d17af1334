#!/usr/bin/env bash
# Idempotent test set-up for riggs: everything the validators in tests/python need.
#   - .venv (git-ignored): Python 3.11 venv with the pins in tools/requirements.txt
#     (numpy, pytest, usd-core, trimesh, pyvista + vtk, Blender's bpy 5.0.1).
#   - tools/node_modules (git-ignored): gltf-validator and three, `npm ci` from package-lock.json.
#   - Mesa's lavapipe Vulkan driver (Debian mesa-vulkan-drivers) for the renderer's wgpu tests.
#   - cargo-fuzz (crates.io) and the nightly toolchain for the fuzz smoke run (tools/fuzz.sh).
#   - Godot 3.2's headless build (Debian godot3-server): its importer and runtime check the GLBs.
#   - Chromium (Debian chromium): Babylon.js draws the exported splats in a real browser.
#   - ffmpeg and COLMAP (Debian ffmpeg, colmap): `riggs prepare` and the capture tests.
# Only package registries are used (PyPI, npm, Debian). A stamp file holding a hash of the pin
# files makes a re-run a fast no-op; change a pin and the next run reinstalls.
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"

VENV="$ROOT/.venv"
STAMP="$VENV/.riggs-setup-stamp"
PY_WANT=3.11

say() { printf 'setup: %s\n' "$*"; }
die() { printf 'setup: error: %s\n' "$*" >&2; exit 1; }

lavapipe_present() { compgen -G '/usr/share/vulkan/icd.d/lvp_icd*.json' >/dev/null; }

# The stamp is the hash of everything that decides what gets installed.
wanted_stamp() {
  cat tools/requirements.txt tools/package-lock.json tools/package.json tools/setup.sh \
    | sha256sum | cut -d' ' -f1
}

up_to_date() {
  [[ -f "$STAMP" && "$(cat "$STAMP")" == "$(wanted_stamp)" ]] \
    && [[ -x "$VENV/bin/python" && -f tools/node_modules/.package-lock.json ]] \
    && lavapipe_present && command -v godot3-server >/dev/null && command -v cargo-fuzz >/dev/null \
    && command -v chromium >/dev/null && command -v ffmpeg >/dev/null && command -v colmap >/dev/null
}

if up_to_date; then
  say "up to date (.venv, tools/node_modules, lavapipe, godot3-server, chromium, ffmpeg, colmap, cargo-fuzz)"
  exit 0
fi

# Serialise concurrent runs (several engineers or test runs on one checkout).
LOCK="${TMPDIR:-/tmp}/riggs-setup-$(printf '%s' "$ROOT" | sha256sum | cut -c1-16).lock"
exec 9>"$LOCK"
flock 9
if up_to_date; then
  say "up to date (set up by a concurrent run)"
  exit 0
fi

start=$SECONDS
as_root() {
  if [[ $(id -u) -eq 0 ]]; then "$@"
  elif command -v sudo >/dev/null; then sudo "$@"
  else die "need root (or sudo) to run: $*"
  fi
}
apt_updated=0
apt_install() {
  if [[ $apt_updated -eq 0 ]]; then
    as_root apt-get update -qq
    apt_updated=1
  fi
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$@"
}

# 1. Lavapipe (software Vulkan) so wgpu finds an adapter on machines without a GPU.
if ! lavapipe_present; then
  say "installing Mesa lavapipe (mesa-vulkan-drivers)"
  apt_install mesa-vulkan-drivers
  lavapipe_present || die "mesa-vulkan-drivers installed but no /usr/share/vulkan/icd.d/lvp_icd*.json"
fi

# Godot's headless build imports and plays the exported GLBs in tests/python/test_engines.py.
if ! command -v godot3-server >/dev/null; then
  say "installing Godot 3.2 headless (godot3-server)"
  apt_install godot3-server
  command -v godot3-server >/dev/null || die "godot3-server installed but not on PATH"
fi

# Headless Chromium (software WebGL) runs Babylon.js' splat renderer in tests/python/test_engines.py.
if ! command -v chromium >/dev/null; then
  say "installing Chromium (chromium)"
  apt_install chromium
  command -v chromium >/dev/null || die "chromium installed but not on PATH"
fi

# Frames from videos and cameras from COLMAP (CPU SIFT) for `riggs prepare` and tests/python/test_capture.py.
for tool in ffmpeg colmap; do
  if ! command -v "$tool" >/dev/null; then
    say "installing $tool"
    apt_install "$tool"
    command -v "$tool" >/dev/null || die "$tool installed but not on PATH"
  fi
done

# The fuzz smoke run (tools/fuzz.sh) needs the nightly toolchain and cargo-fuzz.
if ! cargo +nightly --version >/dev/null 2>&1; then
  say "adding the nightly toolchain (for cargo fuzz)"
  rustup toolchain install nightly --profile minimal || die "no nightly toolchain and rustup cannot add one"
fi
if ! command -v cargo-fuzz >/dev/null; then
  say "installing cargo-fuzz (crates.io)"
  cargo install cargo-fuzz --locked --quiet || die "cargo install cargo-fuzz failed"
fi

# Style checks need rustfmt and clippy beside the toolchain.
for comp in rustfmt clippy; do
  if ! cargo "${comp/rustfmt/fmt}" --version >/dev/null 2>&1; then
    say "adding the $comp component"
    rustup component add "$comp" || die "cargo ${comp/rustfmt/fmt} is missing and rustup cannot add $comp"
  fi
done

# 2. Python venv.
PYTHON=${RIGGS_PYTHON:-}
if [[ -z "$PYTHON" ]]; then
  for cand in python3.11 python3 /root/.pyenv/versions/3.11*/bin/python3.11 /usr/bin/python3.11; do
    if command -v "$cand" >/dev/null \
      && [[ "$("$cand" -c 'import sys; print("%d.%d" % sys.version_info[:2])')" == "$PY_WANT" ]]; then
      PYTHON=$cand
      break
    fi
  done
fi
[[ -n "$PYTHON" ]] || die "Python $PY_WANT not found (bpy 5.0.1 wheels exist only for $PY_WANT); set RIGGS_PYTHON"
if [[ -x "$VENV/bin/python" ]] \
  && [[ "$("$VENV/bin/python" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null)" != "$PY_WANT" ]]; then
  say "recreating .venv (wrong Python version)"
  rm -rf "$VENV"
fi
if [[ ! -x "$VENV/bin/python" ]]; then
  say "creating .venv with $("$PYTHON" --version)"
  "$PYTHON" -m venv "$VENV"
fi
say "installing Python packages (tools/requirements.txt; bpy is ~370 MB)"
"$VENV/bin/python" -m pip install -q --disable-pip-version-check --only-binary=:all: \
  -r tools/requirements.txt
"$VENV/bin/python" -c 'import numpy, pytest, pxr.Usd, trimesh, pyvista, vtk, bpy' \
  || die "Python packages installed but do not import"

# 3. Node packages.
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
  say "installing Node.js and npm (Debian)"
  apt_install nodejs npm
fi
say "installing npm packages (tools/package-lock.json)"
(cd tools && npm ci --silent --no-audit --no-fund)
(cd tools && node --input-type=module -e 'await import("three"); await import("gltf-validator");') \
  || die "npm packages installed but do not import"

wanted_stamp >"$STAMP.tmp"
mv "$STAMP.tmp" "$STAMP"
say "done in $((SECONDS - start)) s"
