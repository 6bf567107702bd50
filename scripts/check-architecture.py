#!/usr/bin/env python3
"""Checks the arrows between the rooms of the repository (docs/architecture.md).

Usage: scripts/check-architecture.py [--root DIR] [--table FILE] [--graph]

Every C++ source under firmware/, host_tools/, sdk/ and protocol/ belongs
to a room (the longest matching path prefix in the table's "Rooms"). Each
of its quoted #includes is resolved against the include roots to the file
it names, and so to a room. An arrow A -> B (A includes B) must be allowed
by the table: listed in "Arrows", or A == B. The CMake side is read too:
each target_link_libraries(<t> ... <pmd_x> ...) between targets whose
sources lie in two rooms is an arrow and is checked the same way.

The table is docs/architecture.md itself: the rows of its "Rooms" and
"Arrows" tables, so the document and the check cannot drift apart. An
arrow the table marks as a debt ("debt" in its last column) is allowed
until removed; the check fails if a debt is no longer needed (so the
table shrinks when the code gets better) or if any other arrow appears.

Exit 0 when the code keeps the table; 1 with one line per violation.
--graph prints every observed arrow (with a file that makes it) and exits 0.
"""
import argparse
import pathlib
import re
import sys

INCLUDE_ROOTS = ["firmware", "host_tools", "sdk/include", "protocol/include", "protocol", "sdk/src", "tests/common"]
SOURCE_DIRS = ["firmware", "host_tools", "sdk", "protocol"]
EXTS = {".cpp", ".hpp", ".h", ".cc"}


def read_table(doc, heading):
    """The rows (lists of cells) of the first table after `heading`."""
    lines = doc.split("\n")
    try:
        start = next(i for i, l in enumerate(lines) if l.strip().lstrip("#").strip() == heading)
    except StopIteration:
        sys.exit(f"check-architecture: no section '{heading}' in the table file")
    rows, in_table = [], False
    for l in lines[start + 1:]:
        if l.startswith("|"):
            cells = [c.strip().strip("`") for c in l.strip().strip("|").split("|")]
            if in_table and not set("".join(cells)) <= set("-: "):
                rows.append(cells)
            in_table = True
        elif in_table:
            break
    return rows[1:] if rows and rows[0][0].lower() in ("room", "from") else rows


def room_of(path, rooms):
    best = None
    for name, prefix in rooms:
        p = prefix.rstrip("/")
        if path == p or path.startswith(p + "/"):
            if best is None or len(p) > len(best[1]):
                best = (name, p)
    return best[0] if best else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", default=pathlib.Path(__file__).resolve().parent.parent)
    ap.add_argument("--table", default=None)
    ap.add_argument("--graph", action="store_true")
    a = ap.parse_args()
    root = pathlib.Path(a.root)
    doc = pathlib.Path(a.table or root / "docs" / "architecture.md").read_text()
    rooms = []  # (name, path prefix)
    for row in read_table(doc, "Rooms"):
        for prefix in row[1].split(","):
            rooms.append((row[0], prefix.strip().strip("`")))
    allowed, debts = set(), set()
    for row in read_table(doc, "Arrows"):
        src, dsts = row[0], [d.strip() for d in row[1].split(",") if d.strip()]
        debt = len(row) > 2 and "debt" in row[-1].lower()
        for d in dsts:
            (debts if debt else allowed).add((src, d))
    names = {n for n, _ in rooms}
    for s, d in allowed | debts:
        for n in (s, d):
            if n not in names:
                sys.exit(f"check-architecture: the arrow {s} -> {d} names no room '{n}'")

    observed = {}  # (a, b) -> example "file:line"
    sources = []
    for sd in SOURCE_DIRS:
        for p in sorted((root / sd).rglob("*")):
            if p.suffix in EXTS and p.is_file():
                sources.append(p)
    for p in sources:
        rel = p.relative_to(root).as_posix()
        src_room = room_of(rel, rooms)
        if src_room is None:
            continue
        for no, line in enumerate(p.read_text(errors="replace").split("\n"), 1):
            m = re.match(r'\s*#\s*include\s+"([^"]+)"', line)
            if not m:
                continue
            inc = m.group(1)
            target = None
            for r in [p.parent.relative_to(root).as_posix()] + INCLUDE_ROOTS:
                if (root / r / inc).is_file():
                    target = f"{r}/{inc}"
                    break
            if target is None and inc.endswith(".pb.h"):
                target = "protocol/" + inc  # generated from protocol/pmd/v1/*.proto
            if target is None:
                continue  # a system or third-party header found on another path
            dst_room = room_of(target, rooms)
            if dst_room and dst_room != src_room:
                observed.setdefault((src_room, dst_room), f"{rel}:{no}")
    # CMake links between the repository's own targets.
    target_room = {}
    cmake_files = [p for sd in SOURCE_DIRS for p in (root / sd).rglob("CMakeLists.txt")]
    for cf in cmake_files:
        text = cf.read_text()
        for m in re.finditer(r"(?:add_library|add_executable|pmd_metrology_module)\(\s*([\w-]+)([^)]*)\)", text):
            name, rest = m.group(1), m.group(2)
            srcs = [s for s in rest.split() if re.search(r"\.(cpp|cc)$", s)]
            if srcs:
                rel = (cf.parent / srcs[0]).relative_to(root).as_posix()
                target_room.setdefault(name, room_of(rel, rooms))
    for cf in cmake_files:
        text = cf.read_text()
        for m in re.finditer(r"target_link_libraries\(\s*([\w-]+)([^)]*)\)", text):
            t, deps = m.group(1), m.group(2).split()
            for d in deps:
                if d in target_room and t in target_room and target_room[t] and target_room[d] and target_room[t] != target_room[d]:
                    observed.setdefault((target_room[t], target_room[d]), f"{cf.relative_to(root).as_posix()}: {t} links {d}")

    if a.graph:
        for (s, d), where in sorted(observed.items()):
            mark = "" if (s, d) in allowed else (" (debt)" if (s, d) in debts else " (NOT ALLOWED)")
            print(f"{s} -> {d}{mark}    e.g. {where}")
        return 0
    bad = []
    for (s, d), where in sorted(observed.items()):
        if (s, d) not in allowed and (s, d) not in debts:
            bad.append(f"{where}: {s} -> {d} is not an arrow of docs/architecture.md")
    for s, d in sorted(debts):
        if (s, d) not in observed:
            bad.append(f"{s} -> {d} is listed as a debt but no longer made: remove it from the table")
    for line in bad:
        print(line)
    if not bad:
        print(f"architecture: {len(observed)} arrows between {len(names)} rooms, all in the table ({len(debts)} debts)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
