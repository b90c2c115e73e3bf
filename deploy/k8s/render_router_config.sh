#!/bin/sh
# Renders router/nginx.conf for the manifests: 3 vocabulary replicas behind
# their Service, shards 0-2 by their own Services, training on shard 0.
# Usage: render_router_config.sh > router/nginx.conf
set -eu
here=$(cd "$(dirname "$0")" && pwd)
exec sh "$here/../nginx/render_config.sh" \
  --listen 0.0.0.0:8080 \
  --replica hbrb-vocabulary.hbrb.svc.cluster.local:50051 \
  --shard hbrb-shard-0.hbrb.svc.cluster.local:50051 \
  --shard hbrb-shard-1.hbrb.svc.cluster.local:50051 \
  --shard hbrb-shard-2.hbrb.svc.cluster.local:50051 \
  --trainer hbrb-shard-0.hbrb.svc.cluster.local:50051 \
  --shard-ports 8100
