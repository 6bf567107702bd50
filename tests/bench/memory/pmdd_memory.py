#!/usr/bin/python3
"""pmdd's peak resident memory, measured from outside the process.

A pre and a post of a 300 mm wafer (sim-300-200: 1920 x 1200 camera, 48
frames, 0.5 mm grid) through pmdctl, three times, each in a pmdd of its own:

  sim      the simulated tool as it ships: the camera renders every frame
           from a traced scene (the simulator's memory is in the process);
  keep     the same with the frames kept (keep_raw_frames), to have them;
  replay   the frames of `keep` replayed from its files (hardware.sim.replay):
           nothing traced or rendered, what is left is the product's own.

Each pmdd's VmHWM (/proc/PID/status) after the post is its peak; its VmRSS
once it answers is the baseline measured in the same run, and the frames of
one capture (48 x 1920 x 1200 x 2 bytes) the yardstick. The report goes to
REPORT as JSON; the check fails when a peak passes its budget (issue 23:
400 MB for the simulated tool, 300 MB for the product's own share), or when
the replayed post's stress is not the kept one's.

    pmdd_memory.py PMDCTL PMDD [REPORT]
"""
import json
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "../..", "common"))
from daemon_checks import Checks, stop_pmdd  # noqa: E402

PMDCTL, PMDD = sys.argv[1], sys.argv[2]
REPORT = sys.argv[3] if len(sys.argv) > 3 else None
WAFER = "sim-300-200"
BUDGET_MB = {"sim": 400.0, "replay": 300.0}
CHECKS = Checks()
check = CHECKS.check


def status_kb(pid, field):
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(field + " not in /proc/%d/status" % pid)


def pmdctl(sock, *args, timeout=600):
    p = subprocess.run([PMDCTL, *args, "--socket", sock], capture_output=True, text=True, timeout=timeout)
    if p.returncode != 0:
        raise RuntimeError("pmdctl %s: exit %d: %s" % (" ".join(args), p.returncode, p.stderr.strip()))
    return p.stdout


def run(name, hardware=None, keep_frames=None):
    """One pmdd: a pre and a post of WAFER; its memory and results. With
    keep_frames (True or False), the built-in recipe stored again under
    another name with keep_raw_frames set so, and measured with."""
    work = tempfile.mkdtemp(prefix="pmdd-memory-%s-" % name, dir="/tmp")
    state = os.path.join(work, "state")
    config = {"plc": False, "api": {"tcp": ""}}
    if hardware:
        config["hardware"] = hardware
    with open(os.path.join(work, "config.json"), "w") as f:
        json.dump(config, f)
    log = open(os.path.join(work, "pmdd.log"), "w")
    proc = subprocess.Popen([PMDD, "--config", os.path.join(work, "config.json"), "--state-dir", state],
                            stdout=log, stderr=subprocess.STDOUT)
    sock = os.path.join(state, "pmdd.sock")
    try:
        deadline = time.time() + 60
        while True:
            if proc.poll() is not None:
                raise RuntimeError("pmdd (%s) ended with %s: %s" % (name, proc.returncode, open(log.name).read()[-2000:]))
            if os.path.exists(sock) and subprocess.run([PMDCTL, "status", "--socket", sock], capture_output=True).returncode == 0:
                break
            if time.time() > deadline:
                raise RuntimeError("pmdd (%s) did not answer within 60 s" % name)
            time.sleep(0.2)
        idle_kb = status_kb(proc.pid, "VmRSS")
        recipe = None
        if keep_frames is not None:
            recipe = json.loads(json.loads(pmdctl(sock, "recipe", "show", "sim-300", "--json"))["json"])
            recipe.pop("kind", None)
            recipe.update(name="frames-300", keep_raw_frames=keep_frames)
            path = os.path.join(work, "recipe.json")
            with open(path, "w") as f:
                json.dump(recipe, f)
            pmdctl(sock, "recipe", "put", path, "--role", "engineer")
        out = {"idle_rss_mb": idle_kb / 1024.0}
        for kind in ("pre", "post"):
            t0 = time.time()
            args = ["measure", "--wafer-id", WAFER, "--kind", kind, "--wait", "--json"]
            if recipe:
                args += ["--recipe", recipe["name"]]
            m = json.loads(pmdctl(sock, *args))["measurement"]
            if m["state"] != "done":
                raise RuntimeError("%s %s: %s" % (name, kind, m))
            out[kind] = {"id": m["id"], "seconds": time.time() - t0, "stress_mean_mpa": m.get("stress_mean_mpa"),
                         "peak_rss_mb": status_kb(proc.pid, "VmHWM") / 1024.0}
        out["peak_rss_mb"] = out["post"]["peak_rss_mb"]
        out["results"] = os.path.join(state, "results")
        return out
    finally:
        stop_pmdd(proc)
        log.close()


def main():
    frames_mb = 48 * 1920 * 1200 * 2 / 2**20
    report = {"wafer": WAFER, "frames_of_one_capture_mb": frames_mb, "runs": {}}
    report["runs"]["sim"] = run("sim")

    # The built-in recipe with the frames kept: the replay's source.
    report["runs"]["keep"] = run("keep", keep_frames=True)
    kept = report["runs"]["keep"]
    dirs = [os.path.join(kept["results"], str(kept[k]["id"]), "frames") for k in ("pre", "post")]
    hardware = {"sim": {"replay": dirs}, "display": {"backend": "sim"},
                "camera": {"backend": "sim", "pixel_format": "Mono12"}, "trigger": {"backend": "sim"}, "stage": {"backend": "sim"}}
    report["runs"]["replay"] = run("replay", hardware=hardware, keep_frames=False)
    replay = report["runs"]["replay"]
    check(replay["post"]["stress_mean_mpa"] == kept["post"]["stress_mean_mpa"],
          "the replayed post's stress is the kept one's: %s against %s" % (replay["post"]["stress_mean_mpa"], kept["post"]["stress_mean_mpa"]))

    sim = report["runs"]["sim"]
    report["simulator_share_mb"] = sim["peak_rss_mb"] - replay["peak_rss_mb"]
    print("%-8s %10s %10s %10s %14s" % ("run", "idle MB", "pre MB", "peak MB", "peak / frames"))
    for name, r in report["runs"].items():
        r["peak_over_frames"] = r["peak_rss_mb"] / frames_mb
        print("%-8s %10.1f %10.1f %10.1f %14.2f" % (name, r["idle_rss_mb"], r["pre"]["peak_rss_mb"], r["peak_rss_mb"], r["peak_over_frames"]))
    print("the frames of one capture: %.1f MB; the simulator's share: %.1f MB" % (frames_mb, report["simulator_share_mb"]))
    for name, budget in BUDGET_MB.items():
        peak = report["runs"][name]["peak_rss_mb"]
        check(peak <= budget, "%s: peak RSS %.1f MB over its budget of %.0f MB" % (name, peak, budget))
    if REPORT:
        with open(REPORT, "w") as f:
            json.dump(report, f, indent=2)
    CHECKS.finish()


if __name__ == "__main__":
    main()
