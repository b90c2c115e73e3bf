#!/usr/bin/env bash
# The main job on a fresh Debian 12 machine: installs the dependencies, builds
# hbrb, makes the default vocabulary (once) and starts hbrb_server on it at
# 127.0.0.1:50051, then shows one client call against it. Extra arguments go
# to hbrb_server (e.g. --listen 127.0.0.1:6000 --log-level debug; `hbrb_server --help`).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build="$root/build"
bash "$root/scripts/install_deps.sh"
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build "$build" -j"$(nproc)" --target hbrb_server hbrb_client hbrb_train hbrb_inspect
vocab="$build/default-vocabulary.hbrb"
[ -f "$vocab" ] || bash "$root/scripts/make_default_vocab.sh" "$build" "$vocab"
"$build/bin/hbrb_inspect" "$vocab"

listen=127.0.0.1:50051
args=("$@")
for ((i = 0; i < ${#args[@]}; ++i)); do
  case "${args[$i]}" in
    --listen) listen=${args[$((i + 1))]} ;;
    --listen=*) listen=${args[$i]#--listen=} ;;
  esac
done
"$build/bin/hbrb_server" --vocab "$vocab" --data-dir "$build/data" "$@" &
server=$!
trap 'kill -TERM $server 2>/dev/null; wait $server' INT TERM
for _ in $(seq 1 50); do
  "$build/bin/hbrb_client" --server "$listen" info >/dev/null 2>&1 && break
  sleep 0.2
done
echo "== hbrb_client --server $listen info"
"$build/bin/hbrb_client" --server "$listen" info
echo "== hbrb_client --server $listen transform $(basename /usr/share/doc/opencv-doc/examples/data/graf1.png)"
"$build/bin/hbrb_client" --server "$listen" transform /usr/share/doc/opencv-doc/examples/data/graf1.png | head -5
echo "hbrb_server is running on $listen (pid $server); Ctrl-C stops it."
wait $server
