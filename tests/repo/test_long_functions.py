"""scripts/long-functions.py finds what it must and only that: a planted
90-line function (with a wrapped signature, a lambda and braces in strings
and comments) is reported with its length, an 80-line one is not, and the
exit code says so."""
import pathlib
import subprocess
import sys
import tempfile

SCRIPT = pathlib.Path(sys.argv[1])


def run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True)


def body(n):
    # n lines in all: signature line, n - 2 statements, closing brace.
    return "\n".join([f"  x += {k};  // }} not a brace" for k in range(n - 2)])


with tempfile.TemporaryDirectory() as d:
    root = pathlib.Path(d)
    (root / "a.cpp").write_text(
        "namespace ns {\n"
        "int long_one(int a,\n"
        "             int b) {\n" + body(89) + "\n  auto f = [&] { return \"{\"; };\n}\n"
        "int short_one(int a) {\n" + body(80) + "\n}\n"
        "struct S {\n  int m(int) const {\n    return 1;\n  }\n};\n"
        "}  // namespace ns\n")
    r = run("--max", "80", d)
    assert r.returncode == 1, r
    lines = [l for l in r.stdout.splitlines() if ".cpp:" in l]
    assert len(lines) == 1, r.stdout
    assert "long_one: 91 lines" in lines[0] and "a.cpp:2:" in lines[0], lines[0]
    r = run("--max", "91", d)
    assert r.returncode == 0 and "0 function(s)" in r.stdout, r
print("ok")
