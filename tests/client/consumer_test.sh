#!/bin/sh
# Builds tests/client/consumer against the installed package at C++$3 and
# runs it against the installed hbrb_server; checks that the core-only
# program links no gRPC, protobuf or OpenCV.
# Usage: consumer_test.sh PREFIX SOURCE_DIR STANDARD WORK_DIR VOCABULARY
set -eu
prefix=$1 source=$2 standard=$3 work=$4 vocabulary=$5
rm -rf "$work"
cmake -S "$source" -B "$work" -DCMAKE_PREFIX_PATH="$prefix" -DHBRB_CONSUMER_STANDARD="$standard" \
  -DCMAKE_BUILD_TYPE=Release > "$work.configure.log" 2>&1 || { cat "$work.configure.log"; exit 1; }
cmake --build "$work" -j2
"$work/hbrb_core_consumer" "$vocabulary"
if ldd "$work/hbrb_core_consumer" | grep -E 'grpc|protobuf|opencv'; then
  echo "hbrb_core_consumer links the libraries above"
  exit 1
fi
"$work/hbrb_consumer" "$prefix/bin/hbrb_server" "$vocabulary"
