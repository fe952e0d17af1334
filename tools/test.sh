#!/usr/bin/env bash
# The whole riggs test suite: set-up, style (fmt, clippy), cargo build, cargo test, the
# Python validators, then a few seconds of every fuzz target.
# Exits non-zero if any step fails (pytest collecting no test counts as a failure) and closes
# with one summary line of the counts. Logs go to target/test-logs/.
set -uo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
LOGS="$ROOT/target/test-logs"
mkdir -p "$LOGS"
start=$SECONDS
failed_steps=()

step() { printf '\n==> %s\n' "$*"; }

step "setup (tools/setup.sh)"
if ! bash tools/setup.sh; then
  echo "test.sh: setup failed" >&2
  echo "total: 0 passed, 1 failed, 0 skipped"
  exit 1
fi

step "cargo fmt --all --check"
if ! cargo fmt --all --check 2>&1 | tee "$LOGS/cargo-fmt.log"; then
  failed_steps+=("cargo fmt --check (run cargo fmt --all)")
fi

step "cargo clippy --all-targets -- -D warnings"
if ! cargo clippy --all-targets -- -D warnings 2>&1 | tee "$LOGS/cargo-clippy.log"; then
  failed_steps+=("cargo clippy")
fi

step "cargo build"
if ! cargo build 2>&1 | tee "$LOGS/cargo-build.log"; then
  echo "test.sh: cargo build failed" >&2
  echo "total: 0 passed, 1 failed, 0 skipped"
  exit 1
fi

step "cargo test --workspace --no-fail-fast"
cargo test --workspace --no-fail-fast 2>&1 | tee "$LOGS/cargo-test.log"
cargo_rc=${PIPESTATUS[0]}
[[ $cargo_rc -eq 0 ]] || failed_steps+=("cargo test (exit $cargo_rc)")

step "pytest tests/python"
RIGGS_BIN="${CARGO_TARGET_DIR:-$ROOT/target}/debug/riggs" .venv/bin/python -m pytest tests/python -q -rs -p no:cacheprovider 2>&1 \
  | tee "$LOGS/pytest.log"
py_rc=${PIPESTATUS[0]}
case $py_rc in
  0) ;;
  5) failed_steps+=("pytest collected no test") ;;
  *) failed_steps+=("pytest (exit $py_rc)") ;;
esac

step "fuzz smoke: every reader's fuzz target for a few seconds (tools/fuzz.sh all 3)"
if ! bash tools/fuzz.sh all "${RIGGS_FUZZ_SECONDS:-3}" 2>&1 | tee "$LOGS/fuzz.log"; then
  failed_steps+=("fuzz smoke (inputs in fuzz/artifacts/)")
fi

# Counts: cargo's "test result: ... N passed; M failed; K ignored" lines, pytest's last line.
sum_cargo() {
  grep -E '^test result:' "$LOGS/cargo-test.log" | grep -oE "[0-9]+ $1" | awk '{s += $1} END {print s + 0}'
}
py_count() {
  tail -n 1 "$LOGS/pytest.log" | grep -oE "[0-9]+ $1" | tail -n 1 | awk '{print $1 + 0}'
}
py_passed=$(py_count passed); py_failed=$(py_count failed); py_errors=$(py_count 'errors?')
py_skipped=$(py_count skipped)
passed=$(($(sum_cargo passed) + ${py_passed:-0}))
failed=$(($(sum_cargo failed) + ${py_failed:-0} + ${py_errors:-0}))
skipped=$(($(sum_cargo ignored) + ${py_skipped:-0}))
# A step that failed without a counted failure (a compile error, a crash) still counts once.
if [[ ${#failed_steps[@]} -gt 0 && $failed -eq 0 ]]; then
  failed=${#failed_steps[@]}
fi

printf '\n'
if [[ ${#failed_steps[@]} -gt 0 ]]; then
  printf 'test.sh: FAILED after %d s: %s\n' $((SECONDS - start)) "$(IFS=';'; echo "${failed_steps[*]}")"
  echo "total: $passed passed, $failed failed, $skipped skipped"
  exit 1
fi
printf 'test.sh: all green in %d s (cargo test + pytest)\n' $((SECONDS - start))
echo "total: $passed passed, $failed failed, $skipped skipped"
