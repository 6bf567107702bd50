#!/usr/bin/env bash
# The target rig: runs one host command inside a qemu virtual machine that has
# real kernel drivers (bochs-drm for DRM/KMS, gpio-sim for GPIO), with the
# host's root filesystem as the guest's (9p, read-only), so host-built test
# binaries run there unchanged. See tests/target/README.md.
#
#   tests/target/run.sh [options] -- CMD [ARGS...]
#
# Exit code: CMD's own; 77 when the rig cannot run on this machine (1 instead
# when PMD_TARGET_REQUIRED=1); 124 when the timeout killed the VM; 125 when the
# rig itself failed.
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
readonly EXIT_SKIP=77 EXIT_TIMEOUT=124 EXIT_RIG=125
export PATH="$PATH:/usr/sbin:/sbin"

usage() {
  cat <<'EOF'
usage: tests/target/run.sh [options] -- CMD [ARGS...]
  --share DIR       host directory mounted read-write at the same path in the
                    guest (default: a temporary one, removed at exit)
  --timeout SEC     kill the VM after SEC seconds, boot included (default 120)
  --mem MIB         guest memory (default 1024)
  --cpu MODEL       qemu CPU model (default qemu64,+rdrand: TCG's best-trodden
                    model, with RDRAND so getrandom() does not wait for entropy)
  --smp N           guest CPUs (default 1)
  --display WxH     bochs-display resolution (default: qemu's, 1280x800)
  --gpio-lines N    lines of the gpio-sim chip (default 16)
  --env NAME=VALUE  set NAME in CMD's environment (repeatable)
  --cache DIR       kernel/module cache (default $PMD_TARGET_CACHE or
                    ${XDG_CACHE_HOME:-$HOME/.cache}/pmd-target)
  --kernel-args S   more kernel command-line arguments
  --verbose         kernel and rig messages of the guest on stdout too
  --prepare         only download and build what the rig needs, then exit 0
EOF
}

msg() { echo "target-rig: $*" >&2; }
die() { msg "$*"; exit "$EXIT_RIG"; }
# The rig cannot run here: skip (77), or fail (1) where it is required (CI).
cannot_run() {
  if [ "${PMD_TARGET_REQUIRED:-0}" = 1 ]; then
    msg "cannot run: $* (PMD_TARGET_REQUIRED=1: failing instead of skipping)"
    exit 1
  fi
  msg "skipped: $*"
  exit "$EXIT_SKIP"
}
# Seconds since the epoch with a fraction, for the step timings.
now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

cpu=qemu64,+rdrand kargs="" share="" timeout=120 mem=1024 smp=1 display="" gpio_lines=16 verbose=0 prepare_only=0
if [ -n "${PMD_TARGET_CACHE:-}" ]; then cache=$PMD_TARGET_CACHE
elif [ -n "${XDG_CACHE_HOME:-}" ]; then cache=$XDG_CACHE_HOME/pmd-target
elif [ -n "${HOME:-}" ]; then cache=$HOME/.cache/pmd-target
else cache=/var/tmp/pmd-target
fi
envs=()
while [ $# -gt 0 ]; do
  case "$1" in
    --share) share=${2:?--share needs a directory}; shift 2 ;;
    --timeout) timeout=${2:?--timeout needs seconds}; shift 2 ;;
    --mem) mem=${2:?--mem needs MiB}; shift 2 ;;
    --cpu) cpu=${2:?--cpu needs a model}; shift 2 ;;
    --smp) smp=${2:?--smp needs a count}; shift 2 ;;
    --display) display=${2:?--display needs WxH}; shift 2 ;;
    --gpio-lines) gpio_lines=${2:?--gpio-lines needs a count}; shift 2 ;;
    --env) envs+=("${2:?--env needs NAME=VALUE}"); shift 2 ;;
    --cache) cache=${2:?--cache needs a directory}; shift 2 ;;
    --kernel-args) kargs=${2?--kernel-args needs arguments}; shift 2 ;;
    --verbose) verbose=1; shift ;;
    --prepare) prepare_only=1; shift ;;
    -h|--help) usage; exit 0 ;;
    --) shift; break ;;
    -*) usage >&2; die "unknown option $1" ;;
    *) break ;;
  esac
done
[[ "$timeout" =~ ^[1-9][0-9]*$ ]] || die "--timeout $timeout is not a positive whole number of seconds"
[[ "$mem" =~ ^[1-9][0-9]*$ ]] || die "--mem $mem is not a positive number of MiB"
[[ "$smp" =~ ^[1-9][0-9]*$ ]] || die "--smp $smp is not a positive count"
[[ "$gpio_lines" =~ ^[1-9][0-9]*$ ]] || die "--gpio-lines $gpio_lines is not a positive count"
[ -z "$display" ] || [[ "$display" =~ ^[1-9][0-9]*x[1-9][0-9]*$ ]] || die "--display $display is not WxH"
for e in "${envs[@]}"; do
  [[ "$e" =~ ^[A-Za-z_][A-Za-z0-9_]*= ]] || die "--env $e is not NAME=VALUE"
done
if [ "$prepare_only" = 0 ] && [ $# -eq 0 ]; then usage >&2; die "no command given"; fi

# ---------------------------------------------------------------- the machine
for tool in qemu-system-x86_64 busybox cpio gzip xz depmod modprobe apt-get dpkg-deb dpkg-query make flock setpriv; do
  command -v "$tool" >/dev/null || cannot_run "$tool not found (scripts/bootstrap.sh installs the rig's packages)"
done
PYTHON=$(command -v /usr/bin/python3 || command -v python3) || cannot_run "python3 not found (for qemu's monitor)"
BUSYBOX=$(command -v busybox)
if ldd "$BUSYBOX" >/dev/null 2>&1; then
  cannot_run "$BUSYBOX is dynamically linked; the initramfs needs busybox-static"
fi

# The kernel: the one whose headers are installed (scripts/bootstrap.sh
# installs those of the ABI linux-image-amd64 depends on; the host runs another
# kernel, so uname -r says nothing here). With several, the newest.
kver=$(find /usr/src -maxdepth 2 -path '/usr/src/linux-headers-*-amd64/Makefile' 2>/dev/null |
  sed 's|^/usr/src/linux-headers-||; s|/Makefile$||' | sort -V | tail -n1)
[ -n "$kver" ] || cannot_run "no linux-headers-*-amd64 installed (scripts/bootstrap.sh installs the one linux-image-amd64 depends on)"
kpkgver=$(dpkg-query -W -f='${Version}' "linux-headers-$kver" 2>/dev/null) ||
  die "dpkg-query cannot tell the version of linux-headers-$kver"
kseries=$(echo "$kpkgver" | sed -n 's/^\([0-9]*\.[0-9]*\)\..*/\1/p')
[ -n "$kseries" ] || die "cannot tell the kernel series from version $kpkgver of linux-headers-$kver"

kdir="$cache/$kver"
kroot="$kdir/root"
vmlinuz="$kroot/boot/vmlinuz-$kver"
vmlinux="$kdir/vmlinux"
mkdir -p "$kdir" || die "cannot create the cache directory $kdir"

# The modules the guest loads before it runs CMD, in this order (each with
# its dependencies): 9p over virtio for the host's root, overlay for /tmp,
# configfs and gpio-sim for GPIO, bochs for DRM/KMS.
readonly GUEST_MODULES=(virtio_pci 9pnet_virtio 9p overlay configfs gpio-sim bochs)

# apt-get download PKG into DIR; fails with the reason on stderr.
download() {
  local dir=$1 pkg=$2 opts=()
  [ "$(id -u)" -ne 0 ] || opts=(-o APT::Sandbox::User=root)
  (cd "$dir" && apt-get download -q "${opts[@]}" "$pkg") >"$dir/download.log" 2>&1
}

fetch_kernel() {
  [ -f "$kdir/.kernel-ok" ] && [ -f "$vmlinuz" ] && return 0
  local t0 dl="$kdir/download"
  t0=$(now)
  rm -rf "$dl" "$kroot" && mkdir -p "$dl"
  if ! download "$dl" "linux-image-$kver=$kpkgver" && [ "$(id -u)" -eq 0 ]; then
    # Stale package lists name files the archive no longer has: refresh once.
    msg "apt-get download linux-image-$kver=$kpkgver failed; apt-get update and one more try"
    apt-get update -qq >"$dl/update.log" 2>&1 || true
    download "$dl" "linux-image-$kver=$kpkgver" || true
  fi
  ls "$dl"/linux-image-"$kver"_*.deb >/dev/null 2>&1 ||
    cannot_run "apt-get download linux-image-$kver=$kpkgver failed (no network to Debian's archive, or the version is gone from it: then scripts/bootstrap.sh installs the current headers): $(tail -n1 "$dl/download.log")"
  if ! download "$dl" "linux-source-$kseries=$kpkgver"; then
    msg "note: linux-source-$kseries=$kpkgver not downloadable, taking the archive's linux-source-$kseries"
    download "$dl" "linux-source-$kseries" ||
      cannot_run "apt-get download linux-source-$kseries failed (no package registry here?): $(tail -n1 "$dl/download.log")"
  fi
  msg "downloaded linux-image-$kver and linux-source-$kseries in $(since "$t0") s"
  t0=$(now)
  # The image and the source unpack side by side (both are xz: CPU-bound).
  local image_pid
  dpkg-deb -x "$dl"/linux-image-"$kver"_*.deb "$kroot" &
  image_pid=$!
  rm -rf "$kdir/src" && mkdir -p "$kdir/src"
  dpkg-deb --fsys-tarfile "$dl"/linux-source-"$kseries"_*.deb |
    tar -xO "./usr/src/linux-source-$kseries.tar.xz" |
    tar -xJ -C "$kdir/src" --strip-components=1 \
      "linux-source-$kseries/drivers/gpio/gpio-sim.c" \
      "linux-source-$kseries/drivers/gpio/gpiolib.h" \
      "linux-source-$kseries/kernel/irq/irq_sim.c" \
      "linux-source-$kseries/Documentation/admin-guide/gpio/gpio-sim.rst" ||
    die "unpacking gpio-sim.c, gpiolib.h and irq_sim.c from linux-source-$kseries failed"
  wait "$image_pid" || die "dpkg-deb -x of linux-image-$kver failed"
  [ -f "$vmlinuz" ] || die "linux-image-$kver has no boot/vmlinuz-$kver"
  rm -rf "$dl"
  touch "$kdir/.kernel-ok"
  msg "unpacked the kernel and the gpio-sim sources in $(since "$t0") s"
}

# gpio-sim and irq_sim (neither is in Debian's kernel) as one out-of-tree
# module, gpio-sim.ko. irq_to_desc() is not exported, so irq_sim.c calls
# generic_handle_irq() instead.
build_module() {
  local b="$kdir/gpio-sim" key t0
  key="$kpkgver recipe-1"  # bump the recipe when the steps below change
  [ -f "$b/gpio-sim.ko" ] && [ "$(cat "$b/.key" 2>/dev/null)" = "$key" ] && return 0
  t0=$(now)
  rm -rf "$b" && mkdir -p "$b"
  cp "$kdir/src/drivers/gpio/gpio-sim.c" "$b/gpio-sim-main.c"
  cp "$kdir/src/drivers/gpio/gpiolib.h" "$kdir/src/kernel/irq/irq_sim.c" "$b/"
  sed -i 's/handle_simple_irq(irq_to_desc(irqnum))/generic_handle_irq(irqnum)/' "$b/irq_sim.c"
  if grep -q irq_to_desc "$b/irq_sim.c"; then
    die "irq_sim.c of linux-source-$kseries still calls irq_to_desc() after the patch (the source changed)"
  fi
  printf 'obj-m := gpio-sim.o\ngpio-sim-y := gpio-sim-main.o irq_sim.o\n' > "$b/Kbuild"
  if ! make -C "/usr/src/linux-headers-$kver" M="$b" -j2 modules >"$b/build.log" 2>&1; then
    tail -n 20 "$b/build.log" >&2
    die "building gpio-sim.ko against linux-headers-$kver failed (log: $b/build.log)"
  fi
  mkdir -p "$kroot/lib/modules/$kver/extra"
  cp "$b/gpio-sim.ko" "$kroot/lib/modules/$kver/extra/"
  depmod -b "$kroot" "$kver" || die "depmod -b $kroot $kver failed"
  echo "$key" > "$b/.key"
  msg "built gpio-sim.ko in $(since "$t0") s"
}

# The initramfs: static busybox, the modules (uncompressed, in load order) and
# guest-init.sh as /init. Rebuilt when guest-init.sh, the module list or the
# module changes.
build_initramfs() {
  local out="$kdir/initramfs.cpio.gz" key st t0 m
  key="$(cat "$HERE/guest-init.sh" "$kdir/gpio-sim/.key" "$BUSYBOX" | sha256sum | cut -c1-16) ${GUEST_MODULES[*]}"
  [ -f "$out" ] && [ "$(cat "$kdir/.initramfs-key" 2>/dev/null)" = "$key" ] && return 0
  t0=$(now)
  st="$kdir/initramfs.d"
  rm -rf "$st" && mkdir -p "$st"/{bin,dev,proc,sys,newroot,rig,lib/rig-modules}
  cp "$BUSYBOX" "$st/bin/busybox"
  ln -s busybox "$st/bin/sh"
  cp "$HERE/guest-init.sh" "$st/init" && chmod 755 "$st/init"
  : > "$st/lib/rig-modules/order"
  for m in "${GUEST_MODULES[@]}"; do
    modprobe -d "$kroot" -S "$kver" --show-depends "$m" >"$st/deps" 2>&1 ||
      die "modprobe --show-depends $m for $kver failed: $(head -n1 "$st/deps")"
    while read -r verb path _; do
      [ "$verb" = insmod ] || continue
      local base=${path##*/}
      grep -qxF "$base" "$st/lib/rig-modules/order" && continue
      cp "$path" "$st/lib/rig-modules/$base"
      echo "$base" >> "$st/lib/rig-modules/order"
    done <"$st/deps"
  done
  rm -f "$st/deps"
  (cd "$st" && find . -print0 | cpio --null -o -H newc --quiet -R 0:0 | gzip -1) >"$out.tmp" ||
    die "packing the initramfs failed"
  mv "$out.tmp" "$out"
  rm -rf "$st"
  echo "$key" > "$kdir/.initramfs-key"
  msg "packed the initramfs in $(since "$t0") s"
}

# The kernel uncompressed (an ELF with a PVH entry point, which qemu boots
# directly): the bzImage's own xz decompressor takes seconds under TCG.
extract_vmlinux() {
  [ -f "$vmlinux" ] && return 0
  local pos t0
  t0=$(now)
  pos=$(grep -abo $'\xfd7zXZ\x00' "$vmlinuz" | head -n1 | cut -d: -f1)
  [ -n "$pos" ] || die "no xz stream in $vmlinuz (not an xz-compressed bzImage?)"
  # xz stops after the stream (--single-stream), so tail may die of SIGPIPE:
  # judge by the result, an ELF file, not by the pipeline's status.
  tail -c +"$((pos + 1))" "$vmlinuz" | xz -dc --single-stream >"$vmlinux.tmp" 2>/dev/null || true
  [ "$(head -c 4 "$vmlinux.tmp" | od -An -tx1 | tr -d ' ')" = 7f454c46 ] ||
    die "xz could not decompress the kernel in $vmlinuz into an ELF file"
  mv "$vmlinux.tmp" "$vmlinux"
  msg "uncompressed the kernel in $(since "$t0") s"
}

# A kernel the headers no longer name is dead weight (about 440 MB each).
prune_old_kernels() {
  local d
  for d in "$cache"/*-amd64; do
    if [ ! -d "$d" ] || [ "$d" = "$kdir" ]; then continue; fi
    # Only when no run holds it.
    if flock -n "$d/.lock" true 2>/dev/null; then
      msg "removing the cached kernel ${d##*/} (the installed headers are $kver)"
      rm -rf "$d"
    fi
  done
}

prepare() {
  exec 9>"$kdir/.lock"
  flock 9 || die "cannot lock $kdir/.lock"
  fetch_kernel
  extract_vmlinux
  build_module
  build_initramfs
  exec 9>&-
  prune_old_kernels
}
prepare
if [ "$prepare_only" = 1 ]; then msg "ready: $kver in $kdir"; exit 0; fi

# ---------------------------------------------------------------- one run
rundir="" qpid="" tmpshare=""
cleanup() {
  if [ -n "$qpid" ] && kill -0 "$qpid" 2>/dev/null; then
    kill "$qpid" 2>/dev/null || true
    for _ in 1 2 3 4 5 6 7 8 9 10; do kill -0 "$qpid" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$qpid" 2>/dev/null || true
    wait "$qpid" 2>/dev/null || true
  fi
  [ -z "$rundir" ] || rm -rf "$rundir"
  [ -z "$tmpshare" ] || rm -rf "$tmpshare"
}
trap cleanup EXIT
trap 'exit 143' TERM
trap 'exit 130' INT
trap 'exit 129' HUP

rundir=$(mktemp -d "${TMPDIR:-/tmp}/pmd-target-run.XXXXXX") || die "mktemp for the run directory failed"
if [ -z "$share" ]; then
  tmpshare=$(mktemp -d "${TMPDIR:-/tmp}/pmd-target-share.XXXXXX") || die "mktemp for the shared directory failed"
  share=$tmpshare
fi
case "$share" in *"'"*|*$'\n'*) die "--share $share: a path with a quote or a newline is not supported" ;; esac
mkdir -p "$share" || die "cannot create the shared directory $share"
share=$(cd "$share" && pwd -P)
case "$share" in
  /) die "--share / is not allowed (the host's root is already the guest's, read-only)" ;;
esac
rm -f "$share/screendump.request" "$share/screendump.done" "$share/screendump.ppm"

# Single-quoted for sh.
sq() { local s=${1//\'/\'\\\'\'}; printf "'%s'" "$s"; }

mkdir -p "$rundir/cpio/rig"
{
  echo "PMD_RIG_SHARE=$(sq "$share")"
  echo "PMD_RIG_VERBOSE=$verbose"
  echo "PMD_RIG_GPIO_LINES=$gpio_lines"
  echo "PMD_RIG_MSIZE=262144"
} >"$rundir/cpio/rig/params"
{
  echo ". /run/pmd-target/env"
  echo "export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin HOME=/tmp TMPDIR=/tmp TERM=dumb"
  for e in "${envs[@]}"; do echo "export ${e%%=*}=$(sq "${e#*=}")"; done
  echo "cd $(sq "$PWD") 2>/dev/null || cd /"
  printf 'exec'
  for a in "$@"; do printf ' %s' "$(sq "$a")"; done
  echo
} >"$rundir/cpio/rig/cmd.sh"
(cd "$rundir/cpio" && find . -print0 | cpio --null -o -H newc --quiet -R 0:0 | gzip -1) >"$rundir/run.cpio.gz" ||
  die "packing the run's initramfs part failed"
cat "$kdir/initramfs.cpio.gz" "$rundir/run.cpio.gz" >"$rundir/initrd"

# ttyS0 (stdio): CMD's output; ttyS1: the exit code; ttyS2: the kernel's log,
# shown when the rig fails. With --verbose the kernel writes to ttyS0 instead
# (one serial driver is one kernel console: it cannot write to both).
console="console=ttyS2"
[ "$verbose" = 0 ] || console="console=ttyS0"
bochs="bochs-display"
[ -z "$display" ] || bochs="bochs-display,xres=${display%x*},yres=${display#*x}"
monitor="$rundir/monitor.sock"
: >"$rundir/status"
: >"$rundir/kernel.log"
# The kernel's last words, for a run that failed.
kernel_tail() {
  [ -s "$rundir/kernel.log" ] || return 0
  msg "last lines of the guest kernel's log:"
  tail -n 25 "$rundir/kernel.log" | tr -d '\r' | sed 's/^/  | /' >&2
}

# KVM is present on these machines but a boot under it stalls: TCG only.
# cryptomgr.notests: the crypto self-tests take a second of a TCG boot; the
# SP800-108 KDF's own self-test (built in, ignores notests) took 0.1 to 1.7 s.
# setpriv --pdeathsig: qemu dies with this script even when it is SIGKILLed.
t_boot=$(now)
setpriv --pdeathsig KILL -- qemu-system-x86_64 \
  -accel tcg -cpu "$cpu" -smp "$smp" -m "$mem" \
  -nodefaults -no-user-config -no-reboot -display none \
  -kernel "$vmlinux" -initrd "$rundir/initrd" \
  -append "$console loglevel=7 panic=-1 rdinit=/init cryptomgr.notests initcall_blacklist=crypto_kdf108_init $kargs" \
  -chardev stdio,id=stdio,signal=off -serial chardev:stdio \
  -chardev file,id=status,path="$rundir/status" -serial chardev:status \
  -chardev file,id=klog,path="$rundir/kernel.log" -serial chardev:klog \
  -monitor unix:"$monitor",server=on,wait=off \
  -fsdev local,id=hostroot,path=/,security_model=none,readonly=on,multidevs=remap \
  -device virtio-9p-pci,fsdev=hostroot,mount_tag=hostroot \
  -fsdev local,id=share,path="$share",security_model=none,multidevs=remap \
  -device virtio-9p-pci,fsdev=share,mount_tag=pmdshare \
  -device "$bochs" </dev/null &
qpid=$!

# Screendump handshake: whenever $share/screendump.request exists and
# $share/screendump.done does not, write $share/screendump.ppm from qemu's
# monitor, then create screendump.done (empty on success, the error otherwise).
# qemu writes into the run directory (an HMP argument cannot hold spaces, a
# share path may), and the picture is renamed into the share whole.
screendump() {
  local out="$share/screendump.ppm" dump="$rundir/screendump.ppm" err
  rm -f "$out" "$dump"
  if err=$("$PYTHON" "$HERE/monitor.py" "$monitor" "screendump $dump" 2>&1) && [ -s "$dump" ] &&
    err=$(cp "$dump" "$out.tmp" 2>&1 && mv "$out.tmp" "$out" 2>&1); then
    : >"$share/screendump.done.tmp"
  else
    [ -n "$err" ] || err="qemu wrote no $dump"
    msg "screendump failed: $err"
    echo "screendump failed: $err" >"$share/screendump.done.tmp"
  fi
  mv "$share/screendump.done.tmp" "$share/screendump.done"
}

deadline=$((SECONDS + timeout))
while kill -0 "$qpid" 2>/dev/null; do
  if [ -e "$share/screendump.request" ] && [ ! -e "$share/screendump.done" ]; then
    screendump
  fi
  if [ "$SECONDS" -ge "$deadline" ]; then
    msg "timeout: the VM ran for ${timeout} s (--timeout); killing qemu"
    kernel_tail
    cleanup
    trap - EXIT
    exit "$EXIT_TIMEOUT"
  fi
  sleep 0.05
done
qrc=0
wait "$qpid" || qrc=$?
qpid=""
[ "$verbose" = 0 ] || msg "the VM ran for $(since "$t_boot") s"
status=$(tr -dc '0-9' <"$rundir/status")
if [ -z "$status" ]; then
  kernel_tail
  die "the guest stopped without reporting CMD's exit code (qemu exited with $qrc; rerun with --verbose for the kernel's messages)"
fi
exit "$status"
