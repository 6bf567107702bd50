#!/usr/bin/python3
"""pmdd's log (docs/config.md "log"), with this test as the journal.

- Under systemd (JOURNAL_STREAM names pmdd's stderr, as systemd sets it for
  a unit whose output goes to the journal) every line goes to the journal
  as a native entry: pmdd runs in a mount namespace whose
  /run/systemd/journal is a directory of this test, holding the datagram
  socket that journald would. A measurement that fails (the door open:
  101) is an entry with PRIORITY=4, PMD_COMPONENT=controller,
  PMD_FAULT=101 and PMD_MEASUREMENT=<id>; "pmdd ready" one of the daemon
  at PRIORITY=6; nothing is written to stderr.
- Otherwise the lines go to stderr, each with its component; the config's
  level and per-component levels decide which: at "warn" with the
  controller at "info", the daemon's "ready" line is left out, the
  controller's fault is there.
- A bad level, component or target is refused by its field, by pmdd and by
  `pmdd --check-config`.

    check_pmdd_journal.py PMDCTL PMDD       (needs root: mount namespaces)
"""
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "common"))
from daemon_checks import Checks, stop_pmdd  # noqa: E402

PMDCTL, PMDD = sys.argv[1], sys.argv[2]
CHECKS = Checks()
check = CHECKS.check


def parse_entry(data):
    """A native-protocol datagram: KEY=value lines (values without newlines)."""
    fields = {}
    for line in data.decode(errors="replace").split("\n"):
        if "=" in line:
            k, v = line.split("=", 1)
            fields[k] = v
    return fields


def start(work, config, journal_dir=None):
    path = os.path.join(work, "config.json")
    with open(path, "w") as f:
        json.dump(config, f)
    stderr_path = os.path.join(work, "stderr.log")
    err = open(stderr_path, "w")
    env = dict(os.environ)
    cmd = [PMDD, "--config", path, "--state-dir", os.path.join(work, "state")]
    if journal_dir:
        st = os.fstat(err.fileno())
        env["JOURNAL_STREAM"] = "%d:%d" % (st.st_dev, st.st_ino)
        cmd = ["unshare", "-m", "sh", "-c",
               'mount -t tmpfs pmd-run /run && mkdir -p /run/systemd/journal && mount --bind "$0" /run/systemd/journal && exec "$@"',
               journal_dir] + cmd
    proc = subprocess.Popen(cmd, stdout=err, stderr=err, env=env)
    return proc, err, stderr_path


def wait_up(sock, proc):
    deadline = time.time() + 60
    while subprocess.run([PMDCTL, "status", "--socket", sock], capture_output=True).returncode != 0:
        if proc.poll() is not None or time.time() > deadline:
            raise RuntimeError("pmdd did not come up")
        time.sleep(0.3)


def door_open_config(extra=None):
    c = {"plc": False, "api": {"tcp": ""},
         "hardware": {"sim": {"door_closed": False}, "display": {"backend": "sim"}, "camera": {"backend": "sim", "pixel_format": "Mono12"},
                      "trigger": {"backend": "sim"}, "stage": {"backend": "sim"}}}
    c.update(extra or {})
    return c


def stop(proc, err):
    stop_pmdd(proc)
    err.close()


def journal():
    work = tempfile.mkdtemp(prefix="pmdd-journal-", dir="/tmp")
    jdir = os.path.join(work, "journal")
    os.mkdir(jdir)
    js = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    js.bind(os.path.join(jdir, "socket"))
    js.settimeout(0.2)
    proc, err, stderr_path = start(work, door_open_config(), journal_dir=jdir)
    sock = os.path.join(work, "state", "pmdd.sock")
    try:
        wait_up(sock, proc)
        p = subprocess.run([PMDCTL, "measure", "--wafer-id", "sim-300-200", "--wait", "--json", "--socket", sock], capture_output=True, text=True)
        mid = json.loads(p.stdout)["measurement"]["id"] if p.stdout.strip().startswith("{") else None
        entries = []
        deadline = time.time() + 5
        while time.time() < deadline:
            try:
                entries.append(parse_entry(js.recv(65536)))
            except socket.timeout:
                if any(e.get("PMD_FAULT") for e in entries):
                    break
    finally:
        stop(proc, err)
        js.close()
    print("%d journal entries" % len(entries))
    faults = [e for e in entries if e.get("PMD_FAULT") == "101"]
    check(len(faults) == 1, "one entry carries PMD_FAULT=101: %s" % faults)
    if faults:
        e = faults[0]
        check(e.get("PRIORITY") == "4" and e.get("PMD_COMPONENT") == "controller" and e.get("SYSLOG_IDENTIFIER") == "pmdd",
              "as a warning of the controller, identified as pmdd: %s" % e)
        check("door_open" in e.get("MESSAGE", ""), "its message names the fault: " + e.get("MESSAGE", ""))
        check(mid is None or e.get("PMD_MEASUREMENT") == str(mid), "and the measurement: %s (%s)" % (e.get("PMD_MEASUREMENT"), mid))
    ready = [e for e in entries if "pmdd ready" in e.get("MESSAGE", "")]
    check(len(ready) == 1 and ready[0].get("PRIORITY") == "6" and ready[0].get("PMD_COMPONENT") == "daemon",
          "'pmdd ready' is an info entry of the daemon: %s" % ready)
    with open(stderr_path) as f:
        text = f.read()
    check("door_open" not in text and "pmdd ready" not in text, "nothing of it on stderr: %r" % text[-500:])


def stderr_levels():
    work = tempfile.mkdtemp(prefix="pmdd-log-", dir="/tmp")
    proc, err, stderr_path = start(work, door_open_config({"log": {"level": "warn", "components": {"controller": "info"}}}))
    sock = os.path.join(work, "state", "pmdd.sock")
    try:
        wait_up(sock, proc)
        subprocess.run([PMDCTL, "measure", "--wafer-id", "sim-300-200", "--wait", "--socket", sock], capture_output=True)
    finally:
        stop(proc, err)
    with open(stderr_path) as f:
        text = f.read()
    check("[controller]" in text and "door_open" in text, "the controller's fault on stderr, with its component: %r" % text[-600:])
    check("pmdd ready" not in text, "the daemon at warn leaves out its info lines")


def bad_configs():
    work = tempfile.mkdtemp(prefix="pmdd-log-bad-", dir="/tmp")
    for log, field in (({"level": "loud"}, "log.level"), ({"components": {"gui": "info"}}, "log.components.gui"),
                       ({"target": "syslog"}, "log.target"), ({"colour": True}, "log.colour")):
        path = os.path.join(work, "config.json")
        with open(path, "w") as f:
            json.dump({"plc": False, "api": {"tcp": ""}, "log": log}, f)
        p = subprocess.run([PMDD, "--config", path, "--state-dir", os.path.join(work, "state")], capture_output=True, text=True, timeout=30)
        check(p.returncode == 2 and field in p.stderr, "pmdd refuses %s naming %s: %d %s" % (log, field, p.returncode, p.stderr.strip()))
        p = subprocess.run([PMDD, "--check-config", path], capture_output=True, text=True, timeout=30)
        check(p.returncode != 0 and field in (p.stdout + p.stderr), "--check-config names %s: %s" % (field, (p.stdout + p.stderr).strip()))


if os.geteuid() != 0:
    print("needs root (a mount namespace for /run/systemd/journal)")
    sys.exit(1)
journal()
stderr_levels()
bad_configs()
CHECKS.finish()
