"""scripts/check-architecture.py can fail: on a small planted tree (two
rooms and a table) it passes while the code keeps the table, fails on a
forbidden #include and on a forbidden CMake link, each named with its file,
and fails on a debt the code no longer makes."""
import pathlib
import subprocess
import sys
import tempfile

SCRIPT = pathlib.Path(sys.argv[1])

TABLE = """# planted
## Rooms

| room | paths | owns |
|---|---|---|
| low | firmware/low | |
| high | firmware/high | |
| side | firmware/side | |

## Arrows

| from | to | note |
|---|---|---|
| high | low | |
{debt}
"""


def tree(root, table_debt="", high_includes=("low/a.hpp",), links=""):
    (root / "docs").mkdir(parents=True, exist_ok=True)
    (root / "docs" / "architecture.md").write_text(TABLE.format(debt=table_debt))
    for room in ("low", "high", "side"):
        (root / "firmware" / room).mkdir(parents=True, exist_ok=True)
    (root / "firmware/low/a.hpp").write_text("#pragma once\n")
    (root / "firmware/low/a.cpp").write_text('#include "low/a.hpp"\n')
    (root / "firmware/side/s.hpp").write_text("#pragma once\n")
    (root / "firmware/side/s.cpp").write_text('#include "side/s.hpp"\n')
    (root / "firmware/high/h.cpp").write_text("".join(f'#include "{i}"\n' for i in high_includes) + "#include <vector>\n")
    (root / "firmware/low/CMakeLists.txt").write_text("add_library(low STATIC a.cpp)\n")
    (root / "firmware/side/CMakeLists.txt").write_text("add_library(side STATIC s.cpp)\n")
    (root / "firmware/high/CMakeLists.txt").write_text("add_library(high STATIC h.cpp)\ntarget_link_libraries(high PUBLIC low " + links + ")\n")


def run(root):
    return subprocess.run([sys.executable, str(SCRIPT), "--root", str(root)], capture_output=True, text=True)


with tempfile.TemporaryDirectory() as d:
    root = pathlib.Path(d) / "ok"
    tree(root)
    r = run(root)
    assert r.returncode == 0, r.stdout + r.stderr
    # A forbidden include: low must not use high.
    (root / "firmware/low/b.cpp").write_text('#include "high/h.cpp"\n')
    r = run(root)
    assert r.returncode == 1 and "firmware/low/b.cpp:1: low -> high" in r.stdout, r.stdout
    # A forbidden link: high -> side is not an arrow.
    root = pathlib.Path(d) / "link"
    tree(root, links="side")
    r = run(root)
    assert r.returncode == 1 and "high links side: high -> side" in r.stdout, r.stdout
    # The same arrow listed as a debt passes; a debt no longer made fails.
    tree(root, table_debt="| high | side | debt: planted |", links="side")
    assert run(root).returncode == 0
    tree(root, table_debt="| high | side | debt: planted |")
    r = run(root)
    assert r.returncode == 1 and "high -> side is listed as a debt but no longer made" in r.stdout, r.stdout
print("ok")
