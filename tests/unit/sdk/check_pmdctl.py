#!/usr/bin/python3
"""pmdctl against a live pmdd (docs/pmdctl.md): status --json, recipe put,
measure --wait, results list --json, fetch to .tif/.png/.csv, and the
exit codes of bad input: an unknown map (1, naming the map), a wrong token
(4), no daemon (3), bad usage (2), calibrate verify (0 PASS, 7 out of
tolerance, 1 a bad sphere), calibrate upload and list; reprocess of a result with
frames (--wait, the same height.tif) and without (1, 409); abort (nothing
running, an unknown id, a running one) and reset (from the ERROR of an open
door, and when not in error), with a relative --socket path; --json on
every command, its errors included (`pmdctl plc --json`: test_plc); the
progress bar of measure --wait on a pseudo-terminal (drawn in place, its
percentages growing, the record after it).

    check_pmdctl.py PMDCTL PMDD      (PMD_SDK_TEST_PMDD overrides PMDD)
"""
import json
import os
import shutil
import sys
import time

from pmdctl_checks import Checks, Pmdd

CHECKS = Checks(sys.argv)
check, run = CHECKS.check, CHECKS.run
failures = CHECKS.failures

daemon = Pmdd(CHECKS, '{"plc": false, "api": {"tcp": ""}}', "pmdctl-")
work, state = daemon.work, daemon.state
sock = os.path.join(state, "pmdd.sock")
pmdd = daemon.proc
try:
    base = ["--socket", sock]
    deadline = time.time() + 30
    up = False
    while time.time() < deadline and pmdd.poll() is None:
        if os.path.exists(sock) and run("status", *base).returncode == 0:
            up = True
            break
        time.sleep(0.2)
    check(up, "pmdd came up and pmdctl status worked")

    p = run("status", "--json", *base)
    check(p.returncode == 0, "status --json exit 0")
    s = json.loads(p.stdout)
    check(s["info"]["product"] == "pmdd" and s["info"]["api_major"] == 1, "status --json has the info")
    check(s["status"]["state"] in ("idle", "ready"), "status --json has the state: " + s["status"]["state"])
    check(s["role"] == "admin", "the highest role of the tokens file by default")

    # PMDD_SOCKET instead of --socket; the options after the command too.
    env = dict(os.environ, PMDD_SOCKET=sock)
    p = run("status", "--json", env=env)
    check(p.returncode == 0, "PMDD_SOCKET names the socket")

    recipe = os.path.join(work, "r.json")
    with open(recipe, "w") as f:
        json.dump({"name": "ctl-300", "substrate": {"material": "si100", "thickness_um": 775},
                   "film": {"thickness_nm": 500}, "kind": "single"}, f)
    p = run("recipe", "put", recipe, "--json", *base, "--role", "engineer")
    check(p.returncode == 0 and json.loads(p.stdout)["version"] == 1, "recipe put: " + p.stdout + p.stderr)
    p = run("recipe", "put", recipe, *base, "--role", "operator")
    check(p.returncode == 4, "recipe put as operator: auth exit code 4, got %d" % p.returncode)
    check("PERMISSION_DENIED" in p.stderr or "role" in p.stderr, "says why: " + p.stderr)
    p = run("recipe", "list", "--json", *base)
    check(p.returncode == 0 and "ctl-300" in [r["name"] for r in json.loads(p.stdout)["recipes"]], "recipe list")
    p = run("recipe", "show", "ctl-300", *base)
    check(p.returncode == 0 and '"ctl-300"' in p.stdout, "recipe show")
    bad = os.path.join(work, "bad.json")
    with open(bad, "w") as f:
        f.write('{"name": "b", "substrate": {"material": "si100", "thickness_um": 775}, "film": {"thickness_nm": 500}, '
            '"fringes": {"steps": 2}}')
    p = run("recipe", "validate", bad, *base)
    check(p.returncode == 1 and "recipe.fringes.steps" in p.stdout, "validate names the field: " + p.stdout)
    p = run("recipe", "put", bad, *base)
    check(p.returncode == 1 and "401 recipe_invalid" in p.stderr, "a wrong recipe: exit 1 with the fault: " + p.stderr)
    # --json on the rest of the recipe commands, their errors included.
    p = run("recipe", "show", "ctl-300", "--json", *base)
    r = json.loads(p.stdout) if p.returncode == 0 else {}
    check(r.get("ok") is True and r.get("version") == 1 and json.loads(r.get("json", "{}")).get("name") == "ctl-300",
          "recipe show --json: " + p.stdout + p.stderr)
    p = run("recipe", "validate", recipe, "--json", *base)
    check(p.returncode == 0 and json.loads(p.stdout)["valid"] is True, "recipe validate --json of a good one: " + p.stdout)
    p = run("recipe", "validate", bad, "--json", *base)
    r = json.loads(p.stdout) if p.stdout.strip() else {}
    check(p.returncode == 1 and r.get("valid") is False and r.get("error", {}).get("field") == "recipe.fringes.steps",
          "recipe validate --json of a bad one: " + p.stdout)
    p = run("recipe", "put", bad, "--json", *base)
    r = json.loads(p.stdout) if p.stdout.strip() else {}
    check(p.returncode == 1 and r.get("ok") is False and r.get("fault_code") == 401 and r.get("exit_code") == 1,
          "recipe put --json of a bad one: the error as JSON: " + p.stdout)
    doomed = os.path.join(work, "rm.json")
    with open(doomed, "w") as f:
        json.dump({"name": "ctl-rm", "substrate": {"material": "si100", "thickness_um": 775}, "film": {"thickness_nm": 500}}, f)
    run("recipe", "put", doomed, *base)
    p = run("recipe", "rm", "ctl-rm", "--json", *base)
    check(p.returncode == 0 and json.loads(p.stdout) == {"ok": True, "name": "ctl-rm"}, "recipe rm --json: " + p.stdout + p.stderr)
    p = run("recipe", "rm", "ctl-rm", "--json", *base)
    r = json.loads(p.stdout) if p.stdout.strip() else {}
    check(p.returncode == 1 and r.get("ok") is False and r.get("grpc_code") == "NOT_FOUND", "recipe rm --json twice: " + p.stdout)
    p = run("recipe", "show", "nope", "--json", *base)
    r = json.loads(p.stdout) if p.stdout.strip() else {}
    check(p.returncode == 1 and r.get("grpc_code") == "NOT_FOUND", "recipe show --json of no recipe: " + p.stdout)


    # One measurement with the stored recipe (the simulated wafer's shape).
    p = run("measure", "--recipe", "ctl-300", "--wafer-id", "sim-300-200", "--lot", "L1", "--slot", "2", "--wait", "--json", *base)
    check(p.returncode == 0, "measure --wait: " + p.stderr)
    m = json.loads(p.stdout)["measurement"]
    check(m["state"] == "done" and m["kind"] == "single" and m["recipe_name"] == "ctl-300", "measured: %s" % m)
    mid = m["id"]
    p = run("measure", "--wafer-id", "x", "--kind", "sideways", *base)
    check(p.returncode == 2, "a bad --kind is usage: %d" % p.returncode)
    p = run("measure", "--wafer-id", "sim-300-200", "--recipe", "no-such-recipe", *base)
    check(p.returncode == 1 and "402" in p.stderr, "an unknown recipe: exit 1 with 402: " + p.stderr)

    p = run("results", "list", "--json", *base)
    check(p.returncode == 0 and [x["id"] for x in json.loads(p.stdout)["measurements"]] == [mid], "results list --json")
    p = run("results", "list", "--wafer-id", "other", "--json", *base)
    check(p.returncode == 0 and json.loads(p.stdout)["measurements"] == [], "results list --wafer-id filters")
    p = run("results", "show", str(mid), *base)
    check(p.returncode == 0 and "height" in p.stdout, "results show lists the maps")
    check("height_sigma [um]" in p.stdout and "uncertainty (1 sigma, median over the map): height_sigma" in p.stdout,
          "results show lists the uncertainty maps and their medians: " + p.stdout)
    p = run("results", "show", str(mid), "--json", *base)
    check(p.returncode == 0 and json.loads(p.stdout)["summary"]["format"] == "pmd-result/1", "results show --json")

    tif = os.path.join(work, "x.tif")
    p = run("fetch", str(mid), "--map", "height", "--out", tif, *base)
    with open(os.path.join(state, "results", str(mid), "height.tif"), "rb") as f:
        stored = f.read()
    check(p.returncode == 0 and open(tif, "rb").read() == stored, "fetch .tif: the stored bytes")
    png = os.path.join(work, "x.png")
    p = run("fetch", str(mid), "--map", "height", "--out", png, *base)
    check(p.returncode == 0 and open(png, "rb").read(8) == b"\x89PNG\r\n\x1a\n", "fetch .png: a PNG")
    p = run("fetch", str(mid), "--map", "curvature_x_sigma", "--out", tif, *base)
    with open(os.path.join(state, "results", str(mid), "curvature_x_sigma.tif"), "rb") as f:
        check(p.returncode == 0 and open(tif, "rb").read() == f.read(), "fetch an uncertainty map: the stored bytes")

    # A repeatability study: two more measurements, the second naming the
    # first; the tool stores the study with it.
    p = run("study", "repeat", "--wafer-id", "sim-300-200", "--recipe", "ctl-300", "--count", "0", *base)
    check(p.returncode == 2 and "--count" in p.stderr, "study repeat --count 0 is usage: %d %s" % (p.returncode, p.stderr))
    p = run("study", "repeat", "--wafer-id", "sim-300-200", "--recipe", "ctl-300", "--count", "2", "--json", *base)
    check(p.returncode == 0, "study repeat: " + p.stderr)
    st = json.loads(p.stdout)
    check(st["study"]["count"] == 2 and st["members"][-1] == st["study_id"] and "height" in st["study"]["maps"], "study: %s" % st)
    p = run("fetch", str(st["study_id"]), "--map", "height_std", "--out", tif, *base)
    check(p.returncode == 0 and open(tif, "rb").read(4) in (b"II*\x00", b"MM\x00*"), "fetch a study map: " + p.stderr)
    csv = os.path.join(work, "x.csv")
    p = run("fetch", str(mid), "--map", "height", "--out", csv, "--json", *base)
    check(p.returncode == 0 and json.loads(p.stdout)["unit"] == "um", "fetch .csv --json")
    with open(csv) as f:
        lines = f.read().splitlines()
    check(lines[0] == "x_mm,y_mm,value" and len(lines) == 601 * 601 + 1, "csv header and one line per node")
    vals = [l.split(",")[2] for l in lines[1:] if l.split(",")[2] != ""]
    check(len(vals) > 601 * 601 // 2, "csv holds values")
    check(lines[1].startswith("-150,-150,"), "csv starts at the grid origin: " + lines[1])

    p = run("fetch", str(mid), "--map", "no_such_map", "--out", tif, *base)
    check(p.returncode == 1 and "no_such_map" in p.stderr, "unknown map: exit 1 naming the map: " + p.stderr)
    p = run("fetch", str(mid), "--map", "height", "--out", os.path.join(work, "x.bmp"), *base)
    check(p.returncode == 2, "unknown output type: usage")
    p = run("fetch", str(mid), "--map", "height", "--out", "/nonexistent-dir/x.tif", *base)
    check(p.returncode == 6, "cannot write the output: exit 6, got %d" % p.returncode)
    p = run("results", "show", "999999", *base)
    check(p.returncode == 1 and "407" in p.stderr, "unknown measurement: 407")

    p = run("status", *base, "--token", "wrong-token-wrong-token")
    check(p.returncode == 4 and "UNAUTHENTICATED" in p.stderr, "a wrong token: exit 4: " + p.stderr)
    tokens = os.path.join(work, "tokens")
    with open(tokens, "w") as f:
        f.write("admin wrong-token-wrong-token\n")
    p = run("status", *base, "--token-file", tokens, "--json")
    check(p.returncode == 4 and json.loads(p.stdout)["grpc_code"] == "UNAUTHENTICATED", "a wrong tokens file: exit 4")
    p = run("status", *base, "--token-file", os.path.join(work, "none"))
    check(p.returncode == 2 or p.returncode == 1, "a missing tokens file: refused (%d) " % p.returncode + p.stderr)
    check("tokens" in p.stderr, "says which file")

    p = run("reprocess", str(mid), *base)
    check(p.returncode == 1 and "409 no_raw_frames" in p.stderr, "reprocess of a result without frames: exit 1 with 409: " + p.stderr)
    # A measurement that keeps its frames (few: 2 periods x 2 axes x 3
    # steps), reprocessed as it was, then with a version that is not there.
    frames_recipe = os.path.join(work, "frames.json")
    with open(frames_recipe, "w") as f:
        json.dump({"name": "ctl-frames", "substrate": {"material": "si100", "thickness_um": 775},
                   "film": {"thickness_nm": 500}, "kind": "single", "keep_raw_frames": True,
                   "fringes": {"periods_u_px": [4224, 264], "periods_v_px": [2376, 144], "steps": 3}}, f)
    p = run("recipe", "put", frames_recipe, *base)
    check(p.returncode == 0, "recipe put ctl-frames: " + p.stderr)
    p = run("measure", "--recipe", "ctl-frames", "--wafer-id", "sim-300-0", "--wait", "--json", *base)
    check(p.returncode == 0, "measure with frames: " + p.stderr)
    fid = json.loads(p.stdout)["measurement"]["id"]
    p = run("reprocess", str(fid), "--wait", "--json", *base)
    check(p.returncode == 0, "reprocess --wait: " + p.stderr)
    r = json.loads(p.stdout)["measurement"] if p.returncode == 0 else {}
    check(r.get("state") == "done" and r.get("reprocessed_from_id") == fid and r.get("recipe_name") == "ctl-frames",
          "reprocessed: %s" % r)
    if r:
        with open(os.path.join(state, "results", str(r["id"]), "height.tif"), "rb") as a, \
                open(os.path.join(state, "results", str(fid), "height.tif"), "rb") as b:
            check(a.read() == b.read(), "reprocessed with the same recipe version: the same height.tif")
    p = run("reprocess", str(fid), "--version", "9", *base)
    check(p.returncode == 1 and "402" in p.stderr, "reprocess with a version that is not there: exit 1 with 402: " + p.stderr)
    p = run("reprocess", str(fid), *base, "--role", "viewer")
    check(p.returncode == 4, "reprocess as viewer: exit 4, got %d" % p.returncode)
    # calibrate verify on the simulator's own geometry (sim-truth): PASS;
    # a tolerance no measurement meets: exit 7 naming it; a bad sphere: 1
    # with the fault and the field; no --aperture-mm: usage; a viewer: 4.
    sphere = ("calibrate", "verify", "--radius-mm", "500", "--aperture-mm", "150")
    p = run(*sphere, *base)
    check(p.returncode == 0 and "PASS" in p.stdout and "calibration sim-truth" in p.stdout, "calibrate verify: " + p.stdout + p.stderr)
    p = run(*sphere, "--max-pv-um", "0.000001", "--json", *base)
    check(p.returncode == 7 and not json.loads(p.stdout)["passed"] and json.loads(p.stdout)["exceeded"] == ["max_pv_um"],
          "calibrate verify out of tolerance: exit 7, got %d: %s" % (p.returncode, p.stdout))
    p = run("calibrate", "verify", "--radius-mm", "0", "--aperture-mm", "150", *base)
    check(p.returncode == 1 and "410 reference_invalid: radius_mm" in p.stderr, "calibrate verify of radius 0: " + p.stderr)
    p = run("calibrate", "verify", "--radius-mm", "500", *base)
    check(p.returncode == 2, "calibrate verify without --aperture-mm: usage, got %d" % p.returncode)
    p = run(*sphere, *base, "--role", "viewer")
    check(p.returncode == 4, "calibrate verify as viewer: exit 4, got %d" % p.returncode)
    golden = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "data", "golden",
                          "calibration.json")
    p = run("calibrate", "upload", golden, *base, "--role", "operator")
    check(p.returncode == 4, "calibrate upload as operator: exit 4, got %d" % p.returncode)
    p = run("calibrate", "upload", golden, "--json", *base)
    check(p.returncode == 0 and json.loads(p.stdout)["created"], "calibrate upload: " + p.stdout + p.stderr)
    cal_id = json.loads(p.stdout)["calibration"]["id"] if p.returncode == 0 else ""
    p = run("calibrate", "list", *base)
    check(p.returncode == 0 and cal_id in p.stdout and "* sim-truth" in p.stdout, "calibrate list: " + p.stdout)
    check("verified" in p.stdout and ": NOT PASSED (" in p.stdout, "calibrate list shows sim-truth's last verification, the out-of-tolerance one: " + p.stdout)
    p = run("calibrate", "list", "--json", *base)
    listed = json.loads(p.stdout)["calibrations"] if p.returncode == 0 else []
    check(cal_id in [x["id"] for x in listed], "calibrate list --json: " + p.stdout[:400])
    p = run("calibrate", "activate", "f" * 64, *base)
    check(p.returncode == 1 and "NOT_FOUND" in p.stderr + p.stdout or "no calibration" in p.stderr, "activate unknown: " + p.stderr)
    p = run("calibrate", "activate", "f" * 64, "--json", *base)
    r = json.loads(p.stdout) if p.stdout.strip() else {}
    check(p.returncode == 1 and r.get("ok") is False and r.get("exit_code") == 1, "activate unknown --json: " + p.stdout)
    p = run("calibrate", "activate", cal_id, "--json", *base)
    r = json.loads(p.stdout) if p.returncode == 0 else {}
    check(r.get("calibration", {}).get("id") == cal_id and r["calibration"].get("active") is True,
          "calibrate activate --json: " + p.stdout + p.stderr)
    p = run("calibrate", "upload", os.path.join(work, "none.json"), *base)
    check(p.returncode == 2, "calibrate upload of a missing file: usage, got %d" % p.returncode)
    p = run("watch", "--count", "1", "--json", *base)
    check(p.returncode == 0 and json.loads(p.stdout.splitlines()[0])["type"] == "state", "watch --count 1")
    # The progress bar, on a terminal: a pseudo-terminal as pmdctl's stdout.
    import pty
    import subprocess
    master, slave = pty.openpty()
    proc = subprocess.Popen([CHECKS.pmdctl, "measure", "--recipe", "ctl-300", "--wafer-id", "sim-300-200", "--wait", *base],
                            stdout=slave, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    os.close(slave)
    screen = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # EIO: the other side closed
            break
        if not chunk:
            break
        screen += chunk
    proc.wait(timeout=300)
    os.close(master)
    text = screen.decode(errors="replace").replace("\r\n", "\n")  # the terminal's own CR LF
    bars = [b for b in text.split("\r") if b.startswith("[")]
    percents = [float(b[32:36]) for b in bars if len(b) > 36 and b[31] == "]"]
    print("$ pmdctl measure --wait on a pseudo-terminal -> %s: %d redraws of the bar, %s %%" % (proc.returncode, len(bars), percents),
          flush=True)
    check(proc.returncode == 0, "measure --wait on a terminal: exit 0, got %d" % proc.returncode)
    check(len(bars) >= 3 and all(len(b.split("]")[0]) == 31 for b in bars),
          "a 30-wide bar redrawn in place with \\r, %d times: %r" % (len(bars), text[:300]))
    check(percents == sorted(percents) and percents and percents[-1] >= 90, "its percentages only grow, to the end: %s" % percents)
    check("started" not in text.split("\r")[0], "no 'started' line on a terminal (the bar says it)")
    check("done" in text.split("\r")[-1], "the final record after the bar: %r" % text.split("\r")[-1][-200:])
    # abort: nothing running is not an error; a running one ends aborted (601).
    p = run("abort", *base, "--role", "operator")
    check(p.returncode == 0 and "nothing was running" in p.stdout, "abort with nothing running: " + p.stdout + p.stderr)
    p = run("abort", "999999", *base)
    check(p.returncode == 1 and "407" in p.stderr, "abort of an unknown id: exit 1 with 407: " + p.stderr)
    p = run("abort", *base, "--role", "viewer")
    check(p.returncode == 4, "abort as viewer: exit 4, got %d" % p.returncode)
    p = run("measure", "--wafer-id", "sim-300-200", "--json", *base)
    check(p.returncode == 0, "measure to abort: " + p.stderr)
    running = json.loads(p.stdout)["measurement"]["id"] if p.returncode == 0 else 0
    deadline = time.time() + 60
    while time.time() < deadline and json.loads(run("status", "--json", *base).stdout)["status"]["state"] not in ("capturing", "processing"):
        time.sleep(0.05)
    p = run("abort", str(running), "--json", *base)
    a = json.loads(p.stdout) if p.returncode == 0 else {}
    check(a.get("was_running") is True and a.get("id") == running, "abort ID of the running one: " + p.stdout + p.stderr)
    deadline = time.time() + 60
    state = ""
    while time.time() < deadline:
        state = json.loads(run("results", "show", str(running), "--json", *base).stdout)["measurement"]["state"]
        if state != "running":
            break
        time.sleep(0.1)
    check(state == "aborted", "the aborted measurement's record: " + state)
    p = run("reset", *base)
    check(p.returncode == 0 and "was not in error" in p.stdout, "reset when not in error changes nothing: " + p.stdout + p.stderr)
    # config get|set: the file as stored, the running one, a set that says
    # what took effect now and what waits, a stale revision, a bad file.
    p = run("config", "get", "--json", *base)
    got = json.loads(p.stdout) if p.returncode == 0 else {}
    check(p.returncode == 0 and got.get("config", {}).get("plc") is False and got.get("revision"), "config get --json: " + p.stdout + p.stderr)
    live = dict(got.get("config", {}), log={"level": "debug"}, processing={"threads": 1})
    live_file = os.path.join(work, "live-config.json")
    with open(live_file, "w") as f:
        json.dump(live, f)
    p = run("config", "set", live_file, "--validate", "--json", *base)
    v = json.loads(p.stdout) if p.returncode == 0 else {}
    check(v.get("applied") == ["log"] and v.get("restart_required") == ["processing"] and v.get("revision") == got.get("revision"),
          "config set --validate: the log now, processing at the next start, nothing written: " + p.stdout + p.stderr)
    p = run("config", "set", live_file, "--revision", "not-it", *base)
    check(p.returncode == 1 and "expected_revision" in p.stderr, "config set at a stale revision: exit 1 naming it: " + p.stderr)
    p = run("config", "set", live_file, "--revision", got.get("revision", ""), *base)
    check(p.returncode == 0 and "in effect now: log" in p.stdout and "at pmdd's next start: processing" in p.stdout,
          "config set: " + p.stdout + p.stderr)
    p = run("config", "get", "--effective", *base)
    check(p.returncode == 0 and json.loads(p.stdout).get("log") == {"level": "debug"} and "processing" not in json.loads(p.stdout),
          "config get --effective: the log's new level runs, processing waits: " + p.stdout)
    with open(live_file, "w") as f:
        f.write('{"capture": {"retries": 99}}')
    p = run("config", "set", live_file, "--json", *base)
    check(p.returncode == 1 and "capture.retries" in p.stdout + p.stderr, "a bad config: exit 1 naming capture.retries: " + p.stdout + p.stderr)
    p = run("config", "set", live_file, *base, "--role", "engineer")
    check(p.returncode == 4, "config set as engineer: exit 4, got %d" % p.returncode)
    p = run("bogus", *base)
    check(p.returncode == 2, "an unknown command: usage")
    p = run("--help")
    check(p.returncode == 0 and "measure" in p.stdout, "--help")
finally:
    daemon.stop()

p = run("status", "--socket", sock)
check(p.returncode == 3 and "cannot connect" in p.stderr, "no daemon: exit 3: " + p.stderr)

# A tool in ERROR (the door open: 101) comes back with pmdctl reset, which
# says what the fault was; a relative --socket path works.
door = Pmdd(CHECKS, json.dumps({"plc": False, "api": {"tcp": ""},
                                "hardware": {"sim": {"door_closed": False}, "display": {"backend": "sim"}, "camera": {"backend": "sim"},
                                             "trigger": {"backend": "sim"}, "stage": {"backend": "sim"}}}), "pmdctl-door-")
try:
    # "./" steps make the path longer than a socket's 107 bytes unless pmdctl
    # normalizes it (a CI checkout deeper than this one did that with "..").
    rel = "./" * 40 + os.path.relpath(os.path.join(door.state, "pmdd.sock"))
    dbase = ["--socket", rel]
    deadline = time.time() + 30
    while time.time() < deadline and door.proc.poll() is None and run("status", *dbase).returncode != 0:
        time.sleep(0.2)
    check(door.proc.poll() is None, "pmdd with the door open runs: " + door.log_tail())
    p = run("measure", "--wafer-id", "sim-300-200", "--wait", *dbase)
    check(p.returncode == 1 and "101 door_open" in p.stderr, "a measurement with the door open fails with 101: " + p.stderr)
    check(json.loads(run("status", "--json", *dbase).stdout)["status"]["state"] == "error", "the tool is in error")
    p = run("status", *dbase)
    check("last fault: 101 door_open: stage" in p.stdout and "door_open: 101" not in p.stdout,
          "status names the fault once: " + p.stdout)
    p = run("reset", *dbase, "--role", "viewer")
    check(p.returncode == 4, "reset as viewer: exit 4, got %d" % p.returncode)
    p = run("reset", "--json", *dbase)
    r = json.loads(p.stdout) if p.returncode == 0 else {}
    check(r.get("was_error") is True and r.get("state") == "ready", "reset from error: " + p.stdout + p.stderr)
    p = run("reset", *dbase)
    check(p.returncode == 0 and "was not in error (ready)" in p.stdout, "a second reset: " + p.stdout)
finally:
    door.stop()
p = run("status", "--host", "127.0.0.1:1", "--token", "x" * 20, "--timeout", "2")
check(p.returncode == 3, "no daemon on TCP: exit 3, got %d" % p.returncode)

if failures:
    print("\n%d failed; pmdd's log:" % len(failures))
    print(daemon.log_tail())
    sys.exit(1)
shutil.rmtree(work, ignore_errors=True)
print("all pmdctl checks passed")
