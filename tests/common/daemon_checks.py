"""What the Python checks of a pmdd process share (tests/install,
tests/bench/memory): a list of failed checks, printed as they happen, and
pmdd started in a scratch directory and stopped the way systemd stops it.

    sys.path.insert(0, <tests/common>); from daemon_checks import Checks, launch_pmdd, stop_pmdd
"""
import json
import os
import signal
import subprocess
import sys


class Checks:
    def __init__(self):
        self.failures = []

    def check(self, cond, what):
        print(("ok:   " if cond else "FAIL: ") + what, flush=True)
        if not cond:
            self.failures.append(what)

    def finish(self):
        """Exits 1 when a check failed."""
        if self.failures:
            print("\n%d failed" % len(self.failures))
            sys.exit(1)


def launch_pmdd(pmdd, work, config, wrap=()):
    """pmdd started on `config` (a dict, written as WORK/config.json) with
    its state directory WORK/state and its stdout and stderr in
    WORK/pmdd.log, through the command line `wrap` when given (pmdd's own is
    appended to it): (the process, the open log file)."""
    path = os.path.join(work, "config.json")
    with open(path, "w") as f:
        json.dump(config, f)
    log = open(os.path.join(work, "pmdd.log"), "w")
    cmd = list(wrap) + [pmdd, "--config", path, "--state-dir", os.path.join(work, "state")]
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), log


def stop_pmdd(proc, timeout=30):
    """SIGTERM, then a kill after `timeout` s; pmdd's exit code, or None if killed."""
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None
