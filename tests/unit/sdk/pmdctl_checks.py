"""What check_pmdctl.py and check_pmdctl_tls.py share: the pmdctl and pmdd
binaries from the command line, a list of failed checks, pmdctl run as a
process, and a pmdd of its own started with a config and stopped by SIGTERM.

    CHECKS = Checks(sys.argv)      PMDCTL PMDD (PMD_SDK_TEST_PMDD overrides PMDD)
"""
import os
import signal
import subprocess
import tempfile


class Checks:
    def __init__(self, argv):
        self.pmdctl = argv[1]
        self.pmdd_binary = os.environ.get("PMD_SDK_TEST_PMDD") or argv[2]
        self.failures = []

    def check(self, cond, what):
        if not cond:
            self.failures.append(what)
            print("FAIL:", what, flush=True)

    def run(self, *args, env=None, timeout=240):
        p = subprocess.run([self.pmdctl, *args], capture_output=True, text=True, timeout=timeout, env=env)
        print("$ pmdctl", " ".join(args), "->", p.returncode, flush=True)
        return p


class Pmdd:
    """pmdd with `config_text` as its config, in a scratch directory under
    /tmp: `work`, `state` (its state directory), `log_path`."""

    def __init__(self, checks, config_text, prefix):
        self.checks = checks
        self.work = tempfile.mkdtemp(prefix=prefix, dir="/tmp")
        self.state = os.path.join(self.work, "state")
        self.config = os.path.join(self.work, "config.json")
        with open(self.config, "w") as f:
            f.write(config_text)
        self.log_path = os.path.join(self.work, "pmdd.log")
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen([checks.pmdd_binary, "--config", self.config, "--state-dir", self.state],
                                     stdout=self._log, stderr=subprocess.STDOUT)

    def stop(self, expect_clean=True):
        """SIGTERM; with expect_clean, a check that it ended with 0 in time."""
        self.proc.send_signal(signal.SIGTERM)
        try:
            rc = self.proc.wait(timeout=15)
            if expect_clean:
                self.checks.check(rc == 0, "pmdd ended on SIGTERM with 0, got %s" % rc)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.checks.check(not expect_clean, "pmdd ended on SIGTERM")
        self._log.close()

    def log_tail(self, n=4000):
        with open(self.log_path) as f:
            return f.read()[-n:]
