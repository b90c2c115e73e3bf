#!/usr/bin/env bash
# Makes the vocabulary hbrb_server starts on by default: trained by hbrb_train
# (k=10, L=4, the consistent HBRB clusterer, seed 1) from the sample images of Debian's opencv-doc
# package, so that a fresh machine needs nothing but Debian packages.
#
# Usage: scripts/make_default_vocab.sh [BUILD_DIR] [OUTPUT]
#   BUILD_DIR  where hbrb_train was built (default: build)
#   OUTPUT     vocabulary file to write (default: BUILD_DIR/default_vocab.hbrb)
# The output is deterministic: the same images and seed give the same file.
set -euo pipefail

build_dir="${1:-build}"
output="${2:-${build_dir}/default_vocab.hbrb}"
images=/usr/share/doc/opencv-doc/examples/data
trainer="${build_dir}/bin/hbrb_train"

if [ ! -d "${images}" ]; then
  echo "make_default_vocab: ${images} is missing; install the opencv-doc package" \
       "(scripts/install_deps.sh)" >&2
  exit 1
fi
if [ ! -x "${trainer}" ]; then
  echo "make_default_vocab: ${trainer} not found; build it first:" \
       "cmake --build ${build_dir} --target hbrb_train" >&2
  exit 1
fi
if [ -s "${output}" ]; then
  echo "make_default_vocab: ${output} already exists"
  exit 0
fi
"${trainer}" --images "${images}" --k 10 --L 4 --clusterer consistent --seed 1 --quiet \
  -o "${output}"
echo "make_default_vocab: wrote ${output}"
