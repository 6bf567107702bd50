#!/usr/bin/env bash
# The whole test suite: bootstrap, build, run every CTest test.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/build.sh
ctest --preset default "$@"
