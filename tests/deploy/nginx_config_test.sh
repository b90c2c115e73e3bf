#!/bin/sh
# The generator's output is a configuration nginx accepts (nginx -t), its
# usage errors exit 2, and the routes it promises are in it.
# Usage: nginx_config_test.sh SOURCE_DIR. Exit 77 (skip) without nginx.
set -u
render=$1/deploy/nginx/render_config.sh
nginx=$(command -v nginx || echo /usr/sbin/nginx)
if [ ! -x "$nginx" ]; then
  echo "nginx missing (scripts/install_deps.sh installs nginx-light)"
  exit 77
fi
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
chmod 755 "$dir"
fail() { echo "FAIL: $*"; exit 1; }

sh "$render" --listen 127.0.0.1:1 --replica 127.0.0.1:2 --replica 127.0.0.1:3 \
  --shard 127.0.0.1:2 --shard 127.0.0.1:3 --trainer 127.0.0.1:2 --trainer 127.0.0.1:3 \
  --shard-ports 10 --prefix "$dir" > "$dir/nginx.conf" || fail "render failed"
"$nginx" -t -q -p "$dir" -c "$dir/nginx.conf" || fail "nginx -t refused the configuration"
grep -q 'hash $http_x_hbrb_database consistent;' "$dir/nginx.conf" || fail "no consistent hash"
grep -q 'server 127.0.0.1:3 backup;' "$dir/nginx.conf" || fail "second trainer is not a backup"
grep -q 'listen 127.0.0.1:11 http2;' "$dir/nginx.conf" || fail "no route of shard 1"
[ "$(grep -c 'max_fails=0' "$dir/nginx.conf")" = 4 ] || fail "a shard may be marked down"

sh "$render" --listen 127.0.0.1:1 --replica 127.0.0.1:2 > /dev/null 2>&1
[ $? = 2 ] || fail "no --shard: not a usage error"
sh "$render" --listen 127.0.0.1:1 --replica a:1 --shard a:1 --bogus 1 > /dev/null 2>&1
[ $? = 2 ] || fail "unknown option: not a usage error"
sh "$render" --listen 127.0.0.1:1 --replica a:1 --shard a:1 --shard-ports x > /dev/null 2>&1
[ $? = 2 ] || fail "--shard-ports x: not a usage error"
echo "nginx config: ok"
