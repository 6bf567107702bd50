#!/usr/bin/python3
"""The pmdd binary on the target rig's real drivers (tests/target/README.md),
driven from outside as a tool is: pmdctl through its API, a pymodbus PLC
through Modbus TCP.

pmdd's config names the drm display (bochs-drm), the gpiod trigger and
stage lines (gpio-sim), and a simulated camera that looks at the real
panel: at each rising edge the kernel sets on the trigger line (its Line0,
seen through the gpio_value tracepoint) it reads back the buffer the
display controller scans out and renders, through the simulator's optics,
what a camera would see of that pattern on the wafer (docs/hardware.md
"A simulated camera on a real panel"). So this is a whole measurement:

- a pre from pmdctl and a post from the PLC of sim-300-200 give the film's
  200 MPa, each capture with exactly one pulse on the line per pattern (the
  kernel's own trace counts them) and no retry or resync;
- a door opened mid-run aborts the capture (104) with the screen dark in
  qemu's own screendump, the trigger line low and the vacuum off; the tool
  is in error until reset from pmdctl, and then measures again;
- pmdd ends on SIGTERM with 0.

    check_pmdd_rig.py PMDD PMDCTL PLC_CLIENT SCENE IP     (as root, in the rig)
"""
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "common"))
from daemon_checks import Checks, launch_pmdd, stop_pmdd  # noqa: E402

PMDD, PMDCTL, PLC_CLIENT, SCENE, IP = sys.argv[1:6]
CHECKS = Checks()
check = CHECKS.check

TRIGGER, VACUUM, WAFER, DOOR = 0, 2, 4, 5  # gpio-sim lines pmd0 ...
BASE = int(os.environ["PMD_GPIOSIM_BASE"])
SYSFS = os.environ["PMD_GPIOSIM_SYSFS"]
TRACING = "/sys/kernel/tracing"
PLC_PORT = 1502
PANEL = (1280, 800)  # the rig's bochs-display mode (tests/target/README.md)


def write(path, text):
    with open(path, "w") as f:
        f.write(text)


def pull(line, up):
    write("%s/sim_gpio%d/pull" % (SYSFS, line), "pull-up" if up else "pull-down")


def value(line):
    with open("%s/sim_gpio%d/value" % (SYSFS, line)) as f:
        return int(f.read())


def rig_scene(out):
    """The simulator's default rig with a panel of the rig display's mode
    (the same panel, its pixels 3 times as large: 941 mm wide) and a camera
    of a third of its resolution (640 x 400: the guest runs on one emulated
    core)."""
    with open(SCENE) as f:
        s = json.load(f)
    cam = s["camera"]
    k = 3
    K = cam["K"]
    cam["width"], cam["height"] = cam["width"] // k, cam["height"] // k
    cam["K"] = [K[0] / k, 0.0, 0.5 * (cam["width"] - 1), 0.0, K[4] / k, 0.5 * (cam["height"] - 1), 0.0, 0.0, 1.0]
    sc = s["screen"]
    R, t = sc["R_sc"], sc["t_sc_mm"]
    pu, pv = sc["pitch_mm"]

    def at(u, v):  # a panel point (pixel units) in camera coordinates
        return [t[i] + R[3 * i] * u * pu + R[3 * i + 1] * v * pv for i in range(3)]

    centre = at(0.5 * (sc["width_px"] - 1), 0.5 * (sc["height_px"] - 1))
    pu, pv = pu * sc["width_px"] / PANEL[0], pu * sc["width_px"] / PANEL[0]
    sc["width_px"], sc["height_px"] = PANEL
    sc["pitch_mm"] = [pu, pv]
    half = [0.5 * (PANEL[0] - 1) * pu, 0.5 * (PANEL[1] - 1) * pv]
    sc["t_sc_mm"] = [centre[i] - R[3 * i] * half[0] - R[3 * i + 1] * half[1] for i in range(3)]
    s.pop("sequence", None)  # the panel's default sequence
    with open(out, "w") as f:
        json.dump(s, f)


class Rig:
    def __init__(self):
        self.work = tempfile.mkdtemp(prefix="pmdd-rig-", dir="/tmp")
        self.state = os.path.join(self.work, "state")
        self.sock = os.path.join(self.work, "pmdd.sock")
        scene = os.path.join(self.work, "scene.json")
        rig_scene(scene)
        chip = os.environ["PMD_GPIOSIM_CHIP"]
        config = {
            "hardware": {
                "display": {"backend": "drm", "device": "/dev/dri/card0"},
                "camera": {"backend": "sim", "panel": "display", "line0_gpio": BASE + TRIGGER, "pixel_format": "Mono12",
                           "trigger": {"source": "Line0"}},
                "trigger": {"backend": "gpiod", "chip": chip, "line": "pmd%d" % TRIGGER, "width_us": 100},
                "stage": {"backend": "gpiod", "chip": chip,
                          "outputs": {"vacuum": {"line": "pmd%d" % VACUUM}},
                          "inputs": {"wafer_present": {"line": "pmd%d" % WAFER},
                                     "door_closed": {"line": "pmd%d" % DOOR, "active_low": True}}},
                "sim": {"scene": scene, "threads": 1},
            },
            "capture": {"retries": 2, "frame_timeout_ms": 20000},
            "processing": {"overlap": False, "threads": 1},
            "plc": {"address": "127.0.0.1", "port": PLC_PORT, "recipes": {"1": "rig-300"}},
            "api": {"tcp": "", "unix_socket": self.sock},
        }
        self.proc, self.log = launch_pmdd(PMDD, self.work, config)
        deadline = time.time() + 120
        while self.ctl("status").returncode != 0:
            if self.proc.poll() is not None or time.time() > deadline:
                raise RuntimeError("pmdd did not come up: " + self.log_text())
            time.sleep(0.5)

    def log_text(self):
        with open(self.log.name) as f:
            return f.read()[-3000:]

    def ctl(self, *args, timeout=600):
        return subprocess.run([PMDCTL, "--socket", self.sock, "--token-file", os.path.join(self.state, "tokens"), *args],
                              capture_output=True, text=True, timeout=timeout)

    def ctl_json(self, *args):
        p = self.ctl("--json", *args)
        try:
            return json.loads(p.stdout)
        except ValueError:
            raise RuntimeError("pmdctl %s: %d %s %s; log: %s" % (" ".join(args), p.returncode, p.stdout[-500:], p.stderr[-500:], self.log_text()))

    def summary(self, mid):
        with open(os.path.join(self.state, "results", str(mid), "summary.json")) as f:
            return json.load(f)

    def stop(self):
        rc = stop_pmdd(self.proc)
        check(rc == 0, "pmdd ended on SIGTERM with 0 (%s)" % rc)
        self.log.close()


class PulseCount:
    """Rising sets of the trigger line in the kernel's own trace buffer
    (pmdd's tap reads an instance of its own, so this one is left whole)."""

    def __init__(self):
        write(TRACING + "/events/gpio/gpio_value/filter", "gpio == %d" % (BASE + TRIGGER))
        write(TRACING + "/buffer_size_kb", "1024")
        write(TRACING + "/events/gpio/gpio_value/enable", "1")

    def clear(self):
        write(TRACING + "/trace", "")

    def rising(self):
        with open(TRACING + "/trace") as f:
            return sum(1 for line in f if "gpio_value: %d set 1" % (BASE + TRIGGER) in line)


def screen_dark():
    """qemu's own screendump (the rig's handshake): every pixel black."""
    share = os.environ["PMD_TARGET_SHARE"]
    req, done, ppm = (os.path.join(share, n) for n in ("screendump.request", "screendump.done", "screendump.ppm"))
    if os.path.exists(done):
        os.remove(done)
    write(req, "")
    deadline = time.time() + 30
    while not os.path.exists(done):
        if time.time() > deadline:
            return False
        time.sleep(0.05)
    with open(done) as f:
        error = f.read().strip()
    pixels = b""
    if not error:
        with open(ppm, "rb") as f:
            data = f.read()
        header_end = 0
        for _ in range(3):  # "P6", "W H", "255", each ending in one whitespace
            header_end = data.index(b"\n", header_end) + 1
        pixels = data[header_end:]
    os.remove(req)
    os.remove(done)
    return not error and len(pixels) > 0 and not any(pixels)


# The rig's recipe: its own periods for the 1280 x 800 panel (the coarsest
# covers it), 8 steps: (3 + 3) x 8 = 48 patterns. (With 4 steps the mean
# stayed at 199.76 MPa but the centre values fell to 192.6 and 171.4 MPa,
# in the rig and with the sim display alike.)
FRINGES = {"periods_u_px": [1360, 209, 32], "periods_v_px": [850, 165, 32], "steps": 8}
PATTERNS = (len(FRINGES["periods_u_px"]) + len(FRINGES["periods_v_px"])) * FRINGES["steps"]


def main():
    subprocess.run([IP, "link", "set", "lo", "up"], check=True)
    pull(WAFER, True)
    pull(DOOR, False)  # door_closed is active low: pulled down = closed
    pulses = PulseCount()
    rig = Rig()
    try:
        recipe = os.path.join(rig.work, "rig.json")
        with open(recipe, "w") as f:
            json.dump({"name": "rig-300", "wafer": {"diameter_mm": 300, "edge_exclusion_mm": 3}, "grid_mm": 1.5,
                       "analysis": {"resolution_mm": 9}, "fringes": FRINGES,
                       "substrate": {"material": "si100", "thickness_um": 775}, "film": {"thickness_nm": 500}}, f)
        p = rig.ctl("recipe", "put", recipe)
        check(p.returncode == 0, "the rig's recipe is stored: %s" % p.stderr.strip())

        # A pre from pmdctl.
        pulses.clear()
        t0 = time.time()
        pre = rig.ctl_json("measure", "--wafer-id", "sim-300-200", "--kind", "pre", "--recipe", "rig-300", "--wait")["measurement"]
        print("pre: %s in %.1f s" % (pre["state"], time.time() - t0), flush=True)
        check(pre["state"] == "done", "the pre from pmdctl is done: %s %s" % (pre.get("error_code"), pre.get("error_message")))
        if pre["state"] == "done":
            n = PATTERNS
            cap = rig.summary(pre["id"])["capture"]
            check(pulses.rising() == n, "the pre's capture fired one pulse per pattern: %d pulses, %d patterns" % (pulses.rising(), n))
            check(cap["retries"] == 0 and cap["resyncs"] == 0, "every frame was its pattern's at the first try: %s" % cap)

        # A post from the PLC.
        pulses.clear()
        t0 = time.time()
        out = subprocess.run([sys.executable, PLC_CLIENT, str(PLC_PORT), "sim-300-200", "2"], capture_output=True, text=True, timeout=900)
        try:
            plc = json.loads(out.stdout)
        except ValueError:
            plc = {"error": out.stdout[-300:] + out.stderr[-300:]}
        print("post from the PLC: %s in %.1f s" % (plc, time.time() - t0), flush=True)
        check(plc.get("done") is True, "the post from the PLC is done (error code %s)" % plc.get("error_code"))
        if plc.get("done"):
            post = rig.ctl_json("results", "show", str(plc["measurement_id"]))["measurement"]
            n = PATTERNS
            check(pulses.rising() == n, "the post's capture fired one pulse per pattern: %d pulses, %d patterns" % (pulses.rising(), n))
            # The controller tests' tolerance for a uniform film: mean and
            # centre values within 1 %.
            for key, plc_key in (("stress_mean_mpa", "stress_mean_mpa"), ("stress_x_center_mpa", "sigma_x_mpa"),
                                 ("stress_y_center_mpa", "sigma_y_mpa")):
                v = post.get(key)
                check(v is not None and abs(v - 200.0) <= 2.0 and plc[plc_key] is not None and abs(plc[plc_key] - v) <= 1e-4 * abs(v),
                      "%s of sim-300-200 is 200 MPa within 1 %%, the PLC's the same: %s (pmdctl), %s (PLC)" % (key, v, plc[plc_key]))
            check(post.get("pre_id") == pre["id"], "the post is paired with the pre from pmdctl")

        # A door opened mid-run: once the fourth pattern's pulse is in the
        # kernel's trace (read in place: a pmdctl call costs seconds in the
        # guest, longer than a pattern).
        pulses.clear()
        start = rig.ctl_json("measure", "--wafer-id", "sim-300-200", "--kind", "single", "--recipe", "rig-300")
        if "measurement" not in start:
            raise RuntimeError("the door run did not start: %s" % start)
        mid = start["measurement"]["id"]
        deadline = time.time() + 300
        while pulses.rising() < 4 and time.time() < deadline:
            time.sleep(0.05)
        lit = value(VACUUM) == 1
        check(lit, "mid-run (%d pulses), the vacuum holds the wafer" % pulses.rising())
        pull(DOOR, True)  # the door opens
        m = None
        deadline = time.time() + 120
        while time.time() < deadline:
            m = rig.ctl_json("results", "show", str(mid))["measurement"]
            if m["state"] != "running":
                break
            time.sleep(0.3)
        check(m is not None and m["state"] == "failed" and m.get("error_code") == 104,
              "the door aborts the capture with 104: %s" % ((m["state"], m.get("error_code"), m.get("error_message")) if m else None,))
        check(screen_dark(), "the screen is dark in qemu's screendump")
        check(value(TRIGGER) == 0, "the trigger line is low")
        check(value(VACUUM) == 0, "the vacuum is off")
        state = rig.ctl_json("status")["status"]["state"]
        check(state == "error", "the tool is in error until reset: %s" % state)
        pull(DOOR, False)
        p = rig.ctl("reset")
        check(p.returncode == 0, "pmdctl reset brings it back: %s" % p.stderr.strip())
        again = rig.ctl_json("measure", "--wafer-id", "sim-300-200", "--kind", "single", "--recipe", "rig-300", "--wait")["measurement"]
        check(again["state"] == "done", "and the tool measures again: %s %s" % (again["state"], again.get("error_message")))
    finally:
        rig.stop()
        if CHECKS.failures:
            print(rig.log_text())
        shutil.rmtree(rig.work, ignore_errors=True)
    CHECKS.finish()


if __name__ == "__main__":
    main()
