#!/usr/bin/env bash
# Runs the whole test suite: unit tests of the engine and integration tests that start real
# agent and coordinator processes. The integration tests use the release binaries.
#
#   scripts/test.sh [--long] [cargo test arguments...]
#
# It sets up what the tests need first: the pinned Python packages of the scikit-learn oracle
# (tests/tests/data.rs), in a virtual environment under target/ (scripts/pyenv.sh;
# created on the first run, only checked on later ones), whose interpreter the tests get as
# DPTCO_PYTHON.
#
# Every test binary runs, even after one fails (--no-fail-fast); the output is also kept in
# target/test-suite.log, and the last line sums up the whole suite:
# `tests: N passed, F failed, I skipped` (skipped: the tests libtest reports as ignored). The
# exit code is non-zero if any test or test binary failed.
#
# --long also runs the tests marked #[ignore] as long (the 20-kill-point fault test of
# tests/tests/faults/matrix.rs), but not tests named benchmark_* (the benchmarks themselves are
# binaries of bench/); CI runs with --long. The fault table runs as a seeded sample here (its
# seed is printed); scripts/faults.sh runs all of it.
set -euo pipefail
cd "$(dirname "$0")/.."
long=0
separator=0
fail_fast_flag=0
args=()
for a in "$@"; do
  if [ "$a" = "--long" ] && [ "$separator" = 0 ]; then
    long=1
    continue
  fi
  [ "$a" = "--" ] && separator=1
  [ "$a" = "--no-fail-fast" ] && [ "$separator" = 0 ] && fail_fast_flag=1
  args+=("$a")
done
if [ "$long" = 1 ]; then
  # Test-binary arguments follow `--`; add one unless the caller already did.
  [ "$separator" = 0 ] && args+=("--")
  # Benchmarks (tests named benchmark_*) are ignored too, but they measure, not test.
  args+=("--include-ignored" "--skip" "benchmark_")
fi
[ "$fail_fast_flag" = 0 ] && args=("--no-fail-fast" ${args[@]+"${args[@]}"})

DPTCO_PYTHON=$(bash scripts/pyenv.sh)
export DPTCO_PYTHON
echo "python for the tests: $DPTCO_PYTHON"

cargo build --release --workspace --bins
target=${CARGO_TARGET_DIR:-target}
log="$target/test-suite.log"
set +e
cargo test --release --workspace "${args[@]}" 2>&1 | tee "$log"
status=${PIPESTATUS[0]}
set -e

# One line for the whole suite, summed over every test binary's `test result:` line.
read -r binaries passed failed ignored < <(
  sed 's/\x1b\[[0-9;]*m//g' "$log" | awk '
    /^test result: / {
      n += 1
      for (i = 1; i <= NF; i++) {
        if ($i ~ /^passed;?$/) p += $(i - 1)
        if ($i ~ /^failed;?$/) f += $(i - 1)
        if ($i ~ /^ignored;?$/) g += $(i - 1)
      }
    }
    END { printf "%d %d %d %d\n", n, p, f, g }'
)
# A test binary that crashed or could not be built prints no `test result:` line.
broken=$(grep -c '^error: test failed, to rerun pass' "$log" || true)
echo
echo "test binaries: $binaries ran, $broken failed; the whole output is in $log"
if [ "$status" != 0 ] && [ "$failed" = 0 ]; then
  echo "cargo test exited with status $status without a failing test: a test binary crashed or did not build (see above)"
fi
echo "tests: $passed passed, $failed failed, $ignored skipped"
if [ "$status" != 0 ] || [ "$failed" != 0 ] || [ "$binaries" = 0 ]; then
  exit 1
fi
