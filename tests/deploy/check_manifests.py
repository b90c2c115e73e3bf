#!/usr/bin/python3
"""Parse-checks the Kubernetes manifests of deploy/k8s (no cluster is needed).

Every file the kustomization names parses as YAML; every object has its
identity; the StatefulSet has its headless Service, a volume per shard and a
ClusterIP Service per shard; every Service selects the pods of a workload;
every hbrb container has gRPC probes on a port it declares, resource
requests, and flags the server knows; the router's configuration is what the
generator renders today, with one shard route per shard.

Usage: check_manifests.py SOURCE_DIR HBRB_SERVER_BINARY
Exit 77 (skip) when python3-yaml is missing.
"""
import os
import re
import subprocess
import sys

try:
    import yaml
except ImportError:
    print("python3-yaml missing (scripts/install_deps.sh installs it)")
    sys.exit(77)

failures = []


def check(condition, message):
    if not condition:
        failures.append(message)


def main():
    source, server = sys.argv[1], sys.argv[2]
    k8s = os.path.join(source, "deploy", "k8s")
    with open(os.path.join(k8s, "kustomization.yaml")) as f:
        kustomization = yaml.safe_load(f)
    check(kustomization.get("kind") == "Kustomization", "kustomization.yaml: kind")
    objects = []
    for resource in kustomization["resources"]:
        path = os.path.join(k8s, resource)
        check(os.path.isfile(path), f"{resource}: listed but missing")
        with open(path) as f:
            for document in yaml.safe_load_all(f):
                if document is None:
                    continue
                for key in ("apiVersion", "kind", "metadata"):
                    check(key in document, f"{resource}: an object without {key}")
                check(bool(document.get("metadata", {}).get("name")),
                      f"{resource}: an object without a name")
                objects.append((resource, document))
    by_kind = {}
    for resource, document in objects:
        by_kind.setdefault(document["kind"], {})[document["metadata"]["name"]] = document

    workloads = list(by_kind.get("Deployment", {}).values()) + list(
        by_kind.get("StatefulSet", {}).values())
    check("hbrb-vocabulary" in by_kind.get("Deployment", {}), "no hbrb-vocabulary Deployment")
    check("hbrb-router" in by_kind.get("Deployment", {}), "no hbrb-router Deployment")
    shards = by_kind.get("StatefulSet", {}).get("hbrb-shard")
    check(shards is not None, "no hbrb-shard StatefulSet")
    if shards is None:
        return
    replicas = shards["spec"]["replicas"]
    headless = by_kind.get("Service", {}).get(shards["spec"]["serviceName"])
    check(headless is not None and headless["spec"].get("clusterIP") == "None",
          "the StatefulSet's serviceName is not a headless Service")
    check(bool(shards["spec"].get("volumeClaimTemplates")), "shards without a volume each")
    mounts = [m["name"] for c in shards["spec"]["template"]["spec"]["containers"]
              for m in c.get("volumeMounts", [])]
    for claim in shards["spec"].get("volumeClaimTemplates", []):
        check(claim["metadata"]["name"] in mounts, "a volume claim that no container mounts")
    for i in range(replicas):
        service = by_kind.get("Service", {}).get(f"hbrb-shard-{i}")
        check(service is not None, f"no Service hbrb-shard-{i} for shard {i}")
        if service:
            check(service["spec"]["selector"].get("statefulset.kubernetes.io/pod-name") ==
                  f"hbrb-shard-{i}", f"Service hbrb-shard-{i} does not select its pod")

    # Every Service selects a workload's pods (the per-shard ones a pod name).
    for name, service in by_kind.get("Service", {}).items():
        selector = service["spec"].get("selector", {})
        if "statefulset.kubernetes.io/pod-name" in selector:
            continue
        matched = any(all(w["spec"]["template"]["metadata"]["labels"].get(k) == v
                          for k, v in selector.items()) for w in workloads)
        check(matched, f"Service {name} selects no workload's pods")
        for workload in workloads:
            labels = workload["spec"]["template"]["metadata"]["labels"]
            check(all(labels.get(k) == v for k, v in workload["spec"]["selector"]["matchLabels"].items()),
                  f"{workload['metadata']['name']}: selector does not match its pods")

    help_text = subprocess.run([server, "--help"], capture_output=True, text=True).stdout
    for workload in workloads:
        for container in workload["spec"]["template"]["spec"]["containers"]:
            where = f"{workload['metadata']['name']}/{container['name']}"
            ports = {p["containerPort"] for p in container.get("ports", [])}
            check("requests" in container.get("resources", {}), f"{where}: no resource requests")
            for probe in ("readinessProbe", "livenessProbe"):
                check(probe in container, f"{where}: no {probe}")
            if container["name"] != "hbrb-server":
                continue
            for probe in ("readinessProbe", "livenessProbe", "startupProbe"):
                grpc = container.get(probe, {}).get("grpc")
                check(grpc is not None, f"{where}: {probe} is not a gRPC health probe")
                if grpc:
                    check(grpc["port"] in ports, f"{where}: {probe} on an undeclared port")
            for arg in container.get("args", []):
                flag = arg.split("=", 1)[0]
                check(re.search(re.escape(flag) + r"\b", help_text) is not None,
                      f"{where}: hbrb_server has no flag {flag}")

    # The router's configuration is the generator's, one route per shard.
    rendered = subprocess.run(["sh", os.path.join(k8s, "render_router_config.sh")],
                              capture_output=True, text=True, check=True).stdout
    with open(os.path.join(k8s, "router", "nginx.conf")) as f:
        check(f.read() == rendered,
              "router/nginx.conf differs from render_router_config.sh's output: render it again")
    shard_servers = re.findall(r"upstream hbrb_shard_\d+", rendered)
    check(len(shard_servers) == replicas,
          f"the router routes {len(shard_servers)} shards, the StatefulSet runs {replicas}")
    router = by_kind["Deployment"]["hbrb-router"]["spec"]["template"]["spec"]["containers"][0]
    router_ports = {p["containerPort"] for p in router["ports"]}
    for i in range(replicas):
        check(8100 + i in router_ports, f"the router does not declare shard {i}'s port {8100 + i}")


main()
if failures:
    for failure in failures:
        print("FAIL:", failure)
    sys.exit(1)
print("manifests: ok")
