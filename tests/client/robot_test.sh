#!/bin/sh
# Runs the example robot on the RTAB-Map walk against a real hbrb_server
# serving the DBoW3 k=10 L=5 vocabulary of the interop data. Exit 77 (skip)
# when the shared data is absent.
# Usage: robot_test.sh SERVER_BINARY ROBOT_BINARY DATA_DIR
set -u
server=$1 robot=$2 data=${HBRB_DATA_DIR:-$3}
vocabulary=$data/interop/dbow3-k10L5/vocabulary.yml.gz
walk=$data/eval/rtabmap-loops
if [ ! -f "$vocabulary" ] || [ ! -d "$walk/images" ]; then
  echo "shared data missing: $vocabulary or $walk (set HBRB_DATA_DIR)"
  exit 77
fi
# A port of this process's own (loopback; the server refuses a port in use).
port=$((20000 + $$ % 20000))
"$server" --vocab "$vocabulary" --listen "127.0.0.1:$port" --log-level warn &
server_pid=$!
trap 'kill $server_pid 2>/dev/null; wait $server_pid 2>/dev/null' EXIT
images=$(ls "$walk/images" | sort -n | sed "s|^|$walk/images/|")
# shellcheck disable=SC2086
"$robot" "127.0.0.1:$port" "$walk/ground_truth.bmp" $images
