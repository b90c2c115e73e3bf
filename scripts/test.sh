#!/usr/bin/env bash
# Installs every dependency by Debian package name, builds hbrb (Release) and
# runs the whole test suite through ctest; then builds and runs it again under
# AddressSanitizer and UndefinedBehaviorSanitizer.
#
#   bash scripts/test.sh             # both passes
#   HBRB_SANITIZERS=0 bash scripts/test.sh   # the Release pass only
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/install_deps.sh"
jobs=$(nproc)

run_suite() {
  local dir=$1
  shift
  echo "== configure $dir $*"
  cmake -S "$root" -B "$dir" -G Ninja "$@"
  echo "== build $dir"
  cmake --build "$dir" -j"$jobs"
  echo "== test $dir"
  (cd "$dir" && ctest --output-on-failure -j"$jobs" --timeout 900)
}

run_suite "$root/build" -DCMAKE_BUILD_TYPE=Release

if [ "${HBRB_SANITIZERS:-1}" != 0 ]; then
  export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:strict_string_checks=1"
  export LSAN_OPTIONS="suppressions=$root/tests/support/lsan.supp:print_suppressions=0"
  export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
  # Warnings are already errors in the Release pass; instrumented code draws
  # false maybe-uninitialized warnings from GCC 12, so they stay warnings here.
  run_suite "$root/build-sanitize" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DHBRB_SANITIZE=address,undefined -DHBRB_BUILD_BENCHMARKS=OFF -DHBRB_WERROR=OFF
fi
