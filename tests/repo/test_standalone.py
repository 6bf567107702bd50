"""The repository stands alone: no file in it points to a path outside it
(the shared folder beside the workspace it was developed in, one level up). Reads every file
under the root except build trees, outputs and .git."""
import pathlib
import sys

root = pathlib.Path(sys.argv[1])
skip = {".git", "build", "out"}
needle = "../" + "shared"  # split so that this file does not find itself
hits = []
for p in root.rglob("*"):
    rel = p.relative_to(root)
    if rel.parts and rel.parts[0] in skip or not p.is_file():
        continue
    try:
        text = p.read_text(errors="ignore")
    except OSError:
        continue
    for no, line in enumerate(text.split("\n"), 1):
        if needle in line:
            hits.append(f"{rel}:{no}: {line.strip()[:100]}")
for h in hits:
    print(h)
sys.exit(1 if hits else 0)
