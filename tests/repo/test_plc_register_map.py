"""docs/plc-register-map.md against the one definition in code,
protocol/include/pmd/protocol/plc_registers.hpp: for each table (coils,
discrete inputs, holding and input registers) the document's addresses
are the header's constants of that kind, in the same order, each table
ends where the header's count says, the text fields are as long as the
header's lengths, and the state names are input register 0's values.
A register moved or added on one side only fails here (shown on planted
copies at the end)."""
import pathlib
import re
import sys

TABLES = [("Coils", "kCoil", "kCoils"), ("Discrete inputs", "kDi", "kDis"),
          ("Holding registers", "kHr", "kHrs"), ("Input registers", "kIr", "kIrs")]


def table(doc, heading):
    """(first address, last address, name, rest of the row) per row of the section's table."""
    lines = doc.split("\n")
    start = next(i for i, l in enumerate(lines) if l.startswith("## ") and heading in l)
    rows = []
    for l in lines[start + 1:]:
        if l.startswith("## "):
            break
        m = re.match(r"\|\s*(\d+)(?:\s*(?:\.\.|-)\s*(\d+))?\s*\|\s*([^|]+?)\s*\|(.*)", l)
        if m:
            a = int(m.group(1))
            rows.append((a, int(m.group(2)) if m.group(2) else a, m.group(3), m.group(4)))
    return rows


def check(header, doc):
    consts = {m.group(1): int(m.group(2)) for m in re.finditer(r"\b(k\w+)\s*=\s*(\d+)", header)}
    errors = []
    for heading, prefix, count in TABLES:
        rows = table(doc, heading)
        named = sorted((v, k) for k, v in consts.items() if k.startswith(prefix) and k != count)
        starts = [r[0] for r in rows]
        if starts != [v for v, _ in named]:
            errors.append(f"{heading}: the document's addresses {starts} are not the header's {named}")
        if not rows or rows[-1][1] + 1 != consts.get(count):
            errors.append(f"{heading}: the table ends at {rows[-1][1] if rows else None}, the header's {count} is {consts.get(count)}")
    holding = {r[2]: r for r in table(doc, "Holding registers")}
    for name, length in [("wafer id", "kWaferIdRegisters"), ("lot id", "kLotRegisters")]:
        r = holding.get(name)
        if not r or r[1] - r[0] + 1 != consts[length]:
            errors.append(f"holding register '{name}': {r} is not {consts[length]} registers ({length})")
    names = re.findall(r'"(\w+)"', re.search(r"kStateNames\[\]\s*=\s*\{([^}]*)\}", header).group(1))
    state = next(r for r in table(doc, "Input registers") if r[2] == "state")
    if [(str(i), n) for i, n in enumerate(names)] != re.findall(r"(\d+) (\w+)", state[3]):
        errors.append(f"state names: the header's {names}, the document's {state[3].strip()}")
    return errors


root = pathlib.Path(sys.argv[1])
header = (root / "protocol/include/pmd/protocol/plc_registers.hpp").read_text()
doc = (root / "docs/plc-register-map.md").read_text()
errors = check(header, doc)
for e in errors:
    print(e)
assert check(header, doc.replace("| 0 | READY |", "| 7 | READY |")), "a moved discrete input passed"
assert check(header.replace("kIrs = 22", "kIrs = 23"), doc), "an undocumented input register passed"
assert check(header.replace('"aborting"', '"stopping"'), doc), "a renamed state passed"
sys.exit(1 if errors else 0)
