#!/usr/bin/env bash
# check_configs.sh PMDD SOURCE_DIR WORK_DIR: the configs the package ships
# pass `pmdd --check-config`; bad ones fail with exit 2 and one line naming
# the field (docs/config.md, docs/packaging.md).
set -euo pipefail
pmdd=$1 src=$2 work=$3
fail() { echo "check_configs: $*" >&2; exit 1; }
rm -rf "$work" && mkdir -p "$work"
for f in "$src/firmware/config/config.json" "$src/firmware/config/real-tool.json"; do
  "$pmdd" --check-config "$f" >/dev/null || fail "$f is not a valid config"
done
expect_refused() {  # expect_refused NAME TEXT MESSAGE
  printf '%s\n' "$2" >"$work/$1.json"
  set +e
  "$pmdd" --check-config "$work/$1.json" >"$work/$1.out" 2>"$work/$1.err"
  local rc=$?
  set -e
  [ $rc -eq 2 ] || fail "$1: exit $rc, not 2"
  [ "$(wc -l <"$work/$1.err")" -eq 1 ] || fail "$1: not one line: $(cat "$work/$1.err")"
  grep -qF "$3" "$work/$1.err" || fail "$1: '$(cat "$work/$1.err")' does not say '$3'"
}
expect_refused backend '{"hardware": {"camera": {"backend": "basler"}}}' \
  'hardware.camera.backend: unknown backend "basler" (known: aravis, sim)'
expect_refused typo '{"capture": {"retires": 2}}' 'capture.retires'
expect_refused syntax '{"capture": {"retries": 2}' "$work/syntax.json"
"$pmdd" --check-config "$work/absent.json" 2>"$work/absent.err" && fail "a missing config file passes"
grep -qF "absent.json" "$work/absent.err" || fail "a missing config file: $(cat "$work/absent.err")"
echo "check_configs: ok"
