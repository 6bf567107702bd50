#!/usr/bin/env bash
# Both README commands on a fresh, minimal Debian 12: a debootstrap minbase
# root (nothing installed by hand), a clone of this repository's HEAD in
# it, then ./scripts/demo.sh and ./scripts/test.sh run there as root, each
# installing what it needs through scripts/bootstrap.sh (docs/packaging.md
# "Fresh machines"). Too slow for every CI run (a whole bootstrap, build and
# suite: most of an hour on 2 cores); run it before an issue that touches
# dependencies is resolved, and write its result in the note.
#   sudo ./scripts/check-fresh.sh [ROOT_DIR] [MIRROR]
# Needs root (debootstrap, chroot, mounts) and the Debian mirror.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)
root=${1:-/var/tmp/pmd-fresh}
mirror=${2:-http://deb.debian.org/debian}
[ "$(id -u)" -eq 0 ] || { echo "check-fresh: run as root (debootstrap, chroot)" >&2; exit 2; }
command -v debootstrap >/dev/null || { echo "check-fresh: debootstrap is missing: ./scripts/bootstrap.sh installs it" >&2; exit 2; }
log=$root.log
mounted=()
cleanup() {
  for ((i = ${#mounted[@]} - 1; i >= 0; i--)); do umount -l "${mounted[$i]}" 2>/dev/null || true; done
}
trap cleanup EXIT
if [ ! -x "$root/usr/bin/apt-get" ]; then
  rm -rf "$root"
  echo "check-fresh: debootstrap --variant=minbase bookworm $root ($mirror)"
  debootstrap --variant=minbase bookworm "$root" "$mirror" >"$log" 2>&1 || { tail -20 "$log" >&2; exit 1; }
fi
# The root a mount point of its own, as / is on a machine: the tests that
# make a mount namespace (unshare -m: pmdd_faults, pmdd_journal) change
# its propagation, which the kernel refuses for a directory that is not one
# ("cannot change root filesystem propagation: Invalid argument").
mount --bind "$root" "$root"
mounted+=("$root")
for m in proc sys dev dev/pts; do
  mount --bind "/$m" "$root/$m"
  mounted+=("$root/$m")
done
cp /etc/resolv.conf "$root/etc/resolv.conf"
# The repository as a clone would give it: committed files only, no build tree.
rm -rf "$root/src/pmd"
mkdir -p "$root/src"
git clone --quiet --no-hardlinks "$repo" "$root/src/pmd"
# git itself is in the bootstrap list, but a minbase root has no git to run
# the scripts' own `git describe`: bootstrap.sh installs it first thing.
start=$(date +%s)
chroot "$root" /usr/bin/env -i HOME=/root PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8 \
  DEBIAN_FRONTEND=noninteractive /bin/bash -c 'cd /src/pmd && ./scripts/demo.sh && ./scripts/test.sh' 2>&1 | tee -a "$log"
rc=${PIPESTATUS[0]}
echo "check-fresh: exit $rc after $(( $(date +%s) - start )) s (log: $log)"
exit "$rc"
