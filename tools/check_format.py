#!/usr/bin/python3
"""Checks that every C++ file of the tree is formatted by clang-format with the project's
.clang-format (ctest: clang_format). Debian 12's clang-format 14 is the reference version
(scripts/setup installs it); another version may format some constructs differently.

  check_format.py [--root DIR] [--fix]    exit 0 when clean, 1 listing the files that are not
                                          (--fix formats them in place instead)
"""

import argparse
import os
import shutil
import subprocess
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "layering"))
from check import source_files  # noqa: E402  (the layering check's walk of the tree)

BATCH = 64


def cpp_files(root):
    return [rel for rel in source_files(root) if rel.endswith((".cc", ".h"))]


def unformatted(binary, root, batch):
    """The files of `batch` clang-format would change (one process per batch)."""
    result = subprocess.run([binary, "--dry-run", "-Werror"] + batch, cwd=root,
                            capture_output=True, text=True, check=False)
    if result.returncode == 0:
        return []
    named = {line.split(":", 1)[0] for line in result.stderr.splitlines() if ":" in line}
    return [rel for rel in batch if rel in named]


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default=os.path.dirname(here))
    parser.add_argument("--fix", action="store_true")
    args = parser.parse_args()
    binary = shutil.which("clang-format-14") or shutil.which("clang-format")
    if binary is None:
        print("check_format: clang-format not found; run scripts/setup", file=sys.stderr)
        return 2
    files = cpp_files(args.root)
    bad = []
    for i in range(0, len(files), BATCH):
        batch = files[i:i + BATCH]
        if args.fix:
            subprocess.run([binary, "-i"] + batch, cwd=args.root, check=True)
        else:
            bad.extend(unformatted(binary, args.root, batch))
    for rel in bad:
        print(f"{rel}: not clang-format clean (tools/check_format.py --fix formats it)")
    print(f"check_format: {len(files)} files, {len(bad)} not formatted ({binary})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
