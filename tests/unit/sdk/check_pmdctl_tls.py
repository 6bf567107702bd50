#!/usr/bin/python3
"""pmdctl over TLS (docs/api.md "TLS", docs/pmdctl.md): pmdd on 127.0.0.1
port 0 with "tls": true; `status --tls-cert` and `--tls-fingerprint` work
(the capability tls listed), no pin cannot connect (3), another
certificate cannot connect (3), and --tls-cert without --host is a usage
error (2).

    check_pmdctl_tls.py PMDCTL PMDD      (PMD_SDK_TEST_PMDD overrides PMDD)
"""
import json
import os
import re
import shutil
import subprocess
import sys
import time

from pmdctl_checks import Checks, Pmdd

CHECKS = Checks(sys.argv)
check = CHECKS.check
failures = CHECKS.failures


def run(*args):
    return CHECKS.run(*args, timeout=60)


daemon = Pmdd(CHECKS, '{"plc": false, "api": {"tcp": "127.0.0.1:0", "tls": true}}', "pmdctl-tls-")
work, state, log_path = daemon.work, daemon.state, daemon.log_path
pmdd = daemon.proc
try:
    port, fingerprint = None, None
    deadline = time.time() + 30
    while time.time() < deadline and pmdd.poll() is None and port is None:
        text = open(log_path).read()
        m = re.search(r"API on 127\.0\.0\.1:0 \(port (\d+), TLS\)", text)
        f = re.search(r"SHA256 ((?:[0-9A-F]{2}:){31}[0-9A-F]{2})", text)
        if m and f:
            port, fingerprint = m.group(1), f.group(1)
        time.sleep(0.1)
    check(port is not None, "pmdd logged its TLS port and fingerprint")
    host = ["--host", f"127.0.0.1:{port}", "--token-file", os.path.join(state, "tokens")]
    cert = os.path.join(state, "tls", "cert.pem")

    p = run("status", "--json", *host, "--tls-cert", cert)
    check(p.returncode == 0, "status --tls-cert: " + p.stderr)
    if p.returncode == 0:
        s = json.loads(p.stdout)
        check("tls" in s["info"]["capabilities"], "GetInfo over TLS lists tls: %s" % s["info"]["capabilities"])
        check(s["status"]["state"] in ("idle", "ready"), "status has the state")

    p = run("status", *host, "--tls-fingerprint", "SHA256:" + fingerprint)
    check(p.returncode == 0, "status --tls-fingerprint: " + p.stderr)

    p = run("status", *host, "--timeout", "2")
    check(p.returncode == 3, "no TLS: cannot connect (3), got %d: %s" % (p.returncode, p.stderr))

    other_key, other_cert = os.path.join(work, "other.key"), os.path.join(work, "other.pem")
    subprocess.run(["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes", "-days", "30",
                    "-subj", "/CN=pmdd", "-addext", "subjectAltName=DNS:pmdd", "-keyout", other_key, "-out", other_cert],
                   check=True, capture_output=True)
    p = run("status", *host, "--tls-cert", other_cert, "--timeout", "2")
    check(p.returncode == 3, "another certificate: cannot connect (3), got %d: %s" % (p.returncode, p.stderr))
    check("certificate" in p.stderr, "says why: " + p.stderr)

    p = run("status", "--tls-cert", cert, "--socket", os.path.join(state, "pmdd.sock"))
    check(p.returncode == 2, "--tls-cert without --host: usage (2), got %d" % p.returncode)
finally:
    daemon.stop(expect_clean=False)
    if failures:
        print(open(log_path).read())
    shutil.rmtree(work, ignore_errors=True)

print("%d failures" % len(failures))
sys.exit(1 if failures else 0)
