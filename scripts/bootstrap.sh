#!/usr/bin/env bash
# The one list of system dependencies (Debian 12). Idempotent: installs only
# what is missing, so a second run is a quick no-op.
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build pkg-config git
  # metrology core
  libeigen3-dev libopencv-dev libceres-dev libsuitesparse-dev
  # ChArUco detection (OpenCV's aruco module; firmware/dataset/charuco.*)
  libopencv-contrib-dev
  # hardware backends (HAL)
  libaravis-dev aravis-tools libusb-1.0-0-dev libgpiod-dev libmodbus-dev libdrm-dev
  # controller, protocol, storage
  libsqlite3-dev libprotobuf-dev protobuf-compiler libasio-dev nlohmann-json3-dev
  libcli11-dev libspdlog-dev libzstd-dev libssl-dev libtiff-dev
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  # fuzzing (tests/fuzz, scripts/fuzz.sh): clang with libFuzzer and ASan
  clang-14 libclang-rt-14-dev llvm-14
  # real peers for tests (PLC / remote I/O)
  mbpoll python3 python3-pymodbus
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "bootstrap: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
