"""What the Python checks of a pmdd process share (tests/install,
tests/bench/memory): a list of failed checks, printed as they happen, and
pmdd stopped the way systemd stops it.

    sys.path.insert(0, <tests/common>); from daemon_checks import Checks, stop_pmdd
"""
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


def stop_pmdd(proc, timeout=30):
    """SIGTERM, then a kill after `timeout` s; pmdd's exit code, or None if killed."""
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None
