#!/bin/sh
# target_rig_smoke: runs in the guest (tests/target/run.sh -- sh smoke.sh) and
# checks what the rig promises: bochs-drm at /dev/dri/card0, the gpio-sim chip
# with its named lines, pulls set through sysfs read back through the chip and
# the reverse, edge events, and a screendump round trip of a pattern drawn
# into /dev/fb0.
set -u
here=$(cd "$(dirname "$0")" && pwd)
failures=0 passed=0
ok() { echo "ok - $*"; passed=$((passed + 1)); }
bad() { echo "FAIL - $*"; failures=$((failures + 1)); }

[ "${PMD_TARGET:-}" = 1 ] || { echo "smoke.sh: not in the target rig (PMD_TARGET is not 1)" >&2; exit 2; }

# DRM/KMS
if [ -c /dev/dri/card0 ]; then ok "/dev/dri/card0 exists"; else bad "/dev/dri/card0 is missing"; fi
drv=$(basename "$(readlink /sys/class/drm/card0/device/driver 2>/dev/null)" 2>/dev/null)
if [ "$drv" = bochs-drm ]; then ok "card0 driver is bochs-drm"; else bad "card0 driver is '$drv', not bochs-drm"; fi

# GPIO
chip=${PMD_GPIOSIM_NAME:-}
sysfs=${PMD_GPIOSIM_SYSFS:-}
if [ -c "${PMD_GPIOSIM_CHIP:-/nonexistent}" ]; then ok "$PMD_GPIOSIM_CHIP exists"; else bad "PMD_GPIOSIM_CHIP '${PMD_GPIOSIM_CHIP:-}' is not a character device"; fi
head=$(gpioinfo "$chip" 2>&1 | head -n1)
case "$head" in
  "$chip - 16 lines:") ok "gpioinfo: $head" ;;
  *) bad "gpioinfo $chip says '$head', expected 16 lines" ;;
esac
found=$(gpiofind pmd5 2>&1)
if [ "$found" = "$chip 5" ]; then ok "line pmd5 is $chip offset 5"; else bad "gpiofind pmd5 says '$found', expected '$chip 5'"; fi
label=$(gpiodetect | sed -n "s/^$chip \[\([^]]*\)\].*/\1/p")
if [ "$label" = "${PMD_GPIOSIM_LABEL:-}" ]; then ok "chip label is $label"; else bad "chip label '$label' is not PMD_GPIOSIM_LABEL '${PMD_GPIOSIM_LABEL:-}'"; fi

for pull in pull-up:1 pull-down:0 pull-up:1; do
  echo "${pull%:*}" >"$sysfs/sim_gpio5/pull"
  v=$(gpioget "$chip" 5 2>&1)
  if [ "$v" = "${pull#*:}" ]; then ok "${pull%:*} on sim_gpio5 reads $v through $chip"; else bad "${pull%:*} on sim_gpio5 reads '$v' through $chip, expected ${pull#*:}"; fi
done

for level in 1 0; do
  gpioset --mode=signal "$chip" "7=$level" &
  pid=$!
  v=""
  for _ in 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20; do
    v=$(cat "$sysfs/sim_gpio7/value")
    [ "$v" = "$level" ] && break
    sleep 0.1
  done
  kill "$pid"; wait "$pid" 2>/dev/null
  if [ "$v" = "$level" ]; then ok "gpioset 7=$level reads $v in sim_gpio7/value"; else bad "gpioset 7=$level reads '$v' in sim_gpio7/value"; fi
done

# Output pulses counted by the kernel's gpio_value tracepoint (gpio-sim has
# no events for outputs): three pulses on line 4 are six "set" records.
T=/sys/kernel/tracing
gpio=$((PMD_GPIOSIM_BASE + 4))
echo "gpio == $gpio" >"$T/events/gpio/gpio_value/filter"
echo 1 >"$T/events/gpio/gpio_value/enable"
echo >"$T/trace"
for v in 1 0 1 0 1 0; do gpioset "$chip" "4=$v"; done
echo 0 >"$T/events/gpio/gpio_value/enable"
sets=$(grep -c "gpio_value: $gpio set" "$T/trace")
rises=$(grep -c "gpio_value: $gpio set 1" "$T/trace")
if [ "$sets" = 6 ] && [ "$rises" = 3 ]; then ok "gpio_value trace: 3 pulses on line 4 (gpio $gpio)"; else bad "gpio_value trace: $sets sets, $rises of them to 1, on gpio $gpio; expected 6 and 3"; fi

# Edge events (gpio-sim's interrupts come from the rebuilt irq_sim): two pull
# changes on line 3 give a rising and a falling edge through the chip.
echo pull-down >"$sysfs/sim_gpio3/pull"
timeout 20 gpiomon --num-events=2 "$chip" 3 >/tmp/edges 2>&1 &
pid=$!
sleep 0.5
echo pull-up >"$sysfs/sim_gpio3/pull"
sleep 0.2
echo pull-down >"$sysfs/sim_gpio3/pull"
wait "$pid"
edges=$(sed -n 's/^event: *\([A-Z]*\) EDGE offset: 3 .*/\1/p' /tmp/edges | tr '\n' ' ')
if [ "$edges" = "RISING FALLING " ]; then ok "edge events on line 3: $edges"; else bad "edge events on line 3: '$edges' ($(tr '\n' ' ' </tmp/edges)), expected RISING FALLING"; fi

# Screendump round trip: fill /dev/fb0 with grey 0x40 (XRGB8888: every byte
# 0x40), ask the host for qemu's screendump and check that every pixel of it
# is (0x40, 0x40, 0x40).
fbsys=/sys/class/graphics/fb0
size=$(cat "$fbsys/virtual_size" 2>/dev/null)
bpp=$(cat "$fbsys/bits_per_pixel" 2>/dev/null)
stride=$(cat "$fbsys/stride" 2>/dev/null)
w=${size%,*} h=${size#*,}
if [ -c /dev/fb0 ] && [ "$bpp" = 32 ]; then
  ok "/dev/fb0 is ${w}x${h}, 32 bpp, stride $stride"
  # One write() for the whole frame: 6.1's fbdev emulation drops the tail of
  # a row split across two writes from its damage area (seen with tr > fb0).
  head -c $((stride * h)) /dev/zero | tr '\000' '\100' |
    dd of=/dev/fb0 bs=$((stride * h)) iflag=fullblock count=1 status=none
  ppm=/tmp/screen.ppm
  header="P6
$w $h
255"
  hlen=$(( ${#header} + 1 ))
  want=$((hlen + w * h * 3))
  result="no screendump"
  for attempt in 1 2 3 4 5; do
    if ! "$here/screendump.sh" "$ppm"; then result="screendump.sh failed"; break; fi
    got=$(head -c "$hlen" "$ppm")
    bytes=$(wc -c <"$ppm")
    if [ "$got" != "$header" ] || [ "$bytes" -ne "$want" ]; then
      result="PPM header '$(echo "$got" | tr '\n' ' ')' and $bytes bytes, expected '$(echo "$header" | tr '\n' ' ')' and $want"
      break
    fi
    other=$(tail -c +$((hlen + 1)) "$ppm" | tr -d '\100' | wc -c)
    if [ "$other" -eq 0 ]; then result=""; break; fi
    result="$other of $((w * h * 3)) bytes of the screendump are not 0x40 after $attempt tries"
    sleep 0.2   # fbdev emulation flushes its damage to the display from a worker
  done
  if [ -z "$result" ]; then ok "screendump ${w}x${h} P6 equals the grey drawn into /dev/fb0"; else bad "screendump: $result"; fi
else
  bad "/dev/fb0 missing or not 32 bpp (bits_per_pixel '$bpp')"
fi

echo "$passed passed, $failures failed"
[ "$failures" -eq 0 ]
