"""pmdd under systemd, with this test as the service manager
(docs/packaging.md "The unit"): the datagram socket of NOTIFY_SOCKET and
WATCHDOG_USEC, as systemd gives a Type=notify unit with WatchdogSec.

- READY=1 comes first, and only once pmdd serves: at the moment it
  arrives, the API's socket answers.
- WATCHDOG=1 comes at least every WATCHDOG_USEC/2 while the controller
  answers, and stops when its control thread is wedged (the test hook
  PMDD_TEST_HOOKS=wedge: SIGUSR2 takes the controller's lock for good),
  which is when systemd would restart the service.
- SIGTERM: STOPPING=1, then exit 0 within the unit's TimeoutStopSec (60 s),
  also during a capture and during the processing, where the measurement
  ends aborted with 602 (aborted_by_shutdown), the store consistent (no
  record left running, no partial result) and the tool measures again
  after a restart.
"""

import json
import os
import signal
import socket
import subprocess
import threading
import time

import pytest

import pmd
from test_sdk import MEASURE_TIMEOUT_S, WAFER

WATCHDOG_USEC = 600000         # pings expected every 0.2 s (pmdd feeds at a third)
TIMEOUT_STOP_S = 60            # the unit's TimeoutStopSec
START_TIMEOUT_S = 60


class ServiceManager:
    """The NOTIFY_SOCKET end: every datagram pmdd sends, with its time."""

    def __init__(self, path):
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.settimeout(0.1)
        self.messages = []          # (monotonic time, text)
        self.lock = threading.Lock()
        self.running = True
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        while self.running:
            try:
                data = self.sock.recv(4096)
            except socket.timeout:
                continue
            with self.lock:
                self.messages.append((time.monotonic(), data.decode()))

    def seen(self, text):
        with self.lock:
            return [t for t, m in self.messages if text in m.split("\n")]

    def first(self):
        with self.lock:
            return self.messages[0][1] if self.messages else None

    def wait_for(self, text, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.seen(text):
                return self.seen(text)[0]
            time.sleep(0.01)
        return None

    def close(self):
        self.running = False
        self.thread.join(timeout=5)
        self.sock.close()


class Service:
    """pmdd started as systemd starts the unit, on a state directory of its own."""

    def __init__(self, tmp_path, name, hooks=None):
        binary = os.environ.get("PMD_PMDD")
        if not binary:
            pytest.fail("PMD_PMDD is not set: it names the pmdd binary this test starts")
        self.root = tmp_path / name
        self.state = self.root / "state"
        self.state.mkdir(parents=True, exist_ok=True)
        self.config = self.root / "config.json"
        self.config.write_text(json.dumps({"plc": False, "api": {"tcp": ""}}))
        self.socket = str(self.state / "pmdd.sock")
        self.log = self.root / "pmdd.log"
        self.binary = binary
        self.hooks = hooks
        self.manager = None
        self.process = None

    def start(self):
        notify = str(self.root / f"notify-{time.monotonic_ns()}.sock")
        self.manager = ServiceManager(notify)
        env = dict(os.environ, NOTIFY_SOCKET=notify, WATCHDOG_USEC=str(WATCHDOG_USEC))
        env.pop("WATCHDOG_PID", None)
        if self.hooks:
            env["PMDD_TEST_HOOKS"] = self.hooks
        with open(self.log, "ab") as log:
            self.process = subprocess.Popen([self.binary, "--config", str(self.config), "--state-dir", str(self.state)],
                                            env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        ready = self.manager.wait_for("READY=1", START_TIMEOUT_S)
        if ready is None:
            self.kill()
            pytest.fail(f"no READY=1 within {START_TIMEOUT_S} s:\n{self.log_tail()}")
        return ready

    def client(self, role="operator"):
        return pmd.Client("unix:" + self.socket, token_file=str(self.state / "tokens"), role=role)

    def terminate(self):
        """SIGTERM; the exit code and the seconds it took."""
        t0 = time.monotonic()
        self.process.send_signal(signal.SIGTERM)
        try:
            code = self.process.wait(timeout=TIMEOUT_STOP_S)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail(f"pmdd did not stop within TimeoutStopSec={TIMEOUT_STOP_S} s:\n{self.log_tail()}")
        return code, time.monotonic() - t0

    def kill(self):
        if self.process and self.process.poll() is None:
            self.process.kill()
            self.process.wait()

    def close(self):
        self.kill()
        if self.manager:
            self.manager.close()

    def log_tail(self, lines=40):
        try:
            return "".join(open(self.log, errors="replace").readlines()[-lines:])
        except OSError:
            return "(no log)"


@pytest.fixture
def service(tmp_path):
    made = []

    def make(name, hooks=None):
        s = Service(tmp_path, name, hooks)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def test_ready_once_serving_watchdog_while_answering_stopping_on_sigterm(service):
    s = service("plain")
    s.start()
    # READY first, and the API answers at once: it was open before READY.
    assert s.manager.first() == "READY=1", s.manager.messages
    with pmd.Client("unix:" + s.socket) as c:
        assert c.info(timeout=2).product == "pmdd"
    # Watchdog pings while the controller answers.
    time.sleep(2.0)
    pings = s.manager.seen("WATCHDOG=1")
    assert len(pings) >= 6, f"{len(pings)} pings in 2 s with WATCHDOG_USEC={WATCHDOG_USEC}"
    gaps = [b - a for a, b in zip(pings, pings[1:])]
    assert max(gaps) <= WATCHDOG_USEC / 2e6, f"a gap of {max(gaps):.3f} s between pings"
    code, took = s.terminate()
    assert code == 0, s.log_tail()
    assert s.manager.seen("STOPPING=1"), s.manager.messages[-5:]
    assert took < TIMEOUT_STOP_S


def test_no_watchdog_once_the_control_thread_is_wedged(service):
    s = service("wedged", hooks="wedge")
    s.start()
    time.sleep(1.0)
    assert len(s.manager.seen("WATCHDOG=1")) >= 3, "no pings before the wedge"
    s.process.send_signal(signal.SIGUSR2)
    time.sleep(0.5)  # a ping already on its way may still come
    before = len(s.manager.seen("WATCHDOG=1"))
    time.sleep(2 * WATCHDOG_USEC / 1e6)
    after = len(s.manager.seen("WATCHDOG=1"))
    assert after == before, f"{after - before} pings while the controller is wedged: systemd would not restart it"
    assert s.process.poll() is None, "a wedged pmdd should still be running (systemd kills it)"


def test_without_the_hook_sigusr2_does_not_wedge(service):
    """The hook is off unless PMDD_TEST_HOOKS names it: SIGUSR2 then ends
    pmdd as the default action does, and wedges nothing."""
    s = service("nohook")
    s.start()
    s.process.send_signal(signal.SIGUSR2)
    assert s.process.wait(timeout=10) == -signal.SIGUSR2


def wait_state(client, names, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        st = pmd.tool_state_name(client.status().state)
        if st in names:
            return st
        time.sleep(0.02)
    return None


@pytest.mark.parametrize("phase", ["capturing", "processing"])
def test_sigterm_during_a_measurement_aborts_it_safely_and_exits_0(service, phase):
    s = service("term-" + phase)
    s.start()
    with s.client() as c:
        m = c.measurements.start(WAFER, kind="pre", lot="SYSTEMD", slot=1)
        st = wait_state(c, {phase}, MEASURE_TIMEOUT_S)
        assert st == phase, f"the tool never reached {phase}:\n{s.log_tail()}"
    code, took = s.terminate()
    assert code == 0, f"exit {code} on SIGTERM while {phase}:\n{s.log_tail()}"
    assert took < TIMEOUT_STOP_S
    assert s.manager.seen("STOPPING=1")
    log = s.log_tail(200)
    assert "safe" in log.lower() or "aborted" in log.lower(), log

    # Restarted on the same state: the measurement is aborted with 602, no
    # record runs, no partial result is left, and the tool measures again.
    s.manager.close()
    s.start()
    with s.client() as c:
        r = c.measurements.get(m.id)
        assert pmd.state_name(r.state) == "aborted", r
        assert r.error_code == 602 and r.error_name == "aborted_by_shutdown", r
        assert all(pmd.state_name(x.state) != "running" for x in c.measurements.list())
        results = os.path.join(s.state, "results")
        assert not os.path.exists(os.path.join(results, str(m.id))), "an aborted measurement left a result"
        assert all(n.isdigit() for n in os.listdir(results)), os.listdir(results)
        again = c.measurements.measure(WAFER, kind="pre", lot="SYSTEMD", slot=2, timeout=MEASURE_TIMEOUT_S)
        assert pmd.state_name(again.state) == "done", again
    code, _ = s.terminate()
    assert code == 0
