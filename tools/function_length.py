#!/usr/bin/python3
"""Function lengths of hybridmap's libraries and programs, from universal-ctags (Debian's
universal-ctags): every function or method defined in a .cc/.h file of the library folders, its
first and last line. Tests (*_test.cc), test support (testing/) and bench/ are not counted.

  function_length.py [--root DIR] [--max N] [--over M]
      prints the functions longer than M lines (default 60), longest first, and exits 1 when one
      is longer than N (default 80): a function should fit on a screen.
"""

import argparse
import os
import subprocess
import sys

LIBRARY_FOLDERS = ["core", "io", "proto", "storage", "export", "mapping", "engine", "service",
                   "server", "client", "cli", "sim"]


def functions(root):
    folders = [f for f in LIBRARY_FOLDERS if os.path.isdir(os.path.join(root, f))]
    out = subprocess.run(
        ["ctags", "-o", "-", "--languages=C++", "--kinds-C++=f", "--fields=+ne", "--extras=-F",
         "-R"] + folders, cwd=root, capture_output=True, text=True, check=True).stdout
    for line in out.splitlines():
        fields = line.split("\t")
        if len(fields) < 3:
            continue
        name, path = fields[0], fields[1]
        if path.endswith("_test.cc") or "/testing/" in path:
            continue
        start = end = None
        for field in fields[3:]:
            if field.startswith("line:"):
                start = int(field[5:])
            elif field.startswith("end:"):
                end = int(field[4:])
        if start is not None and end is not None:
            yield end - start + 1, path, start, name


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default=os.path.dirname(here))
    parser.add_argument("--max", type=int, default=80)
    parser.add_argument("--over", type=int, default=60)
    args = parser.parse_args()
    found = sorted(functions(args.root), reverse=True)
    if not found:
        print("function_length: ctags found no functions", file=sys.stderr)
        return 2
    too_long = [f for f in found if f[0] > args.max]
    for length, path, start, name in found:
        if length > args.over:
            mark = "  <- over the limit" if length > args.max else ""
            print(f"{length:4d} {path}:{start} {name}{mark}")
    print(f"function_length: {len(found)} functions, {sum(1 for f in found if f[0] > args.over)} "
          f"over {args.over} lines, {len(too_long)} over {args.max}")
    return 1 if too_long else 0


if __name__ == "__main__":
    sys.exit(main())
