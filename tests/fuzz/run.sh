#!/usr/bin/env bash
# Runs every libFuzzer target of a fuzz build tree for a bounded time, from a
# fresh copy of its seeds (the seeds in git are only read), as many at once as
# there are cores. Exits non-zero when any target reports a finding (a crash,
# a sanitizer report, a leak, a timeout, running out of memory) and prints the
# end of its log and the input that caused it.
#
#   bash tests/fuzz/run.sh BUILD_DIR [SECONDS_PER_TARGET]   # default 30
#   HBRB_FUZZ_TARGETS="database recovery" bash tests/fuzz/run.sh BUILD_DIR
#
# Per target, under BUILD_DIR/fuzz-run/: corpus/<target>/ (the seeds, then
# whatever the fuzzer keeps), <target>.log, and crash-*/leak-*/timeout-*/oom-*
# inputs in artifacts/<target>/. Reproduce one with
#   BUILD_DIR/tests/fuzz/hbrb_fuzz_<target> BUILD_DIR/fuzz-run/artifacts/<target>/crash-...
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
build=${1:?usage: run.sh BUILD_DIR [SECONDS_PER_TARGET]}
seconds=${2:-30}
jobs=${HBRB_FUZZ_JOBS:-$(nproc)}
seeds=$root/tests/fuzz/seeds
out=$build/fuzz-run
# HBRB_FUZZ_TARGETS="yaml recovery" runs only those (names without hbrb_fuzz_).
read -r -a targets <<<"${HBRB_FUZZ_TARGETS:-orbslam_text orbslam_binary yaml fbow dbow3 any database recovery rpc_convert}"

export ASAN_OPTIONS="${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1}"
export LSAN_OPTIONS="${LSAN_OPTIONS:-suppressions=$root/tests/support/lsan.supp:print_suppressions=0}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"

rm -rf "$out"
mkdir -p "$out"

run_one() {
  local t=$1
  local bin=$build/tests/fuzz/hbrb_fuzz_$t
  mkdir -p "$out/corpus/$t" "$out/artifacts/$t"
  cp "$seeds/$t"/* "$out/corpus/$t/"
  "$bin" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=2048 \
    -max_len=4096 -print_final_stats=1 -artifact_prefix="$out/artifacts/$t/" \
    "$out/corpus/$t" >"$out/$t.log" 2>&1
}

for t in "${targets[@]}"; do
  [ -x "$build/tests/fuzz/hbrb_fuzz_$t" ] || { echo "fuzz: $build/tests/fuzz/hbrb_fuzz_$t missing" >&2; exit 1; }
  [ -d "$seeds/$t" ] || { echo "fuzz: no seed folder $seeds/$t" >&2; exit 1; }
done

declare -A pid_of
failed=()
start=$SECONDS
running=0
for t in "${targets[@]}"; do
  if [ "$running" -ge "$jobs" ]; then
    wait -n || true
    running=$((running - 1))
  fi
  echo "fuzz: hbrb_fuzz_$t for ${seconds}s"
  run_one "$t" &
  pid_of[$t]=$!
  running=$((running + 1))
done
for t in "${targets[@]}"; do
  if wait "${pid_of[$t]}"; then
    runs=$(grep -Eo 'stat::number_of_executed_units: *[0-9]+' "$out/$t.log" | grep -Eo '[0-9]+$' || echo '?')
    echo "fuzz: hbrb_fuzz_$t ok ($runs executions, corpus $(ls "$out/corpus/$t" | wc -l) inputs)"
  else
    failed+=("$t")
    echo "fuzz: hbrb_fuzz_$t FAILED; end of $out/$t.log:" >&2
    tail -n 60 "$out/$t.log" >&2
    for a in "$out/artifacts/$t"/*; do
      [ -e "$a" ] || continue
      echo "fuzz: input $a ($(stat -c %s "$a") bytes), base64:" >&2
      head -c 4096 "$a" | base64 >&2
    done
  fi
done
echo "fuzz: ${#targets[@]} targets in $((SECONDS - start))s"
if [ ${#failed[@]} -gt 0 ]; then
  echo "fuzz: findings in ${failed[*]}" >&2
  exit 1
fi
