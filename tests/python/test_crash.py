"""pmdd killed with SIGKILL twenty times at points spread over a
measurement (capture, processing, the store's write), restarted each time
on the same state directory (kill -9 of pmdd, twenty times).

After every restart: no record is left "running"; the killed measurement
is "aborted" with the fault 606 interrupted, unless it had become durable
before the kill ("done", and then whole); every done result's maps fetch
with their CRC and equal the stored files; no temporary or partial result
directory is left; a Start sent again with its request id answers the
killed measurement instead of starting another; and the daemon measures
again.
"""

import json
import os
import signal
import time

import pytest

import pmd
from test_sdk import MEASURE_TIMEOUT_S, WAFER, Daemon

# Seconds after the start at which pmdd is killed: on this tool a
# measurement captures for ~5 s, processes for ~6 s and stores in < 1 s
# (slower on a shared CI machine, which only moves the kills earlier in
# it). Dense in the capture, where the hardware is driven, and reaching
# into the processing and the store's write.
KILL_AFTER_S = [0.2, 0.4, 0.7, 1.0, 1.4, 1.8, 2.2, 2.6, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0, 7.0, 8.0, 9.5, 11.0, 12.5]


def check_store(daemon, viewer, killed_id):
    records = viewer.measurements.list()
    assert records, "no records after restart"
    for r in records:
        state = pmd.state_name(r.state)
        assert state != "running", f"measurement {r.id} still running after a restart"
        if state == "aborted":
            assert r.error_code in (606, 601, 602), r
    killed = [r for r in records if r.id == killed_id][0]
    assert pmd.state_name(killed.state) in ("aborted", "done"), killed
    if pmd.state_name(killed.state) == "aborted":
        assert killed.error_code == 606, killed
        assert killed.error_name == "interrupted", killed
    results = os.path.join(daemon.state, "results")
    for name in os.listdir(results):
        assert name.isdigit(), f"left in results/: {name}"
        r = [x for x in records if x.id == int(name)]
        assert r and pmd.state_name(r[0].state) == "done", f"results/{name} belongs to no done measurement"
    return killed


def test_kill_minus_nine_twenty_times(tmp_path):
    binary = os.environ.get("PMD_PMDD")
    if not binary:
        pytest.fail("PMD_PMDD is not set: it names the pmdd binary this test starts")
    state = tmp_path / "state"
    state.mkdir()
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"plc": False, "api": {"tcp": ""}}))
    d = Daemon(binary, str(state), str(tmp_path / "pmdd.log"))
    outcomes = []
    for k, after in enumerate(KILL_AFTER_S):
        d.start(str(config))
        with d.client("operator") as op:
            if k > 0:
                killed = check_store(d, op, outcomes[-1][0])
                outcomes[-1] = (killed.id, pmd.state_name(killed.state))
                # The client whose Start the kill cut off sends it again with
                # its request id: the measurement that start made, not a new one.
                again = op.measurements.start(WAFER, kind="single", lot="CRASH", slot=k - 1, request_id=f"crash-{k - 1}")
                assert again.id == killed.id, f"the retry of crash-{k - 1} after the restart started {again.id}"
            m = op.measurements.start(WAFER, kind="single", lot="CRASH", slot=k, request_id=f"crash-{k}")
            time.sleep(after)
        d.process.send_signal(signal.SIGKILL)
        d.process.wait(timeout=30)
        outcomes.append((m.id, None))
    # The last restart: the store as above, every done result whole, and a
    # measurement from start to end.
    d.start(str(config))
    try:
        with d.client("operator") as op:
            killed = check_store(d, op, outcomes[-1][0])
            outcomes[-1] = (killed.id, pmd.state_name(killed.state))
            done = [i for i, s in outcomes if s == "done"]
            aborted = [i for i, s in outcomes if s == "aborted"]
            assert len(done) + len(aborted) == len(KILL_AFTER_S)
            # Some kills must have hit the capture, and some the processing
            # or later: the spread above is meant to cover the measurement.
            assert len(aborted) >= 5, outcomes
            for mid in done:
                summary = op.measurements.summary(mid)
                assert summary["maps"], mid
                for name in ["height", "slope_x", "mean_curvature"]:
                    assert name in summary["maps"], (mid, name)
                    data = op.measurements.fetch_map_bytes(mid, name).data
                    with open(os.path.join(d.state, "results", str(mid), name + ".tif"), "rb") as f:
                        assert f.read() == data, (mid, name)
            final = op.measurements.measure(WAFER, kind="single", lot="CRASH", slot=99, timeout=MEASURE_TIMEOUT_S)
            assert pmd.state_name(final.state) == "done", f"{final}\n{d.log_tail()}"
            print(f"kills: {len(KILL_AFTER_S)}; aborted {len(aborted)}, done before the kill {len(done)}")
    finally:
        assert d.stop() == 0, d.log_tail()
