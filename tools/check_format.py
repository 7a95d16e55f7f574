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

SKIP_DIRS = {".git", "build", "node_modules", "out"}


def cpp_files(root):
    for dirpath, dirnames, filenames in os.walk(root):
        # Build trees (any name: they hold a CMakeCache.txt) and generated code are not the tree's.
        dirnames[:] = sorted(
            d for d in dirnames if d not in SKIP_DIRS and not d.startswith(".") and
            not os.path.exists(os.path.join(dirpath, d, "CMakeCache.txt")))
        for name in sorted(filenames):
            if name.endswith((".cc", ".h")):
                yield os.path.relpath(os.path.join(dirpath, name), root)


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
    files = list(cpp_files(args.root))
    bad = []
    for i in range(0, len(files), 50):
        batch = files[i:i + 50]
        if args.fix:
            subprocess.run([binary, "-i"] + batch, cwd=args.root, check=True)
            continue
        for rel in batch:
            result = subprocess.run([binary, "--dry-run", "-Werror", rel], cwd=args.root,
                                    capture_output=True, text=True, check=False)
            if result.returncode != 0:
                bad.append(rel)
    for rel in bad:
        print(f"{rel}: not clang-format clean (tools/check_format.py --fix formats it)")
    print(f"check_format: {len(files)} files, {len(bad)} not formatted ({binary})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
