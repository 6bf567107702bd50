#!/usr/bin/env bash
# Builds the fuzz preset (clang-14, libFuzzer + ASan) and runs every fuzz
# target on its seed corpus for SECONDS each (default 15), or with
# PMD_FUZZ_RUNS=N for N executions each. New inputs go to a scratch corpus
# under build/fuzz/corpus/ (the committed seeds stay as they are); a crash,
# leak or timeout fails the script and leaves its input in
# build/fuzz/artifacts/. Usage: scripts/fuzz.sh [SECONDS] [TARGET...]
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_EACH=${1:-15}
shift || true
TARGETS=("$@")
if [ ${#TARGETS[@]} -eq 0 ]; then
  TARGETS=(dataset_json calibration_json camera_json scene_json png tiff)
fi
cmake --preset fuzz >/dev/null
cmake --build --preset fuzz --target pmd_fuzzers
BIN=build/fuzz/tests/fuzz
mkdir -p build/fuzz/artifacts
status=0
for t in "${TARGETS[@]}"; do
  work=build/fuzz/corpus/$t
  mkdir -p "$work"
  if [ -n "${PMD_FUZZ_RUNS:-}" ]; then budget=(-runs="$PMD_FUZZ_RUNS"); else budget=(-max_total_time="$SECONDS_EACH"); fi
  # -timeout: no input of a few KB may take a second; -rss_limit_mb: the
  # input limits keep one decode far below 2 GiB.
  echo "fuzz_$t: ${budget[*]}"
  if ! "$BIN/fuzz_$t" "${budget[@]}" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
      -artifact_prefix=build/fuzz/artifacts/"$t"- "$work" "tests/fuzz/corpus/$t" 2>build/fuzz/"$t".log; then
    echo "fuzz_$t: FAILED (build/fuzz/$t.log)" >&2
    tail -40 build/fuzz/"$t".log >&2
    status=1
  fi
  grep -E "^stat::(number_of_executed_units|average_exec_per_sec|peak_rss_mb)" build/fuzz/"$t".log || true
done
exit $status
