#!/usr/bin/env bash
# Bootstraps (installs missing Debian packages) and builds the default
# preset. Shared by demo.sh and test.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/bootstrap.sh
cmake --preset default >/dev/null
cmake --build --preset default
