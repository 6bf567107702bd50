#!/bin/sh
# Guest side of the rig's screendump handshake (tests/target/README.md):
#   tests/target/screendump.sh [OUT.ppm] [TIMEOUT_SEC]
# asks the host for a screendump of the display as qemu sees it, waits for it
# and copies $PMD_TARGET_SHARE/screendump.ppm to OUT.ppm (if given).
# Exit 0 on success; 1 with the reason on stderr otherwise.
set -eu
share=${PMD_TARGET_SHARE:?screendump.sh runs in the target rig (PMD_TARGET_SHARE is not set)}
out=${1:-}
timeout=${2:-30}

rm -f "$share/screendump.done"
: >"$share/screendump.request"
i=0
while [ ! -e "$share/screendump.done" ]; do
  if [ "$i" -ge $((timeout * 20)) ]; then
    rm -f "$share/screendump.request"
    echo "screendump.sh: no $share/screendump.done after $timeout s (is the host side of run.sh alive?)" >&2
    exit 1
  fi
  sleep 0.05
  i=$((i + 1))
done
err=$(cat "$share/screendump.done")
rm -f "$share/screendump.request"
rm -f "$share/screendump.done"
if [ -n "$err" ]; then
  echo "screendump.sh: $err" >&2
  exit 1
fi
if [ -n "$out" ]; then cp "$share/screendump.ppm" "$out"; fi
