#!/usr/bin/env bash
# The checks .ci/run makes before the tests:
#   clang-format: every tracked C++ file is formatted as .clang-format says (fix with
#     `git ls-files '*.cc' '*.h' | xargs clang-format -i`);
#   clang-tidy: the bug and needless-copy checks of .clang-tidy on the LibTorch-free rooms and
#     the commands (every room but learner/), against build/compile_commands.json.
#     learner/ is left out: each of its translation units parses LibTorch's headers, which
#     would add about ten minutes on two cores. GCC-only flags in the compile commands (the
#     -Wno-error=restrict of MARLA_WERROR) are unknown to clang: -Wno-unknown-warning-option.
# Exit status 1 on any finding. Needs a configured build/ (deploy/setup.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
status=0
mapfile -t sources < <(git ls-files '*.cc' '*.h')
if ! clang-format --dry-run -Werror "${sources[@]}"; then
  echo "lint: clang-format would change the files above (git ls-files '*.cc' '*.h' | xargs clang-format -i)" >&2
  status=1
fi
[ -f build/compile_commands.json ] || { echo "lint: build/compile_commands.json missing: run deploy/setup.sh" >&2; exit 2; }
mapfile -t tidy < <(git ls-files 'process/*.cc' 'env/*.cc' 'evaluation/*.cc' 'policies/*.cc' 'wire/*.cc' 'batch_check/*.cc' \
  'comparison/*.cc' 'rollout_worker/*.cc' 'field/*.cc' 'cli/*.cc')
if ! printf '%s\n' "${tidy[@]}" | xargs -P "$(nproc)" -n 4 clang-tidy -p build --quiet --extra-arg=-Wno-unknown-warning-option 2>/dev/null; then
  echo "lint: clang-tidy found the problems above" >&2
  status=1
fi
exit $status
