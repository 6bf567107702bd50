#!/usr/bin/env bash
# check_install.sh BUILD_DIR WORK_DIR CONSUMER_SRC CXX [SANITIZE_FLAGS]
# SANITIZE_FLAGS: the build's -fsanitize flags (the asan preset): its
# installed libraries are instrumented, so a program linking them needs
# the same flags, as an integrator's would.
set -euo pipefail
build=$1 work=$2 consumer=$3 cxx=$4 san=${5:-}
rm -rf "$work"
mkdir -p "$work"
cmake --install "$build" --prefix "$work/prefix" >/dev/null
test -x "$work/prefix/bin/pmd-lab" || { echo "pmd-lab not installed" >&2; exit 1; }
"$work/prefix/bin/pmd-lab" --help >/dev/null
test -f "$work/prefix/include/pmd/base/status.hpp" || { echo "headers not installed" >&2; exit 1; }
cmake -S "$consumer" -B "$work/consumer" -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DCMAKE_CXX_COMPILER="$cxx" -DCMAKE_PREFIX_PATH="$work/prefix" \
      -DCMAKE_CXX_FLAGS="$san" -DCMAKE_EXE_LINKER_FLAGS="$san" >"$work/configure.log" 2>&1 ||
  { cat "$work/configure.log" >&2; exit 1; }
cmake --build "$work/consumer" >"$work/build.log" 2>&1 || { cat "$work/build.log" >&2; exit 1; }
"$work/consumer/consumer"
