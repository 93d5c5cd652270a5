#!/usr/bin/env bash
# Installs every Debian package MARLA needs, then configures and builds Release into build/.
# Idempotent: packages already present are not reinstalled, and a second run with nothing
# changed only re-runs an up-to-date incremental build (seconds).
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  cmake g++ make pkg-config
  libtorch-dev libopenblas0-openmp libgloo-dev
  cppzmq-dev libzmq3-dev
  libprotobuf-dev protobuf-compiler zlib1g-dev
  libeigen3-dev libspdlog-dev libfmt-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libcli11-dev nlohmann-json3-dev
  clang libclang-rt-14-dev clang-format clang-tidy
  slurm-wlm munge
  prometheus prometheus-node-exporter
  python3 python3-yaml python3-matplotlib
  python3-dev python3-numpy python3-pybind11 pybind11-dev python3-pytest python3-torch
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup.sh: installing ${missing[*]}"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -y
  $SUDO apt-get install -y --no-install-recommends "${missing[@]}"
fi

JOBS="${MARLA_BUILD_JOBS:-$(nproc)}"
# MARLA_CMAKE_ARGS: extra configure options, e.g. "-DMARLA_WERROR=ON" (.ci/run).
read -r -a CMAKE_ARGS <<< "${MARLA_CMAKE_ARGS:-}"
if [ ! -f build/CMakeCache.txt ] || [ ${#CMAKE_ARGS[@]} -gt 0 ]; then
  cmake -S . -B build -DCMAKE_BUILD_TYPE=Release "${CMAKE_ARGS[@]}"
fi
cmake --build build -j "$JOBS"
