#!/usr/bin/env bash
# check_install.sh BUILD_DIR WORK_DIR CONSUMER_SRC CXX
set -euo pipefail
build=$1 work=$2 consumer=$3 cxx=$4
rm -rf "$work"
cmake --install "$build" --prefix "$work/prefix" >/dev/null
test -x "$work/prefix/bin/pmd-lab" || { echo "pmd-lab not installed" >&2; exit 1; }
"$work/prefix/bin/pmd-lab" --help >/dev/null
test -f "$work/prefix/include/pmd/metrology/core/status.hpp" || { echo "headers not installed" >&2; exit 1; }
cmake -S "$consumer" -B "$work/consumer" -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DCMAKE_CXX_COMPILER="$cxx" -DCMAKE_PREFIX_PATH="$work/prefix" >/dev/null
cmake --build "$work/consumer" >/dev/null
"$work/consumer/consumer"
