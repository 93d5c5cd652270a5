#!/usr/bin/env bash
# The worker-only build, as a rollout host without LibTorch makes it: configures build-worker/
# with MARLA_BUILD_LEARNER=OFF and LibTorch hidden from CMake, builds everything it defines
# (marla-worker, marla-agent, marla-field, every room but learner/ and cli/, their tests, env_bench; not the Python
# module) and runs its tests.
# Exit status non-zero if any step fails. .ci/run runs it after the main build.
set -euo pipefail
cd "$(dirname "$0")/.."
JOBS="${MARLA_BUILD_JOBS:-$(nproc)}"
cmake -S . -B build-worker -DCMAKE_BUILD_TYPE=Release -DMARLA_BUILD_LEARNER=OFF \
  -DCMAKE_DISABLE_FIND_PACKAGE_Torch=ON -DMARLA_BUILD_PYTHON=OFF ${MARLA_CMAKE_ARGS:-}
cmake --build build-worker -j "$JOBS"
test -x build-worker/bin/marla-worker && test -x build-worker/bin/marla-agent && test -x build-worker/bin/marla-field
if [ -e build-worker/bin/marla ] || [ -e build-worker/bin/marla-learner ]; then
  echo "worker_only_build: the worker-only build made learner binaries" >&2
  exit 1
fi
build-worker/bin/marla-worker --help > /dev/null
ctest --test-dir build-worker --output-on-failure -j "$JOBS"
echo "worker_only_build: marla-worker, marla-agent, marla-field and their tests built and passed without LibTorch"
