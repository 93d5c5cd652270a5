#!/usr/bin/python3
"""What can be checked of the container and Kubernetes recipes without a cluster or an image
build: the manifests parse and hang together, and the image builds with deploy/setup.sh (the
same commands as a Debian host) and runs as a non-root user.
Usage: check_manifests.py SOURCE_DIR"""
import pathlib
import sys

import yaml

src = pathlib.Path(sys.argv[1])
errors = []
docs = [d for d in yaml.safe_load_all((src / "deploy/kubernetes/marla.yaml").read_text()) if d]
kinds = sorted(d["kind"] for d in docs)
if kinds != ["Deployment", "Deployment", "PersistentVolumeClaim", "Service"]:
    errors.append(f"unexpected kinds {kinds}")
deployments = {d["metadata"]["name"]: d for d in docs if d["kind"] == "Deployment"}
service = next(d for d in docs if d["kind"] == "Service")
for name, d in deployments.items():
    spec = d["spec"]
    if spec["selector"]["matchLabels"] != spec["template"]["metadata"]["labels"]:
        errors.append(f"{name}: selector does not match the pod labels")
    pod = spec["template"]["spec"]
    if not pod.get("securityContext", {}).get("runAsNonRoot"):
        errors.append(f"{name}: not runAsNonRoot")
    mounted = {m["name"] for c in pod["containers"] for m in c.get("volumeMounts", [])}
    declared = {v["name"] for v in pod.get("volumes", [])}
    if mounted - declared:
        errors.append(f"{name}: mounts undeclared volumes {mounted - declared}")
learner = deployments["marla-learner"]["spec"]["template"]
if service["spec"]["selector"] != {k: learner["metadata"]["labels"][k] for k in service["spec"]["selector"]}:
    errors.append("the Service does not select the learner")
worker_cmd = " ".join(deployments["marla-worker"]["spec"]["template"]["spec"]["containers"][0]["command"])
if f"tcp://{service['metadata']['name']}:{service['spec']['ports'][0]['port']}" not in worker_cmd:
    errors.append("the workers do not connect to the learner's Service")
for role, d in deployments.items():
    text = yaml.safe_dump(d)
    if "--curve-secret" not in text:
        errors.append(f"{role}: runs without CURVE")
dockerfile = (src / "deploy/container/Dockerfile").read_text()
for needle in ["FROM debian:12 AS build", "deploy/setup.sh", "USER 999:999"]:
    if needle not in dockerfile:
        errors.append(f"Dockerfile lacks {needle!r}")
if errors:
    print("FAILED:\n  " + "\n  ".join(errors))
    sys.exit(1)
print(f"PASSED: {len(docs)} Kubernetes objects and the Dockerfile check out")
