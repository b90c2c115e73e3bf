#!/usr/bin/env bash
# Trains hbrb's default vocabulary with hbrb's own trainer from the sample
# images of Debian's opencv-doc package (BSD/Apache-licensed OpenCV samples).
#
#   scripts/make_default_vocab.sh BUILD_DIR OUT_FILE
#
# k=10, L=4 (about 10^4 words), consistent HBRB, ORB-SLAM-style keypoint
# distribution, fixed seed: the same packages give the same file.
set -euo pipefail
build=${1:?usage: make_default_vocab.sh BUILD_DIR OUT_FILE}
out=${2:?usage: make_default_vocab.sh BUILD_DIR OUT_FILE}
images=/usr/share/doc/opencv-doc/examples/data
if [ ! -d "$images" ]; then
  echo "make_default_vocab: $images is missing: install the Debian package opencv-doc" >&2
  exit 1
fi
mkdir -p "$(dirname "$out")"
"$build/common/hbrb_train" --images "$images" --k 10 --L 4 --clusterer consistent \
  --seed 1 --distribute --quiet -o "$out" --format native
