"""The Python SDK over TLS (docs/api.md "TLS"): pmdd on 127.0.0.1 port 0
with "tls": true; a client pinned to the tool's cert.pem calls GetInfo
(capability tls) and GetStatus with a token; one pinned by the fingerprint
pmdd logged does too; a wrong fingerprint is refused before any call.
"""

import os
import re
import signal
import subprocess
import time

import grpc
import pytest

import pmd
from pmd import tls

START_TIMEOUT_S = 30


@pytest.fixture
def tls_pmdd(tmp_path):
    binary = os.environ.get("PMD_PMDD")
    assert binary, "PMD_PMDD names the pmdd binary (CTest sets it)"
    config = tmp_path / "config.json"
    config.write_text('{"plc": false, "api": {"tcp": "127.0.0.1:0", "tls": true}}')
    state, log_path = tmp_path / "state", tmp_path / "pmdd.log"
    with open(log_path, "wb") as log:
        process = subprocess.Popen([binary, "--config", str(config), "--state-dir", str(state)], stdout=log,
                                   stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            text = log_path.read_text(errors="replace")
            port = re.search(r"API on 127\.0\.0\.1:0 \(port (\d+), TLS\)", text)
            fp = re.search(r"SHA256 ((?:[0-9A-F]{2}:){31}[0-9A-F]{2})", text)
            if port and fp and "pmdd ready" in text:
                break
            if process.poll() is not None or time.monotonic() > deadline:
                pytest.fail("pmdd did not start with TLS:\n" + text)
            time.sleep(0.1)
        yield {"target": f"127.0.0.1:{port.group(1)}", "fingerprint": fp.group(1), "cert": str(state / "tls" / "cert.pem"),
               "tokens": str(state / "tokens")}
    finally:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def test_pinned_clients_talk_over_tls_and_a_wrong_pin_is_refused(tls_pmdd):
    d = tls_pmdd
    with pmd.Client(d["target"], token_file=d["tokens"], role="viewer", tls_cert=d["cert"]) as c:
        assert "tls" in c.info().capabilities
        c.status()

    with pmd.Client(d["target"], token_file=d["tokens"], role="viewer", tls_fingerprint="SHA256:" + d["fingerprint"]) as c:
        c.status()

    wrong = ("00" if not d["fingerprint"].startswith("00") else "11") + d["fingerprint"][2:]
    with pytest.raises(pmd.PmdError) as e:
        pmd.Client(d["target"], token_file=d["tokens"], tls_fingerprint=wrong)
    assert e.value.code == grpc.StatusCode.UNAUTHENTICATED and e.value.field == "tls_fingerprint"

    with pytest.raises(pmd.PmdError) as e:
        pmd.Client(d["target"], tls_fingerprint="SHA256:AB")
    assert e.value.field == "tls_fingerprint"
    assert tls.normalize_fingerprint("sha256 Fingerprint=" + d["fingerprint"]) == d["fingerprint"].replace(":", "").lower()

    # Without TLS the listener answers nothing.
    with pmd.Client(d["target"], token_file=d["tokens"], timeout=2) as c:
        with pytest.raises(pmd.PmdError) as e:
            c.info(timeout=2)
        assert e.value.code in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED)
