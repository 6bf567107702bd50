#!/usr/bin/env bash
# The Debian package from a Release build (docs/packaging.md):
#   ./scripts/package.sh [OUT_DIR]     -> OUT_DIR/pmd_<version>_amd64.deb
# A plain Release configure (warnings are not errors, no tests), as a
# packager builds it; the test suite checks the package of its own tree
# (tests/install/check_package.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-build/package}
cmake -S . -B build/release -G Ninja -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF >/dev/null
cmake --build build/release -j2
cpack --config build/release/CPackConfig.cmake -B "$out"
ls -l "$out"/pmd_*_amd64.deb
