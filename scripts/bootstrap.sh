#!/usr/bin/env bash
# The one list of system dependencies (Debian 12). Idempotent: installs only
# what is missing, so a second run is a quick no-op.
set -euo pipefail

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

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
  libsqlite3-dev libprotobuf-dev protobuf-compiler libasio-dev nlohmann-json3-dev libsystemd-dev
  libcli11-dev libspdlog-dev libzstd-dev libssl-dev
  # the tool's image files (firmware/dataset/codecs.cpp): frames as PNG
  # (through zlib, whose strategy codecs.cpp sets),
  # maps as float32 TIFF
  libpng-dev zlib1g-dev libtiff-dev
  # the openssl CLI: tests/unit/sdk checks pmdd's TLS certificate against it
  # and makes second certificates with it
  openssl
  # the tool's API (protocol/): gRPC 1.51 for C++ (grpc_cpp_plugin) and Python
  # (grpc_python_plugin, the runtime for the Python SDK's stubs); protoc's own
  # --python_out with python3-protobuf 3.21 matches libprotobuf 3.21
  libgrpc++-dev protobuf-compiler-grpc python3-grpcio python3-protobuf
  # the Python SDK (sdk/python): maps as numpy arrays; its tests (tests/python) under pytest
  python3-numpy python3-pytest
  # its wheel, built with no network (sdk/python/CMakeLists.txt), and the test
  # that installs it into a virtual environment
  python3-pip python3-setuptools python3-wheel python3-venv
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  # fuzzing (tests/fuzz, scripts/fuzz.sh): clang with libFuzzer and ASan
  clang-14 libclang-rt-14-dev llvm-14
  # real peers for tests (PLC / remote I/O)
  mbpoll python3 python3-pymodbus python3-serial python3-serial-asyncio
  # target rig (tests/target): Debian's kernel in qemu with real DRM and GPIO
  # drivers; gpio-sim is built out of tree against the headers (below)
  qemu-system-x86 busybox-static cpio kmod gpiod
  # ip(8): the target rig's controller test brings up the guest's loopback
  iproute2
  # the Debian package (cmake/package.cmake, tests/install/check_package.sh):
  # dpkg-shlibdeps finds its dependencies; the test installs it with dpkg
  # into an overlayfs root (unshare, setpriv), where its maintainer scripts
  # call adduser and deb-systemd-helper and systemd-analyze checks the unit
  dpkg-dev file util-linux adduser init-system-helpers systemd
  # scripts/check-fresh.sh: both README commands in a minimal Debian 12 root
  debootstrap
)

# The rig boots the kernel that linux-image-amd64 depends on (downloaded into a
# cache, not installed) and builds gpio-sim against its headers, so the headers
# package is the one of that same ABI, not of the running kernel (uname -r).
kernel_abi() {
  apt-cache depends linux-image-amd64 2>/dev/null |
    sed -n 's/^ *Depends: linux-image-\([0-9][^ ]*\)-amd64$/\1/p' | head -n1
}
abi=$(kernel_abi)
if [ -z "$abi" ]; then
  # No package lists yet (fresh machine): fetch them once and ask again.
  $SUDO apt-get update -qq
  abi=$(kernel_abi)
fi
if [ -n "$abi" ]; then
  PACKAGES+=("linux-headers-$abi-amd64")
else
  # Only the target rig needs them; it says so itself (and fails in CI).
  echo "bootstrap: warning: cannot tell which kernel linux-image-amd64 depends on (apt-cache depends linux-image-amd64); not installing linux-headers for tests/target" >&2
fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi

echo "bootstrap: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
