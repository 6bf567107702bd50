#!/usr/bin/env bash
# check_sdk_install.sh BUILD_DIR WORK_DIR CC CXX PMDD [SANITIZE_FLAGS]
# The SDK as an equipment vendor gets it: `cmake --install --component sdk`
# into a scratch prefix; the installed examples configured and built out of
# tree with find_package(PmdSdk), the C example once more with pkg-config
# (pmd-sdk-c); then both run against a pmdd started here (state under
# /tmp, no TCP, stopped with SIGTERM). PMD_SDK_TEST_PMDD overrides PMDD.
# SANITIZE_FLAGS: the build's -fsanitize flags (the asan preset), which an
# application linking a sanitized SDK needs as well.
set -euo pipefail
build=$1 work=$2 cc=$3 cxx=$4 pmdd=${PMD_SDK_TEST_PMDD:-$5} san=${6:-}
rm -rf "$work"
prefix=$work/prefix
cmake --install "$build" --component sdk --prefix "$prefix" >/dev/null
for f in include/pmd/client.hpp include/pmd/pmd.h include/pmd/v1/measurements.pb.h include/pmd/protocol/crc32c.hpp; do
  test -f "$prefix/$f" || { echo "not installed: $f" >&2; exit 1; }
done
libdir=$(dirname "$(find "$prefix" -name "libpmd_sdk.so.*" | head -1)")
test -f "$libdir/cmake/PmdSdk/PmdSdkConfig.cmake" || { echo "no PmdSdkConfig.cmake" >&2; exit 1; }
test -f "$libdir/pkgconfig/pmd-sdk.pc" || { echo "no pmd-sdk.pc" >&2; exit 1; }
examples=$(find "$prefix" -type d -name sdk-examples | head -1)
test -f "$examples/CMakeLists.txt" || { echo "examples not installed" >&2; exit 1; }

cmake -S "$examples" -B "$work/examples" -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DCMAKE_C_COMPILER="$cc" -DCMAKE_CXX_COMPILER="$cxx" -DCMAKE_PREFIX_PATH="$prefix" \
      -DCMAKE_C_FLAGS="$san" -DCMAKE_CXX_FLAGS="$san" -DCMAKE_EXE_LINKER_FLAGS="$san" >"$work/configure.log" 2>&1 ||
  { cat "$work/configure.log" >&2; exit 1; }
cmake --build "$work/examples" -j2 >"$work/build.log" 2>&1 || { cat "$work/build.log" >&2; exit 1; }

# pkg-config: the C example with pmd-sdk-c; pmd-sdk resolves its requirements.
export PKG_CONFIG_PATH=$libdir/pkgconfig
"$cc" -std=c99 $san -o "$work/pmd_example_c_pc" "$examples/c/measure.c" $(pkg-config --cflags --libs pmd-sdk-c) -lm \
      -Wl,-rpath,"$libdir"
pkg-config --cflags --libs pmd-sdk >/dev/null
case "$(pkg-config --variable=includedir pmd-sdk)" in
  "$libdir"/../*|"$prefix"/*) ;;
  *) echo "pmd-sdk.pc points elsewhere: $(pkg-config --variable=includedir pmd-sdk)" >&2; exit 1 ;;
esac

state=$(mktemp -d /tmp/pmd-sdk-inst-XXXXXX)
printf '{"plc": false, "api": {"tcp": ""}}' >"$state/config.json"
"$pmdd" --config "$state/config.json" --state-dir "$state/s" >"$state/pmdd.log" 2>&1 &
pid=$!
stop() {
  kill -TERM "$pid" 2>/dev/null || true
  for _ in $(seq 150); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
  kill -KILL "$pid" 2>/dev/null || true
  wait "$pid" 2>/dev/null || true
  rm -rf "$state"
}
trap stop EXIT
for _ in $(seq 300); do test -S "$state/s/pmdd.sock" && break; sleep 0.1; done
test -S "$state/s/pmdd.sock" || { cat "$state/pmdd.log" >&2; exit 1; }

target=unix:$state/s/pmdd.sock
"$work/examples/pmd_example_cpp" "$target" sim-300-200 height "$work/height.csv" | tee "$work/cpp.out"
grep -q "height: 601 x 601 nodes" "$work/cpp.out"
test "$(head -1 "$work/height.csv")" = "x_mm,y_mm,value"
"$work/examples/pmd_example_c" "$target" sim-300-200 slope_x | tee "$work/c.out"
grep -q "slope_x: 601 x 601 nodes" "$work/c.out"
# A wrong target: the examples report, they do not crash (and the
# pkg-config build loads its library). No third measurement: CI's time.
for ex in "$work/examples/pmd_example_c" "$work/pmd_example_c_pc"; do
  if "$ex" "unix:$state/none.sock" sim-300-200 2>"$work/c.err"; then exit 1; fi
  grep -q "cannot connect" "$work/c.err"
done
echo "SDK install, out-of-tree examples and live runs: ok"
