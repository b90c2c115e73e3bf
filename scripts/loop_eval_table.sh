#!/usr/bin/env bash
# Trains k-majority, HBRB and consistent HBRB vocabularies on all of
# data/train with identical options and compares them, with the DBoW3
# vocabulary of data/interop as reference, at loop detection (rtabmap-loops)
# and place recognition (kitti07) with `hbrb_eval loops`. Prints the markdown
# table; the CSV and PR-curve PNG files go to OUT_DIR/results-LN.
#
# Usage: scripts/loop_eval_table.sh [--L N] [OUT_DIR]
#   --L N     depth of the trained vocabularies (5); k is 10 and the seed 1
#   OUT_DIR   output folder (default /tmp/hbrb-loop-eval)
# Environment: HBRB_BUILD_DIR (default build), HBRB_DATA_DIR (default
# ../shared/data). Vocabularies already in OUT_DIR are reused.
set -euo pipefail

depth=5
out_dir=/tmp/hbrb-loop-eval
while [ $# -gt 0 ]; do
  case "$1" in
    --L) [ $# -ge 2 ] || { echo "loop_eval_table: --L needs a value" >&2; exit 2; }
         depth="$2"; shift 2 ;;
    -h|--help) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "loop_eval_table: unknown option '$1'" >&2; exit 2 ;;
    *) out_dir="$1"; shift ;;
  esac
done
case "${depth}" in
  ''|*[!0-9]*) echo "loop_eval_table: --L '${depth}' is not a positive integer" >&2; exit 2 ;;
esac

build_dir="${HBRB_BUILD_DIR:-build}"
data_dir="${HBRB_DATA_DIR:-../shared/data}"
trainer="${build_dir}/bin/hbrb_train"
evaluator="${build_dir}/bin/hbrb_eval"
reference="${data_dir}/interop/dbow3-k10L5/vocabulary.yml.gz"

for binary in "${trainer}" "${evaluator}"; do
  if [ ! -x "${binary}" ]; then
    echo "loop_eval_table: ${binary} not found; build it first:" \
         "cmake --build ${build_dir} --target hbrb_train hbrb_eval" \
         "(or set HBRB_BUILD_DIR)" >&2
    exit 1
  fi
done
for needed in "${data_dir}/train" "${reference}" "${data_dir}/eval/rtabmap-loops/ground_truth.bmp" \
              "${data_dir}/eval/kitti07/poses.txt"; do
  if [ ! -e "${needed}" ]; then
    echo "loop_eval_table: ${needed} is missing (set HBRB_DATA_DIR to the shared data folder)" >&2
    exit 1
  fi
done

mkdir -p "${out_dir}"
vocabularies=()
for clusterer in kmajority hbrb consistent; do
  vocabulary="${out_dir}/${clusterer}-k10L${depth}.hbrb"
  if [ ! -s "${vocabulary}" ]; then
    echo "loop_eval_table: training ${vocabulary}" >&2
    "${trainer}" --images "${data_dir}/train" --k 10 --L "${depth}" --clusterer "${clusterer}" \
      --seed 1 --quiet --format native --stats "${vocabulary}.stats.json" \
      -o "${vocabulary}.partial" >&2
    mv "${vocabulary}.partial" "${vocabulary}"
  fi
  vocabularies+=("${clusterer}-k10L${depth}=${vocabulary}")
done

"${evaluator}" loops --vocab "${vocabularies[@]}" "dbow3-k10L5=${reference}" \
  --data "${data_dir}" -o "${out_dir}/results-L${depth}"
