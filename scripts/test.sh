#!/usr/bin/env bash
# Installs every dependency by Debian package name, builds hbrb (Release) and
# runs the whole test suite through ctest; then builds and runs it again under
# AddressSanitizer and UndefinedBehaviorSanitizer; then builds the libFuzzer
# targets with clang and runs each for a bounded time from its seeds
# (tests/fuzz/README.md); in CI (CI=true) or with HBRB_CONTAINER_TEST=1, it
# last builds the container image with podman and runs the server from it
# (scripts/container_test.sh: root, 16 GiB of disk, about 15-25 minutes).
#
#   bash scripts/test.sh                      # the three passes (and the image in CI)
#   HBRB_SANITIZERS=0 bash scripts/test.sh    # without the sanitizer pass
#   HBRB_FUZZ_SECONDS=0 bash scripts/test.sh  # without the fuzz pass
#   HBRB_FUZZ_SECONDS=60 bash scripts/test.sh # each fuzz target for 60 s (default 30)
#   HBRB_CONTAINER_TEST=1 bash scripts/test.sh # with the container image, outside CI too
#   HBRB_CONTAINER_TEST=0 bash scripts/test.sh # without it, in CI too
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
  # use_tls=0: LeakSanitizer's exit-time check crashes walking the dynamic TLS
  # that OpenCV's GDAL image plugin leaves in any process that loaded it; no
  # hbrb code keeps heap memory reachable only from thread-local storage.
  export LSAN_OPTIONS="suppressions=$root/tests/support/lsan.supp:print_suppressions=0:use_tls=0"
  export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
  # Warnings are already errors in the Release pass; instrumented code draws
  # false maybe-uninitialized warnings from GCC 12, so they stay warnings here.
  run_suite "$root/build-sanitize" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DHBRB_SANITIZE=address,undefined -DHBRB_BUILD_BENCHMARKS=OFF -DHBRB_WERROR=OFF
fi

# Fuzzing: the clang build of the libraries (ASan + UBSan + coverage) and the
# fuzz targets only, each run from a fresh copy of its seeds; any finding
# fails the script.
fuzz_seconds=${HBRB_FUZZ_SECONDS:-30}
if [ "$fuzz_seconds" = 0 ]; then
  echo "== fuzz: skipped (HBRB_FUZZ_SECONDS=0)"
elif ! command -v clang >/dev/null || ! command -v clang++ >/dev/null; then
  echo "== fuzz: SKIPPED: clang/clang++ not found (scripts/install_deps.sh installs clang and libclang-rt-14-dev)"
else
  fuzz_start=$SECONDS
  echo "== configure $root/build-fuzz (clang, HBRB_FUZZ=ON)"
  CC=clang CXX=clang++ cmake -S "$root" -B "$root/build-fuzz" -G Ninja \
    -DCMAKE_BUILD_TYPE=RelWithDebInfo -DHBRB_FUZZ=ON -DHBRB_BUILD_TESTS=OFF \
    -DHBRB_BUILD_BENCHMARKS=OFF -DHBRB_WERROR=OFF
  echo "== build $root/build-fuzz (fuzz targets only)"
  cmake --build "$root/build-fuzz" -j"$jobs" --target hbrb_fuzz
  echo "== fuzz: every target for ${fuzz_seconds}s"
  bash "$root/tests/fuzz/run.sh" "$root/build-fuzz" "$fuzz_seconds"
  echo "== fuzz: done in $((SECONDS - fuzz_start))s"
fi

# The container image, built and run for real (README, "Containers"). It
# starts only when the passes above left it time: CI stops at 90 minutes, and
# the image takes up to 25 on a loaded machine.
container_default=0
[ "${CI:-}" = true ] && container_default=1
if [ "${HBRB_CONTAINER_TEST:-$container_default}" = 0 ]; then
  echo "== container: skipped (set HBRB_CONTAINER_TEST=1 to build and run the image; CI does)"
elif [ "$(id -u)" -ne 0 ]; then
  echo "== container: SKIPPED: needs root (debootstrap, chroot and mounts)"
elif [ "$SECONDS" -gt $((55 * 60)) ]; then
  echo "== container: SKIPPED: the passes above took $((SECONDS / 60)) minutes, and the image" \
    "needs up to 25 more; run scripts/container_test.sh on its own"
else
  echo "== container: scripts/container_test.sh (after $((SECONDS / 60)) minutes)"
  bash "$root/scripts/container_test.sh" --jobs "$jobs" --git-ref HEAD
fi
