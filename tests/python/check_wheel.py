"""CTest sdk_python_wheel: the pmd wheel installed as a vendor installs it
(sdk/python/README.md "Installed"), with no network, then used against a live
pmdd through its Unix socket with no token given.

    check_wheel.py WHEEL PMDD

- A venv with Debian's packages visible (--system-site-packages): `pip
  install --no-index WHEEL` resolves grpcio, protobuf and numpy from them,
  and `import pmd` there comes from the venv, not from this source tree.
- A bare venv (no system packages, no `wheel` module): the wheel installs
  with --no-deps (a vendor brings their own grpcio), and without it pip
  names the missing dependency instead of failing with "invalid command
  'bdist_wheel'" as a source install did.
- In the first venv, pmd.Client("unix:<state>/pmdd.sock") finds the tokens
  file beside the socket (as pmdctl does): status and a recipe listing work;
  a socket whose directory has no tokens file answers UNAUTHENTICATED saying
  so, and asking for a role there raises at once, naming token_file.
"""

import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "common"))
from daemon_checks import Checks, launch_pmdd, stop_pmdd  # noqa: E402

WHEEL, PMDD = sys.argv[1], sys.argv[2]
CHECKS = Checks()


def check(cond, what, output=""):
    """A check; what the command printed follows a failed one."""
    CHECKS.check(cond, what)
    if not cond and output:
        print(output)

PYTHON = "/usr/bin/python3"


def run(cmd, **kw):
    """(exit code, stdout+stderr) of cmd, with no PYTHONPATH from CTest."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PMD_PROTOCOL_PYTHON_DIR")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    env["PIP_NO_INDEX"] = "1"  # no network: nothing may be downloaded
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd="/", **kw)
    return p.returncode, p.stdout


# What the venv's python runs against the live pmdd (argv: socket, bare socket).
SESSION = r'''
import os, sys
import grpc, pmd
sock, bare = sys.argv[1], sys.argv[2]
print("from=" + os.path.dirname(pmd.__file__))
with pmd.Client("unix:" + sock) as tool:
    print("role=" + str(tool.role))
    print("state=" + pmd.tool_state_name(tool.status().state))
    print("recipes=%d" % len(tool.recipes.list()))
with pmd.Client("unix:" + bare) as tool:
    print("bare_info=%d" % tool.info().api_major)
    try:
        tool.status()
        print("bare=answered")
    except pmd.PmdError as e:
        print("bare=" + e.code_name + " " + str(e))
try:
    pmd.Client("unix:" + bare, role="operator")
    print("bare_role=accepted")
except pmd.PmdError as e:
    print("bare_role=" + e.code_name + " " + e.field)
'''


def main():
    check(os.path.isfile(WHEEL), "the wheel was built: " + WHEEL)
    with tempfile.TemporaryDirectory(prefix="pmd-wheel-") as work:
        system_venv = os.path.join(work, "venv-system")
        bare_venv = os.path.join(work, "venv-bare")
        code, out = run([PYTHON, "-m", "venv", "--system-site-packages", system_venv])
        check(code == 0, "venv with the system's packages made", out)
        code, out = run([os.path.join(system_venv, "bin", "pip"), "install", WHEEL])
        check(code == 0, "pip install --no-index of the wheel, dependencies from Debian's packages", out[-1500:])

        code, out = run([PYTHON, "-m", "venv", bare_venv])
        check(code == 0, "bare venv made", out)
        bare_python = os.path.join(bare_venv, "bin", "python")
        code, out = run([bare_python, "-c", "import wheel"])
        check(code != 0, "the bare venv has no `wheel` module")
        code, out = run([os.path.join(bare_venv, "bin", "pip"), "install", WHEEL])
        check(code != 0 and "grpcio" in out, "without its dependencies pip names grpcio", out[-600:])
        check("bdist_wheel" not in out, "and says nothing of bdist_wheel")
        code, out = run([os.path.join(bare_venv, "bin", "pip"), "install", "--no-deps", WHEEL])
        check(code == 0, "the bare venv takes the wheel with --no-deps", out[-1500:])
        code, out = run([bare_python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"])
        stubs = os.path.join(out.strip(), "pmd", "v1", "tool_pb2.py")
        check(code == 0 and stubs.startswith(bare_venv) and os.path.isfile(stubs), "pmd.v1 is inside the bare venv: " + stubs)

        state = os.path.join(work, "state")
        sock = os.path.join(state, "pmdd.sock")
        proc, log = launch_pmdd(PMDD, work, {"plc": False, "api": {"tcp": "", "unix_socket": sock}})
        try:
            deadline = time.time() + 60
            while not (os.path.exists(sock) and os.path.exists(os.path.join(state, "tokens"))):
                if proc.poll() is not None or time.time() > deadline:
                    raise RuntimeError("pmdd did not come up: " + open(log.name).read()[-2000:])
                time.sleep(0.2)
            elsewhere = os.path.join(work, "elsewhere")
            os.mkdir(elsewhere)
            bare_sock = os.path.join(elsewhere, "pmdd.sock")
            os.symlink(sock, bare_sock)  # the same daemon, with no tokens file beside it
            code, out = run([os.path.join(system_venv, "bin", "python"), "-c", SESSION, sock, bare_sock], timeout=120)
            print(out)
            lines = dict(line.split("=", 1) for line in out.splitlines() if "=" in line)
            check(code == 0, "the session ran in the venv")
            check(lines.get("from", "").startswith(system_venv), "pmd imported from the venv")
            check(lines.get("role") == "admin", "the tokens file beside the socket was found (highest role: admin)")
            check(lines.get("state") in ("idle", "ready"), "status answered: " + lines.get("state", "?"))
            check("recipes" in lines, "the recipes listed")
            check(lines.get("bare_info") == "1", "without tokens GetInfo still answers")
            bare = lines.get("bare", "")
            check(bare.startswith("UNAUTHENTICATED") and "no token" in bare and "tokens" in bare,
                  "without tokens: UNAUTHENTICATED, saying no tokens file was found: " + bare)
            check(lines.get("bare_role") == "UNAUTHENTICATED token_file",
                  "a role asked for with no tokens file raises, naming token_file: " + lines.get("bare_role", "?"))
        finally:
            check(stop_pmdd(proc) == 0, "pmdd ends on SIGTERM with 0")
            log.close()
    CHECKS.finish()
    return 0


if __name__ == "__main__":
    sys.exit(main())
