#!/usr/bin/env bash
# The whole test suite: bootstrap, build, run every CTest test.
set -euo pipefail
cd "$(dirname "$0")/.."
# The target rig (tests/target) fails instead of skipping where it cannot run:
# CI never passes without the VM tests. PMD_TARGET_REQUIRED=0 lets them skip.
export PMD_TARGET_REQUIRED="${PMD_TARGET_REQUIRED:-1}"
./scripts/build.sh
ctest --preset default "$@"
