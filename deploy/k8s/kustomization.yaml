# An hbrb fleet on Kubernetes: kubectl apply -k deploy/k8s
#   hbrb-vocabulary  Deployment of stateless replicas (Transform, Score, Info)
#   hbrb-shard       StatefulSet of database shards, a volume each; shard 0
#                    also takes training jobs
#   hbrb-router      nginx: the one gRPC address robots use (port 8080)
# router/nginx.conf is rendered by render_router_config.sh from the shard
# count below; render it again when the shard count changes.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: hbrb
resources:
  - namespace.yaml
  - vocabulary.yaml
  - shards.yaml
  - router.yaml
configMapGenerator:
  - name: hbrb-router-config
    files:
      - router/nginx.conf
labels:
  - pairs:
      app.kubernetes.io/part-of: hbrb
