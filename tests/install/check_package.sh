#!/usr/bin/env bash
# check_package.sh BUILD_DIR WORK_DIR VERSION
# The Debian package (docs/packaging.md), made by CPack from this build
# tree, installed with dpkg -i into a scratch root: a copy-on-write view of
# this machine (overlayfs over /, in a mount namespace of its own), so that
# the package's dependencies are this machine's packages and nothing the
# maintainer scripts do reaches the real system. Checks the files, the
# service user, the enabled (not started) unit, `pmdd --version`, the
# shipped configs, a unit edited to a bad path, the installed pmdd serving
# pmdctl as the service user, and an upgrade over an older package that
# keeps the results and the administrator's config.
set -euo pipefail
build=$1 work=$2 version=$3
fail() { echo "check_package: $*" >&2; exit 1; }
rm -rf "$work"
mkdir -p "$work/pkg" "$work/old"
cpack --config "$build/CPackConfig.cmake" -B "$work/pkg" >"$work/cpack.log" 2>&1 || { cat "$work/cpack.log" >&2; fail "cpack failed"; }
deb="$work/pkg/pmd_${version}_amd64.deb"
test -f "$deb" || fail "no $deb (cpack made: $(ls "$work/pkg"))"
# An older release to upgrade from: the same files under a lower version.
cpack --config "$build/CPackConfig.cmake" -B "$work/old" -D CPACK_PACKAGE_VERSION=0.0.1 \
      -D CPACK_DEBIAN_FILE_NAME=pmd_0.0.1_amd64.deb >"$work/cpack-old.log" 2>&1 || { cat "$work/cpack-old.log" >&2; fail "cpack (old) failed"; }

# The control fields: the name, the version, and dependencies found from the
# binaries' shared libraries.
[ "$(dpkg-deb -f "$deb" Package)" = pmd ] || fail "Package is not pmd"
[ "$(dpkg-deb -f "$deb" Version)" = "$version" ] || fail "Version is not $version"
[ "$(dpkg-deb -f "$deb" Architecture)" = amd64 ] || fail "Architecture is not amd64"
depends=$(dpkg-deb -f "$deb" Depends)
for d in adduser 'libgrpc++' libprotobuf libopencv-core libsqlite3 libsystemd0 libaravis libgpiod libdrm libmodbus; do
  grep -q "$d" <<<"$depends" || fail "Depends lacks $d: $depends"
done
dpkg-deb --ctrl-tarfile "$deb" | tar -xO ./conffiles | grep -qx /etc/pmdd/config.json || fail "config.json is not a conffile"
listing=$(dpkg-deb -c "$deb" | awk '{print $6}')
for f in ./usr/bin/pmdd ./usr/bin/pmdd-hw-check ./usr/bin/pmdctl ./usr/bin/pmd-lab ./usr/lib/systemd/system/pmdd.service \
         ./etc/pmdd/config.json ./usr/share/doc/pmd/examples/real-tool.json ./usr/include/pmd/pmd.h; do
  grep -qx "$f" <<<"$listing" || fail "the package lacks $f"
done
grep -q './usr/lib/libpmd_sdk_c.so' <<<"$listing" || fail "the package lacks the C SDK library"
grep -q '/libpmd_core.a' <<<"$listing" && fail "the science's static libraries are in the package"
revision=$("$build/firmware/pmdd" --version)

# The scratch root.
unshare --mount --propagation unchanged true 2>/dev/null ||
  fail "cannot make a mount namespace (unshare --mount): the scratch root needs root with CAP_SYS_ADMIN, as the suite runs"
mkdir -p "$work/upper" "$work/ovl" "$work/root"
cat >"$work/inside.sh" <<'INSIDE'
#!/bin/sh
# Runs chrooted in the scratch root, as root.
set -eu
fail() { echo "check_package (in the scratch root): $*" >&2; exit 1; }
export DEBIAN_FRONTEND=noninteractive
dpkg -s pmd >/dev/null 2>&1 && fail "pmd is installed on this machine already: the test would not see a first install"
dpkg -i /pkg/old/pmd_0.0.1_amd64.deb >/tmp/dpkg-old.log 2>&1 || { cat /tmp/dpkg-old.log >&2; fail "dpkg -i of the older package failed"; }
getent passwd pmd >/dev/null || fail "no pmd user"
uid=$(id -u pmd); [ "$uid" -lt 1000 ] || fail "pmd is not a system user (uid $uid)"
getent group pmd >/dev/null || fail "no pmd group"
[ -L /etc/systemd/system/multi-user.target.wants/pmdd.service ] || fail "pmdd.service is not enabled"

# What an earlier version left: a result, and the administrator's config.
mkdir -p /var/lib/pmdd/results/m-kept
echo "a stored result" >/var/lib/pmdd/results/m-kept/summary.json
sed -i 's/"retries": 2/"retries": 3/' /etc/pmdd/config.json
dpkg -i --force-confold /pkg/new/pmd_@VERSION@_amd64.deb >/tmp/dpkg-new.log 2>&1 || { cat /tmp/dpkg-new.log >&2; fail "dpkg -i of the package over the older one failed"; }
[ "$(dpkg-query -W -f '${Version}' pmd)" = "@VERSION@" ] || fail "not upgraded"
grep -q "a stored result" /var/lib/pmdd/results/m-kept/summary.json || fail "the upgrade lost a stored result"
[ "$(stat -c %U /var/lib/pmdd/results/m-kept/summary.json)" = pmd ] || fail "the kept results are not the service user's"
grep -q '"retries": 3' /etc/pmdd/config.json || fail "the upgrade replaced the administrator's config"
[ -L /etc/systemd/system/multi-user.target.wants/pmdd.service ] || fail "pmdd.service is not enabled after the upgrade"

[ "$(pmdd --version)" = "@REVISION@" ] || fail "pmdd --version says '$(pmdd --version)', not '@REVISION@'"
pmdctl --version >/dev/null && pmd-lab --version >/dev/null && pmdd-hw-check --version >/dev/null || fail "a tool's --version"
pmdd --check-config /usr/share/doc/pmd/examples/real-tool.json >/dev/null || fail "the real-tool example is not a valid config"
systemd-analyze verify /usr/lib/systemd/system/pmdd.service >/tmp/verify.log 2>&1 || { cat /tmp/verify.log >&2; fail "the unit does not verify"; }
# A unit edited to a bad path: systemd names it.
mkdir -p /tmp/bad && sed 's|/usr/bin/pmdd |/usr/bin/pmdx |' /usr/lib/systemd/system/pmdd.service >/tmp/bad/pmdd.service
if systemd-analyze verify /tmp/bad/pmdd.service >/tmp/verify-bad.log 2>&1; then fail "a unit with a bad ExecStart verifies"; fi
grep -q '/usr/bin/pmdx is not executable' /tmp/verify-bad.log || { cat /tmp/verify-bad.log >&2; fail "no message naming the bad path"; }

# The installed daemon, as the unit runs it (the service user, the shipped
# config), on the Unix socket only (the test suite's other daemons own the
# loopback ports): pmdctl reads its status.
sed -e 's/"tcp": "127.0.0.1:50051"/"tcp": ""/' -e 's/"port": 1502}/"port": 0}/' /etc/pmdd/config.json >/tmp/config.json
# setpriv execs pmdd itself (runuser would stay its parent), so the SIGTERM below is pmdd's own.
setpriv --reuid=pmd --regid=pmd --init-groups pmdd --config /tmp/config.json --state-dir /var/lib/pmdd >/tmp/pmdd.log 2>&1 &
pid=$!
i=0
while [ ! -S /var/lib/pmdd/pmdd.sock ] && [ $i -lt 300 ]; do sleep 0.1; i=$((i + 1)); done
runuser -u pmd -- pmdctl --socket /var/lib/pmdd/pmdd.sock status >/tmp/status.txt 2>&1 || { cat /tmp/pmdd.log /tmp/status.txt >&2; kill $pid; fail "pmdctl status against the installed pmdd"; }
grep -qi "ready" /tmp/status.txt || { cat /tmp/status.txt >&2; kill $pid; fail "the installed pmdd is not ready"; }
kill -TERM $pid
wait $pid || { cat /tmp/pmdd.log >&2; fail "the installed pmdd did not exit 0 on SIGTERM"; }
echo "in the scratch root: installed, upgraded, served"
INSIDE
sed -i -e "s|@VERSION@|$version|g" -e "s|@REVISION@|$revision|g" "$work/inside.sh"
chmod +x "$work/inside.sh"
# The namespace's mounts stay in it: the work directory is bound onto itself
# and made private, so nothing under it propagates to the machine's mounts.
# (Not `--propagation private`: in a chroot, as scripts/check-fresh.sh runs
# the suite, "/" is no mount point and cannot be made private.)
unshare --mount --propagation unchanged /bin/sh -c '
  set -e
  work=$1
  mount --bind "$work" "$work"
  mount --make-private "$work"
  mount -t overlay overlay -o "lowerdir=/,upperdir=$work/upper,workdir=$work/ovl" "$work/root"
  mount --bind /proc "$work/root/proc"
  mount --bind /dev "$work/root/dev"
  mount -t tmpfs tmpfs "$work/root/tmp"
  mount -t tmpfs tmpfs "$work/root/run"
  mkdir -p "$work/root/pkg/new" "$work/root/pkg/old"
  cp "$work"/pkg/*.deb "$work/root/pkg/new/"
  cp "$work"/old/*.deb "$work/root/pkg/old/"
  cp "$work/inside.sh" "$work/root/pkg/"
  chroot "$work/root" /pkg/inside.sh
' sh "$work" || fail "in the scratch root (above)"
rm -rf "$work/upper" "$work/ovl"
echo "check_package: $deb"
