#!/usr/bin/env bash
# Bootstraps (installs missing Debian packages) and builds the default
# preset: every target, or only the targets named (build.sh pmd-lab).
# Shared by demo.sh and test.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/bootstrap.sh
cmake --preset default >/dev/null
if [ $# -gt 0 ]; then
  cmake --build --preset default --target "$@"
else
  cmake --build --preset default
fi
