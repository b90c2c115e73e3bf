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
# The kernel picks the port; the server names it in its start-up line.
log=$(mktemp)
"$server" --vocab "$vocabulary" --listen 127.0.0.1:0 --access-log off > "$log" 2>&1 &
server_pid=$!
trap 'kill $server_pid 2>/dev/null; wait $server_pid 2>/dev/null; rm -f "$log"' EXIT
port=""
for _ in $(seq 1 600); do
  port=$(sed -n 's/.*listening on .* (port \([0-9]*\)).*/\1/p' "$log" | head -n 1)
  [ -n "$port" ] && break
  kill -0 $server_pid 2>/dev/null || break
  sleep 0.1
done
if [ -z "$port" ]; then
  echo "hbrb_server did not start:"
  cat "$log"
  exit 1
fi
images=$(ls "$walk/images" | sort -n | sed "s|^|$walk/images/|")
# shellcheck disable=SC2086
"$robot" "127.0.0.1:$port" "$walk/ground_truth.bmp" $images
