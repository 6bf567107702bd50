#!/bin/sh
# /init of the target rig's initramfs (busybox sh, PID 1 in the guest).
# Loads the modules that run.sh put in /lib/rig-modules, mounts the host's root
# (9p, read-only) at /newroot, sets up /dev /proc /sys /tmp /run, configfs and
# one gpio-sim chip, mounts the shared directory (9p, read-write) at its host
# path, runs the command (/rig/cmd.sh, written by run.sh) chrooted in the
# host's root, reports its exit code on the second serial port and powers off.
/bin/busybox --install -s /bin
export PATH=/bin

mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
# The initramfs has no /dev/console node; stdio is ttyS0 (run.sh: qemu stdio).
exec </dev/ttyS0 >/dev/ttyS0 2>&1

# shellcheck source=/dev/null
. /rig/params   # PMD_RIG_SHARE, PMD_RIG_VERBOSE, PMD_RIG_GPIO_LINES, PMD_RIG_MSIZE

say() { [ "$PMD_RIG_VERBOSE" = 1 ] && echo "target-guest: $*"; return 0; }
report() { echo "$1" > /dev/ttyS1; sync; poweroff -f; sleep 10; }
# A rig failure: one line naming what failed, then exit code 125.
fail() { echo "target-guest: $*" >&2; report 125; }

# Unix line endings on the console (no \r added to CMD's output).
stty -F /dev/ttyS0 -onlcr 2>/dev/null

while read -r m; do
  insmod "/lib/rig-modules/$m" || fail "insmod $m failed"
done < /lib/rig-modules/order
say "modules loaded"

R=/newroot
mkdir -p "$R"
# cache=loose: the host's root is read-only and does not change under a test,
# and the page and dentry caches halve the cost of every exec under TCG. The
# shared directory (below) stays uncached: both sides write there.
mount -t 9p -o "trans=virtio,version=9p2000.L,ro,cache=loose,msize=$PMD_RIG_MSIZE" hostroot "$R" ||
  fail "mounting the host's root (9p tag hostroot) failed"
mount -t devtmpfs devtmpfs "$R/dev" || fail "mounting devtmpfs on /dev failed"
mkdir -p "$R/dev/pts" "$R/dev/shm"
mount -t devpts devpts "$R/dev/pts" || fail "mounting devpts failed"
mount -t tmpfs -o mode=1777 tmpfs "$R/dev/shm" || fail "mounting tmpfs on /dev/shm failed"
ln -sf /proc/self/fd "$R/dev/fd"
ln -sf /proc/self/fd/0 "$R/dev/stdin"
ln -sf /proc/self/fd/1 "$R/dev/stdout"
ln -sf /proc/self/fd/2 "$R/dev/stderr"
mount -t proc proc "$R/proc" || fail "mounting proc failed"
mount -t sysfs sysfs "$R/sys" || fail "mounting sysfs failed"
# /tmp: the host's /tmp (read-only lower layer, so host paths under /tmp still
# work) with a tmpfs on top that takes every write; the host's stays untouched.
mkdir -p /rigtmp
mount -t tmpfs -o mode=755 tmpfs /rigtmp || fail "mounting the tmpfs for /tmp failed"
mkdir -p /rigtmp/upper /rigtmp/work
chmod 1777 /rigtmp/upper
mount -t overlay overlay -o "lowerdir=$R/tmp,upperdir=/rigtmp/upper,workdir=/rigtmp/work" "$R/tmp" ||
  fail "mounting /tmp (overlay of the host's /tmp and a tmpfs) failed"
mount -t tmpfs -o mode=755 tmpfs "$R/run" || fail "mounting tmpfs on /run failed"
mount -t configfs configfs "$R/sys/kernel/config" || fail "mounting configfs failed"
# tracefs: the gpio_value tracepoint counts what a program drives on a line.
mount -t tracefs tracefs "$R/sys/kernel/tracing" || fail "mounting tracefs failed"
mount -t debugfs debugfs "$R/sys/kernel/debug" || fail "mounting debugfs failed"
mkdir -p "$R/run/pmd-target"

# Keep the display for the program under test: no text console on it.
for vt in "$R"/sys/class/vtconsole/vtcon*; do
  [ -e "$vt/name" ] || continue
  case "$(cat "$vt/name")" in *"frame buffer"*) echo 0 > "$vt/bind" ;; esac
done

# One gpio-sim chip: label pmd-sim, lines named pmd0..pmd<N-1>.
G="$R/sys/kernel/config/gpio-sim/pmd"
mkdir "$G" || fail "gpio-sim: mkdir $G failed (is the gpio-sim module loaded?)"
mkdir "$G/gpio-bank0" || fail "gpio-sim: mkdir gpio-bank0 failed"
echo pmd-sim > "$G/gpio-bank0/label"
echo "$PMD_RIG_GPIO_LINES" > "$G/gpio-bank0/num_lines"
i=0
while [ "$i" -lt "$PMD_RIG_GPIO_LINES" ]; do
  mkdir "$G/gpio-bank0/line$i" || fail "gpio-sim: mkdir line$i failed"
  echo "pmd$i" > "$G/gpio-bank0/line$i/name" || fail "gpio-sim: naming line $i failed"
  i=$((i + 1))
done
echo 1 > "$G/live" || fail "gpio-sim: writing 1 to $G/live failed"
chip=$(cat "$G/gpio-bank0/chip_name")
dev=$(cat "$G/dev_name")
[ -d "$R/sys/devices/platform/$dev/$chip" ] ||
  fail "gpio-sim: /sys/devices/platform/$dev/$chip does not exist"
base=""
for c in "$R"/sys/class/gpio/gpiochip*; do
  [ "$(cat "$c/label" 2>/dev/null)" = pmd-sim ] && base=$(cat "$c/base")
done
[ -n "$base" ] || fail "gpio-sim: no /sys/class/gpio/gpiochip* labelled pmd-sim"
i=0
while [ ! -e "$R/dev/$chip" ] && [ "$i" -lt 50 ]; do sleep 0.1; i=$((i + 1)); done
[ -e "$R/dev/$chip" ] || fail "gpio-sim: /dev/$chip did not appear"
say "gpio-sim chip /dev/$chip ($dev)"

cat > "$R/run/pmd-target/env" <<EOF
export PMD_TARGET=1
export PMD_TARGET_SHARE='$PMD_RIG_SHARE'
export PMD_GPIOSIM_CHIP='/dev/$chip'
export PMD_GPIOSIM_NAME='$chip'
export PMD_GPIOSIM_LABEL='pmd-sim'
export PMD_GPIOSIM_LINES='$PMD_RIG_GPIO_LINES'
export PMD_GPIOSIM_BASE='$base'
export PMD_GPIOSIM_SYSFS='/sys/devices/platform/$dev/$chip'
export PMD_GPIOSIM_CONFIGFS='/sys/kernel/config/gpio-sim/pmd'
EOF
cp /rig/cmd.sh "$R/run/pmd-target/cmd.sh"

# The shared directory, read-write, at the same path as on the host (it may lie
# under the guest's /tmp, which is a fresh tmpfs, so create it there if needed).
[ -d "$R$PMD_RIG_SHARE" ] || mkdir -p "$R$PMD_RIG_SHARE" ||
  fail "cannot create the mount point $PMD_RIG_SHARE for the shared directory"
mount -t 9p -o "trans=virtio,version=9p2000.L,msize=$PMD_RIG_MSIZE" pmdshare "$R$PMD_RIG_SHARE" ||
  fail "mounting the shared directory $PMD_RIG_SHARE (9p tag pmdshare) failed"

if [ -e "$R/dev/dri/card0" ]; then say "drm /dev/dri/card0"; fi
say "running the command"
# CMD's stdout and stderr are a pipe, as under CTest on the host (no colours,
# the same buffering), not the serial terminal; its status is CMD's.
# shellcheck disable=SC3040 # busybox ash has pipefail
set -o pipefail
chroot "$R" /bin/sh /run/pmd-target/cmd.sh </dev/null 2>&1 | cat
rc=$?
# shellcheck disable=SC3040
set +o pipefail
say "command exited with $rc"
sync
umount "$R$PMD_RIG_SHARE" 2>/dev/null
report "$rc"
