#!/usr/bin/python3
"""The calibration on the tool, as an engineer runs it (docs/calibration.md
"On the tool"): `pmdctl calibrate camera` captures the simulated tool's
25 board views (sim-board-1 .. 25), checks each (its corners, its
coverage) and fits the intrinsics on the tool, within 4 sigma (at least
0.5 px) of the simulated camera as offline; pmdctl puts a capture-only
recipe, `pmdctl calibrate screen` captures five mirror poses of the simulated tool
(sim-mirror-1 .. 5, on the scene wafer300_pre.json: the default rig with
0.3 % sensor noise) and fits the screen on the tool; the calibration is
stored and not active, audited, activated by an admin and not by an
engineer. Its screen pose is within the accuracy asserted for frames
rendered offline (0.02 mm) of the rig's truth (the geometry the simulated
tool measured the views with, in each view's dataset.json), and pmd-lab
calibrate screen on the same stored views, offline, gives the same
screen; the screen through the camera fitted on the tool is stored too.
Bad input: too few views, a view that is no capture, an unknown
view, a camera.json that is not one, all refused by name, nothing stored.

    check_pmdctl_calibrate.py PMDCTL PMDD PMD_LAB SCENE
"""
import json
import math
import os
import shutil
import subprocess
import sys
import time

from pmdctl_checks import Checks, Pmdd

CHECKS = Checks(sys.argv)
check, run = CHECKS.check, CHECKS.run
PMD_LAB, SCENE = sys.argv[3], sys.argv[4]

config = {"plc": False, "api": {"tcp": ""},
          "hardware": {"sim": {"scene": SCENE, "vblank_hz": 240}, "display": {"backend": "sim"},
                       "camera": {"backend": "sim", "pixel_format": "Mono12"}, "trigger": {"backend": "sim"}, "stage": {"backend": "sim"}}}
daemon = Pmdd(CHECKS, json.dumps(config), "pmdctl-calibrate-")
work, state = daemon.work, daemon.state
sock = os.path.join(state, "pmdd.sock")
base = ["--socket", sock]


def distance(a, b):
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


def calibrations():
    return json.loads(run("calibrate", "list", "--json", *base).stdout)["calibrations"]


try:
    deadline = time.time() + 60
    while time.time() < deadline and daemon.proc.poll() is None:
        if os.path.exists(sock) and run("status", *base).returncode == 0:
            break
        time.sleep(0.3)
    check(run("status", *base).returncode == 0, "pmdd came up")

    recipe = os.path.join(work, "pose.json")
    with open(recipe, "w") as f:
        json.dump({"name": "calibration-pose", "substrate": {"material": "si100", "thickness_um": 775},
                   "film": {"thickness_nm": 500}, "keep_raw_frames": True, "capture_only": True}, f)
    p = run("recipe", "put", recipe, "--json", *base, "--role", "engineer")
    check(p.returncode == 0, "the capture-only recipe is stored: " + p.stdout + p.stderr)
    before = calibrations()

    # Step 1: the camera from 25 board views (a capture of six frames each:
    # the board is diffuse, the fringes do not matter), each checked as it
    # comes; the intrinsics against the simulated camera within what the
    # offline test asserts (4 sigma, at least 0.5 px; RMS under 0.2 px).
    board_recipe = os.path.join(work, "board.json")
    with open(board_recipe, "w") as f:
        json.dump({"name": "board-view", "substrate": {"material": "si100", "thickness_um": 775}, "film": {"thickness_nm": 500},
                   "fringes": {"steps": 3, "periods_u_px": [4224], "periods_v_px": [2376]},
                   "keep_raw_frames": True, "capture_only": True}, f)
    p = run("recipe", "put", board_recipe, "--json", *base, "--role", "engineer")
    check(p.returncode == 0, "the board recipe is stored: " + p.stdout[-300:] + p.stderr[-300:])
    camera_out = os.path.join(work, "camera-on-tool.json")
    t0 = time.time()
    p = run("calibrate", "camera", "--views", "25", "--wafer-id", "sim-board-{k}", "--recipe", "board-view", "--no-prompt",
            "--out", camera_out, "--json", *base, "--role", "engineer", timeout=900)
    check(p.returncode == 0, "calibrate camera exit 0: " + p.stdout[-1500:] + p.stderr[-1500:])
    cam = json.loads(p.stdout) if p.returncode == 0 else None
    if cam:
        print("calibrate camera: %.1f s; intrinsics %s +- %s, RMS %.3f px" % (time.time() - t0, cam["intrinsics"], cam["intrinsics_std"],
              cam["rms_px"]), flush=True)
        check(len(cam["captured"]) == 25 and all(c["corners"] == 54 and 0 < c["coverage"] < 1 for c in cam["captured"]),
              "every view checked as it came: 54 corners and its coverage: %s" % [(c["corners"], round(c["coverage"], 3)) for c in cam["captured"]])
        board_ids = [c["measurement_id"] for c in cam["captured"]]
        truth_ds = json.load(open(os.path.join(state, "results", str(board_ids[0]), "dataset.json")))
        K = truth_ds["camera"]["K"]
        truth = [K[0][0], K[1][1], K[0][2], K[1][2]] if isinstance(K[0], list) else [K[0], K[4], K[2], K[5]]
        for name, got, sd, want in zip(("fx", "fy", "cx", "cy"), cam["intrinsics"], cam["intrinsics_std"], truth):
            check(abs(got - want) < max(4 * sd, 0.5), "%s %.3f px, truth %.3f, 1-sigma %.3f" % (name, got, want, sd))
        check(cam["rms_px"] < 0.2, "reprojection RMS %.3f px < 0.2" % cam["rms_px"])
        written = json.load(open(camera_out))
        check(written["format"] == "pmd-camera/1" and len(written["views"]) == 25, "camera.json written with its 25 views")
        check(len(calibrations()) == len(before), "a camera fit stores no calibration")

    t0 = time.time()
    p = run("calibrate", "screen", "--poses", "5", "--wafer-id", "sim-mirror-{k}", "--no-prompt", "--stride", "4",
            "--label", "on the tool", "--out", os.path.join(work, "tool.json"), "--json", *base, "--role", "engineer", timeout=900)
    check(p.returncode == 0, "calibrate screen exit 0: " + p.stdout[-1500:] + p.stderr[-1500:])
    r = json.loads(p.stdout)
    print("calibrate screen: %.1f s (fit %.1f s); %s" % (time.time() - t0, r["seconds"],
          ", ".join("pose %d %.1f %%" % (c["pose"], 100.0 * c["valid"] / c["pixels"]) for c in r["captured"])), flush=True)
    check(len(r["captured"]) == 5 and all(c["valid"] > 0.3 * c["pixels"] for c in r["captured"]),
          "each pose captured, its coverage reported: %s" % [(c["pose"], c["valid"]) for c in r["captured"]])
    check(len(r["views"]) == 5 and all(v["correspondences"] > 10000 and v["residual_rms_px"] < 0.1 for v in r["views"]),
          "each view's correspondences and residual: %s" % [(v["correspondences"], round(v["residual_rms_px"], 4)) for v in r["views"]])
    cal = r["calibration"]
    check(r["created"] and not cal["active"] and cal["label"] == "on the tool", "stored as a new calibration, not active")
    check(len(calibrations()) == len(before) + 1, "calibrate list shows one more")

    # The truth: the geometry the tool measured the views with.
    view_ids = [v["measurement_id"] for v in r["views"]]
    ds = json.load(open(os.path.join(state, "results", str(view_ids[0]), "dataset.json")))
    screen_truth = ds["screen"]["t_sc_mm"]
    off = distance(r["screen_translation_mm"], screen_truth)
    sd = math.sqrt(sum(x * x for x in r["screen_translation_std_mm"]))
    print("screen translation %.4f mm off the truth (1-sigma %.4f mm)" % (off, sd), flush=True)
    check(off <= 0.02, "the screen within 0.02 mm of the truth: %.4f mm" % off)

    # The same views offline: pmd-lab on the stored result directories.
    camera = os.path.join(work, "camera.json")
    with open(camera, "w") as f:
        json.dump(dict(ds["camera"], format="pmd-camera/1", rms_px=0.0,
                       std={"fx": 0, "fy": 0, "cx": 0, "cy": 0, "k1": 0, "k2": 0, "p1": 0, "p2": 0, "k3": 0}), f)
    out = os.path.join(work, "offline.json")
    cmd = [PMD_LAB, "calibrate", "screen", "--camera", camera, "--out", out, "--stride", "4"]
    for i in view_ids:
        cmd += ["--pose", os.path.join(state, "results", str(i))]
    q = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    check(q.returncode == 0, "pmd-lab calibrate screen on the tool's views: " + q.stdout[-800:] + q.stderr[-800:])
    if q.returncode == 0:
        offline = json.load(open(out))
        tool = json.load(open(os.path.join(work, "tool.json")))
        d = distance(offline["screen"]["t_sc_mm"], tool["screen"]["t_sc_mm"])
        check(d < 1e-6, "the tool's fit and pmd-lab's offline fit of the same views agree: %.2e mm apart" % d)

    if cam:
        # The whole chain: the screen through the tool's own camera fit.
        p = run("calibrate", "screen", *sum([["--view", str(i)] for i in view_ids], []), "--camera", camera_out, "--stride", "4",
                "--json", *base, "--role", "engineer", timeout=900)
        chain = json.loads(p.stdout) if p.returncode == 0 else {}
        check(p.returncode == 0 and chain["created"] and chain["calibration"]["id"] != cal["id"],
              "the screen through the camera fitted on the tool: stored, another calibration: " + p.stdout[-500:] + p.stderr[-500:])
        if chain:
            print("screen through the fitted camera: %.4f mm from the truth (in the fitted camera's frame)" %
                  distance(chain["screen_translation_mm"], screen_truth), flush=True)

    with open(os.path.join(state, "audit.log")) as f:
        audit = [json.loads(line) for line in f if line.strip()]
    fits = [a for a in audit if a.get("method") == "Calibration.Fit" and a.get("target") == cal["id"]]
    check(len(fits) == 1 and fits[0].get("role") == "engineer" and "not active" in fits[0].get("outcome", ""),
          "the fit is audited: %s" % fits)
    check(any(a.get("method") == "Calibration.Fit" and "camera fitted" in a.get("outcome", "") for a in audit), "the camera fit is audited")

    p = run("calibrate", "activate", cal["id"], "--json", *base, "--role", "engineer")
    check(p.returncode == 4, "an engineer may not activate it (exit 4): %d %s" % (p.returncode, p.stdout[-300:]))
    p = run("calibrate", "activate", cal["id"], "--json", *base)
    check(p.returncode == 0 and json.loads(p.stdout)["calibration"]["active"], "an admin activates it")

    # Bad input, each refused by name, nothing stored.
    n = len(calibrations())
    for args, code, field, what in [
            (["--view", str(view_ids[0]), "--view", str(view_ids[1])], 412, "view_ids", "two views"),
            (["--view", str(view_ids[0]), "--view", str(view_ids[1]), "--view", "999"], 412, "view_ids[2]", "an unknown view"),
            (["--view", str(view_ids[0]), "--view", str(view_ids[0]), "--view", str(view_ids[1])], 412, "view_ids[1]", "a view twice")]:
        p = run("calibrate", "screen", *args, "--json", *base, "--role", "engineer")
        e = json.loads(p.stdout) if p.stdout.strip() else {}
        check(p.returncode == 1 and e.get("fault_code") == code and e.get("field") == field,
              "%s: %d %s naming %s (%s)" % (what, code, e.get("fault_name"), e.get("field"), e.get("message")))
    notcam = os.path.join(work, "notcam.json")
    with open(notcam, "w") as f:
        f.write('{"format": "pmd-camera/1"}')
    p = run("calibrate", "screen", *sum([["--view", str(i)] for i in view_ids[:3]], []), "--camera", notcam, "--json", *base,
            "--role", "engineer")
    e = json.loads(p.stdout) if p.stdout.strip() else {}
    check(p.returncode == 1 and e.get("fault_code") == 304 and e.get("field", "").startswith("camera_json"),
          "a camera.json that is not one: 304 naming %s (%s)" % (e.get("field"), e.get("message")))
    # A measurement of a wafer is no view.
    m = json.loads(run("measure", "--wafer-id", "sim-300-200", "--wait", "--json", *base).stdout)["measurement"]
    check(m["state"] == "done" and m.get("calibration_id") == cal["id"],
          "a wafer measured with the calibration fitted on the tool: %s %s %s" % (m["state"], m.get("calibration_id"), m.get("error_message")))
    p = run("calibrate", "screen", *sum([["--view", str(i)] for i in view_ids[:2]], []), "--view", str(m["id"]), "--json", *base,
            "--role", "engineer")
    e = json.loads(p.stdout) if p.stdout.strip() else {}
    check(p.returncode == 1 and e.get("fault_code") == 412 and e.get("field") == "view_ids[2]" and "not a capture" in e.get("message", ""),
          "a wafer's measurement as a view: 412 naming view_ids[2] (%s)" % e.get("message"))
    check(len(calibrations()) == n, "nothing stored by the refused fits")
finally:
    daemon.stop()
if CHECKS.failures:
    print("\n%d failed; pmdd's log:" % len(CHECKS.failures))
    print(daemon.log_tail())
    sys.exit(1)
shutil.rmtree(work, ignore_errors=True)
print("all checks of the calibration on the tool passed")
