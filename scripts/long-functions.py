#!/usr/bin/env python3
"""Lists the C++ functions longer than a limit (default 80 lines).

Usage: scripts/long-functions.py [--max N] DIR...   (exit 1 if any is found)

A function is a definition whose signature starts a line at any indent and
whose body is a brace block: from the line that opens the block to the line
that closes it, both counted. Lambdas inside a function count toward it.
Classes, namespaces, enums and initializer lists are not functions. The
parse is lexical (comments and string literals are skipped), which suffices
for this repository's formatting (clang-format, one definition per line).
"""
import argparse
import pathlib
import re
import sys

NOT_FUNCTIONS = re.compile(r"^\s*(namespace|struct|class|union|enum|extern|if|for|while|switch|do|else|try|catch)\b")


def strip(text):
    """Blanks comments and string/char literals, keeping line breaks."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            i = j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append("".join(ch if ch == "\n" else " " for ch in text[i:j]))
            i = j
        elif c == 'R' and text.startswith('R"', i):
            m = re.match(r'R"([^(]*)\(', text[i:])
            if not m:
                out.append(c)
                i += 1
                continue
            end = ")" + m.group(1) + '"'
            j = text.find(end, i + m.end())
            j = n if j < 0 else j + len(end)
            out.append("".join(ch if ch == "\n" else " " for ch in text[i:j]))
            i = j
        elif c in "\"'":
            j = i + 1
            while j < n and text[j] != c:
                j += 2 if text[j] == "\\" else 1
            out.append(" " * (min(j, n - 1) - i + 1))
            i = j + 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def functions(path):
    lines = strip(path.read_text(errors="replace")).split("\n")
    found, k = [], 0
    while k < len(lines):
        head = lines[k].strip()
        # A definition's opening: a signature with a parameter list, ending
        # its line with '{' (possibly after const, noexcept, override, ->).
        # A wrapped signature starts on an earlier line: walk back until its
        # parentheses balance.
        start, text = k, head
        while text.count("(") < text.count(")") and start > 0:
            start -= 1
            text = lines[start].strip() + " " + text
        line = lines[start]
        if head.endswith("{") and "(" in text and not NOT_FUNCTIONS.match(line) and not text.startswith(("}", "[", "=")) \
                and re.match(r"^\s*[\w:<>,~*&\s\[\]]+\(", line) and "=" not in text.split("(")[0]:
            depth, j = 0, k
            while j < len(lines):
                depth += lines[j].count("{") - lines[j].count("}")
                if depth <= 0:
                    break
                j += 1
            name = re.match(r"^\s*(?:[\w:<>,*&~\s]+?\s)?([\w:~]+)\s*\(", line)
            found.append((start + 1, j - start + 1, name.group(1) if name else text[:40]))
            k = j + 1
            continue
        k += 1
    return found


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--max", type=int, default=80)
    ap.add_argument("dirs", nargs="+")
    a = ap.parse_args()
    long = []
    for d in a.dirs:
        for p in sorted(pathlib.Path(d).rglob("*")):
            if p.suffix in (".cpp", ".hpp", ".cc", ".h") and p.is_file():
                for line, count, name in functions(p):
                    if count > a.max:
                        long.append((p, line, count, name))
    for p, line, count, name in sorted(long, key=lambda t: -t[2]):
        print(f"{p}:{line}: {name}: {count} lines")
    print(f"{len(long)} function(s) over {a.max} lines")
    return 1 if long else 0


if __name__ == "__main__":
    sys.exit(main())
