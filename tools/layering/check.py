#!/usr/bin/python3
"""Checks hybridmap's folder dependency rules (tools/layering/rules.txt) on a source tree.

Every `#include "..."` of a .cc/.h file and every hybridmap_* item a CMakeLists.txt links must go
from a folder to itself or to a folder its rule lists; third-party prefixes a folder forbids must
not appear in its includes or links; the rules themselves must have no cycle.

  check.py [--root DIR] [--rules FILE]     exit 0 when clean, 1 with one line per violation
                                           (file:line: what, and the rule it breaks), 2 on a
                                           malformed rules file
Standard library only (Debian's /usr/bin/python3).
"""

import argparse
import os
import re
import sys

SKIP_DIRS = {".git", "build", "node_modules", "out"}
# Generated headers: include prefix -> the folder whose CMakeLists.txt generates them.
GENERATED = {"hybridmap/v1/": "proto"}
INCLUDE_RE = re.compile(r'^\s*#\s*include\s*([<"])([^">]+)[">]')
TEST_FILE_RE = re.compile(r"_test\.cc$")


class RulesError(Exception):
    pass


class Rule:
    def __init__(self, folder):
        self.folder = folder
        self.deps = set()
        self.test_deps = set()
        self.forbid = []
        self.forbid_link = set()


def parse_rules(path):
    rules = {}
    with open(path, encoding="utf-8") as f:
        for number, raw in enumerate(f, 1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            if ":" not in line:
                raise RulesError(f"{path}:{number}: expected 'folder[ kind]: items', got {raw.strip()!r}")
            head, items = line.split(":", 1)
            words = head.split()
            folder = words[0].rstrip("/")
            kind = words[1] if len(words) > 1 else "deps"
            if len(words) > 2 or kind not in ("deps", "tests", "forbid", "forbid-link"):
                raise RulesError(f"{path}:{number}: unknown rule kind {head!r} "
                                 "(use 'folder:', 'folder tests:', 'folder forbid:', "
                                 "'folder forbid-link:')")
            rule = rules.setdefault(folder, Rule(folder))
            values = items.split()
            if kind == "deps":
                rule.deps.update(v.rstrip("/") for v in values)
            elif kind == "tests":
                rule.test_deps.update(v.rstrip("/") for v in values)
            elif kind == "forbid":
                rule.forbid.extend(values)
            else:
                rule.forbid_link.update(values)
    for rule in rules.values():
        for dep in sorted(rule.deps | rule.test_deps):
            if dep not in rules:
                raise RulesError(f"{path}: {rule.folder} names {dep!r}, which has no rule of its own")
    cycle = find_cycle(rules)
    if cycle:
        raise RulesError(f"{path}: the rules have a cycle: {' -> '.join(cycle)}")
    return rules


def find_cycle(rules):
    """A dependency cycle among folders, as a list of folders, or None. Test deps are left out:
    a folder's tests are leaves that nothing depends on."""
    state = {}  # folder -> 1 while on the stack, 2 when done
    stack = []

    def visit(folder):
        state[folder] = 1
        stack.append(folder)
        rule = rules[folder]
        for dep in sorted(rule.deps):
            if dep == folder:
                continue
            if state.get(dep) == 1:
                return stack[stack.index(dep):] + [dep]
            if dep not in state:
                found = visit(dep)
                if found:
                    return found
        stack.pop()
        state[folder] = 2
        return None

    for folder in sorted(rules):
        if folder not in state:
            found = visit(folder)
            if found:
                return found
    return None


def folder_of(path, rules):
    """The longest folder of the rules that holds `path` (a '/'-separated relative path)."""
    parts = path.split("/")
    for n in range(len(parts) - 1, 0, -1):
        candidate = "/".join(parts[:n])
        if candidate in rules:
            return candidate
    return None


def include_folder(include, rules):
    for prefix, folder in GENERATED.items():
        if include.startswith(prefix):
            return folder
    return folder_of(include, rules)


def allowed(rule, target, is_test):
    if target == rule.folder:
        return True
    return target in rule.deps or (is_test and target in rule.test_deps)


def describe(rule, is_test):
    deps = sorted(rule.deps | (rule.test_deps if is_test else set()))
    what = f"{rule.folder}{' tests' if is_test else ''}"
    return f"{what} may use only {', '.join(deps) if deps else 'itself'}"


def source_files(root):
    for dirpath, dirnames, filenames in os.walk(root):
        # Build trees (any name: they hold a CMakeCache.txt) and generated code are not the tree's.
        dirnames[:] = sorted(
            d for d in dirnames if d not in SKIP_DIRS and not d.startswith(".") and
            not os.path.exists(os.path.join(dirpath, d, "CMakeCache.txt")))
        for name in sorted(filenames):
            if name.endswith((".cc", ".h")) or name == "CMakeLists.txt":
                yield os.path.relpath(os.path.join(dirpath, name), root).replace(os.sep, "/")


def check_includes(root, rel, rules, errors):
    folder = folder_of(rel, rules)
    if folder is None:
        errors.append(f"{rel}: in no folder of the rules; add one to tools/layering/rules.txt")
        return
    rule = rules[folder]
    is_test = bool(TEST_FILE_RE.search(rel))
    with open(os.path.join(root, rel), encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, 1):
            m = INCLUDE_RE.match(line)
            if not m:
                continue
            include = m.group(2)
            for prefix in rule.forbid:
                if include.startswith(prefix):
                    errors.append(f"{rel}:{number}: includes <{include}>: {folder} never includes "
                                  f"{prefix}")
            if m.group(1) != '"':
                continue
            target = include_folder(include, rules)
            if target is not None and not allowed(rule, target, is_test):
                errors.append(f"{rel}:{number}: includes \"{include}\" ({target}): "
                              f"{describe(rule, is_test)}")


CALL_RE = re.compile(r"\b(add_library|add_executable|hybridmap_add_test|target_link_libraries)"
                     r"\s*\(([^)]*)\)", re.S)


def cmake_calls(text):
    text = "\n".join(line.split("#", 1)[0] for line in text.splitlines())
    for m in CALL_RE.finditer(text):
        yield m.group(1), m.group(2).split()


def check_links(root, cmake_files, rules, errors):
    owner = {}    # target -> (folder, is_test)
    links = []    # (file, target, [items])
    for rel in cmake_files:
        folder = folder_of(rel, rules)
        if folder is None:
            continue
        with open(os.path.join(root, rel), encoding="utf-8") as f:
            text = f.read()
        for command, args in cmake_calls(text):
            if not args:
                continue
            if command in ("add_library", "add_executable"):
                # A target belongs to the folder of its first source (tests/CMakeLists.txt builds
                # tests/testing's library), else to the folder of its CMakeLists.txt.
                sources = [a for a in args[1:] if a.endswith(".cc")]
                source_folder = None
                if sources:
                    first = os.path.normpath(os.path.join(os.path.dirname(rel), sources[0]))
                    source_folder = folder_of(first.replace(os.sep, "/"), rules)
                owner[args[0]] = (source_folder or folder, False)
            elif command == "hybridmap_add_test":
                if "NAME" in args and args.index("NAME") + 1 < len(args):
                    name = args[args.index("NAME") + 1]
                    owner[name] = (folder, True)
                    if "LIBS" in args:
                        items = []
                        for item in args[args.index("LIBS") + 1:]:
                            if item.isupper():
                                break
                            items.append(item)
                        links.append((rel, name, items))
            else:
                links.append((rel, args[0], args[1:]))
    for rel, target, items in links:
        if target not in owner:
            continue
        folder, is_test = owner[target]
        rule = rules[folder]
        for item in items:
            if item in rule.forbid_link and not is_test:  # tests may use the real backends
                errors.append(f"{rel}: {target} links {item}: {folder} never links it")
            if item in owner:
                dep_folder = owner[item][0]
                if not allowed(rule, dep_folder, is_test):
                    errors.append(f"{rel}: {target} links {item} ({dep_folder}): "
                                  f"{describe(rule, is_test)}")


def check(root, rules_path):
    rules = parse_rules(rules_path)
    errors = []
    cmake_files = []
    for rel in source_files(root):
        if rel.endswith("CMakeLists.txt"):
            cmake_files.append(rel)
        else:
            check_includes(root, rel, rules, errors)
    check_links(root, cmake_files, rules, errors)
    return errors


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default=os.path.dirname(os.path.dirname(here)))
    parser.add_argument("--rules", default=os.path.join(here, "rules.txt"))
    args = parser.parse_args()
    try:
        errors = check(args.root, args.rules)
    except RulesError as e:
        print(f"layering: {e}", file=sys.stderr)
        return 2
    for error in errors:
        print(error)
    if errors:
        print(f"layering: {len(errors)} violation(s) of {os.path.relpath(args.rules, args.root)}",
              file=sys.stderr)
        return 1
    print("layering: ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
