#!/usr/bin/python3
"""The pmdd binary's own fault paths, driven from outside with pmdctl.

Full disk: pmdd runs in a mount namespace of its own (unshare -m) with its
state directory on a 64 MB tmpfs. After a pre is stored, a filler file
(written through /proc/PID/root, the daemon's view of the file system)
leaves too little room for the post: the post fails with 502 disk_full,
the pre's files are byte for byte as they were, the failed post left no
result directory, and pmdd goes on serving; once the filler is gone the
post is done.

Out of memory: a pmdd whose address space is then limited (prlimit on the
running process) to a little more than it uses, at several margins, fails
each measurement that runs out with 604 out_of_memory (whether the tracing,
the decode or the factorization ran out), never another code; it goes on
serving, and with the limit lifted the next measurement is done.

    check_pmdd_faults.py PMDCTL PMDD       (needs root: mount namespaces)
"""
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "common"))
from daemon_checks import Checks, launch_pmdd, stop_pmdd  # noqa: E402

PMDCTL, PMDD = sys.argv[1], sys.argv[2]
CHECKS = Checks()
check = CHECKS.check


class Daemon:
    def __init__(self, name, state_mb=None):
        self.work = tempfile.mkdtemp(prefix="pmdd-faults-%s-" % name, dir="/tmp")
        self.state = os.path.join(self.work, "state")
        os.mkdir(self.state)
        self.sock = os.path.join(self.work, "pmdd.sock")  # outside the tmpfs: pmdctl must reach it
        wrap = ["unshare", "-m", "sh", "-c", 'mount -t tmpfs -o size=%dm pmd-state "$0" && exec "$@"' % state_mb, self.state] if state_mb else []
        self.proc, self.log = launch_pmdd(PMDD, self.work, {"plc": False, "api": {"tcp": "", "unix_socket": self.sock}}, wrap)
        deadline = time.time() + 60
        while self.ctl("status").returncode != 0:
            if self.proc.poll() is not None or time.time() > deadline:
                raise RuntimeError("pmdd did not come up: " + open(self.log.name).read()[-2000:])
            time.sleep(0.3)

    def inside(self, *parts):
        """A path in the daemon's view of the file system."""
        return os.path.join("/proc/%d/root" % self.proc.pid, self.state.lstrip("/"), *parts)

    def ctl(self, *args, timeout=240):
        tokens = self.inside("tokens")
        try:
            return subprocess.run([PMDCTL, *args, "--socket", self.sock, "--token-file", tokens], capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            # A measurement that never ends is a failure to show, not a test
            # that hangs until CTest kills it: what pmdd's threads were doing.
            alive = self.proc.poll() is None
            threads = []
            if alive:
                for tid in os.listdir("/proc/%d/task" % self.proc.pid):
                    try:
                        with open("/proc/%d/task/%s/stat" % (self.proc.pid, tid)) as f:
                            stat = f.read()
                        with open("/proc/%d/task/%s/wchan" % (self.proc.pid, tid)) as f:
                            wchan = f.read()
                        threads.append("%s %s %s" % (tid, stat[stat.rfind(")") + 2], wchan))
                    except OSError:
                        pass
            raise RuntimeError("pmdctl %s did not end within %d s; pmdd %s; threads: %s; log: %s" %
                               (" ".join(args), timeout, "alive" if alive else "gone (%s)" % self.proc.returncode,
                                ", ".join(threads), open(self.log.name).read()[-3000:]))

    def newest_id(self):
        q = self.ctl("results", "list", "--limit", "1", "--json")
        try:
            found = json.loads(q.stdout)["measurements"]
            return found[0]["id"] if found else 0, found[0] if found else None
        except (ValueError, KeyError):
            return None, None

    def measure(self, kind):
        before, _ = self.newest_id()
        p = self.ctl("measure", "--wafer-id", "sim-300-200", "--kind", kind, "--wait", "--json")
        try:
            return json.loads(p.stdout)["measurement"]
        except (ValueError, KeyError):
            pass
        # Under an address-space limit the API itself may find no thread to
        # follow the measurement with ("Server Threadpool Exhausted",
        # RESOURCE_EXHAUSTED): what is checked is the measurement, so its
        # record is read (a unary call, asked again until one is answered
        # and the measurement has ended). A start the API refused leaves no
        # newer record: that fails below.
        if "RESOURCE_EXHAUSTED" not in p.stdout:
            raise RuntimeError("measure %s: %d %s %s%s" % (kind, p.returncode, p.stdout[-500:], p.stderr[-500:], self.if_gone()))
        deadline = time.time() + 240
        while time.time() < deadline:
            newest, last = self.newest_id()
            if newest is not None and before is not None and newest > before and last["state"] != "running":
                return last
            time.sleep(0.5)
        raise RuntimeError("measure %s: no record after %s" % (kind, p.stdout[-500:]))

    def if_gone(self):
        """pmdd's exit and the end of its log when it is no longer running
        (a crash is shown with what pmdd said before it), else ""."""
        if self.proc.poll() is None:
            return ""
        self.log.flush()
        return "; pmdd gone (%s), its log ends:\n%s" % (self.proc.returncode, open(self.log.name).read()[-3000:])

    def stop(self):
        rc = stop_pmdd(self.proc)
        check(rc == 0, "pmdd ended on SIGTERM with 0 (%s)%s" % (rc, self.if_gone() if rc != 0 else ""))
        self.log.close()
        shutil.rmtree(self.work, ignore_errors=True)


def digests(directory):
    out = {}
    for root, _, files in os.walk(directory):
        for name in files:
            path = os.path.join(root, name)
            with open(path, "rb") as f:
                out[os.path.relpath(path, directory)] = hashlib.sha256(f.read()).hexdigest()
    return out


def disk_full():
    d = Daemon("disk", state_mb=64)
    try:
        pre = d.measure("pre")
        check(pre["state"] == "done", "the pre is stored on the 64 MB state directory")
        pre_dir = d.inside("results", str(pre["id"]))
        before = digests(pre_dir)
        free = shutil.disk_usage(d.inside()).free
        filler = d.inside("filler")
        with open(filler, "wb") as f:
            f.write(b"\0" * max(0, free - 6 * 2**20))  # 6 MB left: less than a result
        post = d.measure("post")
        check(post["state"] == "failed" and post["error_code"] == 502 and post["error_name"] == "disk_full",
              "the post fails with 502 disk_full: %s %s %s" % (post["state"], post["error_code"], post["error_message"]))
        check(post["error_message"].count("no space left on device") == 1 and "No space left on device" in post["error_message"],
              "its message says why, once, naming the file: " + post["error_message"])
        check(digests(pre_dir) == before, "the pre's %d files are as they were" % len(before))
        check(not os.path.exists(d.inside("results", str(post["id"]))), "the failed post left no result directory")
        check(d.ctl("status").returncode == 0, "pmdd still answers")
        d.ctl("reset")
        os.remove(filler)
        again = d.measure("post")
        check(again["state"] == "done" and abs(again["stress_mean_mpa"] - 200.0) < 1.0,
              "with the space freed the post is done: %s %s" % (again["state"], again.get("stress_mean_mpa")))
        listed = json.loads(d.ctl("results", "list", "--json").stdout)["measurements"]
        states = sorted((m["id"], m["state"]) for m in listed)
        check(states == [(pre["id"], "done"), (post["id"], "failed"), (again["id"], "done")], "the index lists all three: %s" % states)
    finally:
        d.stop()


def out_of_memory():
    d = Daemon("oom")
    try:
        outcomes = []
        for margin_mb in (150, 300, 600, 900):
            with open("/proc/%d/status" % d.proc.pid) as f:
                size = next(int(l.split()[1]) * 1024 for l in f if l.startswith("VmSize:"))
            resource.prlimit(d.proc.pid, resource.RLIMIT_AS, (size + margin_mb * 2**20, resource.RLIM_INFINITY))
            m = d.measure("pre")
            resource.prlimit(d.proc.pid, resource.RLIMIT_AS, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
            outcomes.append((margin_mb, m["state"], m["error_code"], m["error_message"]))
            print("address space %d MB over its size: %s %s %s" % (margin_mb, m["state"], m["error_code"], m["error_message"]), flush=True)
            check(m["state"] == "done" or (m["state"] == "failed" and m["error_code"] == 604),
                  "%d MB: done, or 604 out_of_memory (%s %s)" % (margin_mb, m["error_code"], m["error_message"]))
            check(d.ctl("status").returncode == 0, "%d MB: pmdd still answers" % margin_mb)
            d.ctl("reset")
        check(any(o[2] == 604 for o in outcomes), "at least one margin ran out of memory")
        m = d.measure("pre")
        check(m["state"] == "done", "with the limit lifted a measurement is done")
    finally:
        d.stop()


if os.geteuid() != 0:
    print("needs root (a mount namespace for the tmpfs)")
    sys.exit(1)
disk_full()
out_of_memory()
CHECKS.finish()
