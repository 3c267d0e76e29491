#!/usr/bin/env python3
"""Fails when a crate depends on one below it in ARCHITECTURE.md's list, or when the list and
crates/ disagree. The order is the order in which `robosync-*` crates first appear at the
start of a line of the list (two spaces of indent); a crate may depend only on crates listed
before it. [dependencies], [build-dependencies] and [dev-dependencies] are all checked."""
import pathlib
import re
import sys
import tomllib

root = pathlib.Path(__file__).resolve().parent.parent
order = []
for line in (root / "ARCHITECTURE.md").read_text(encoding="utf-8").splitlines():
    m = re.match(r"^  (robosync-[a-z]+)\s", line)
    if m and m.group(1) not in order:
        order.append(m.group(1))
crates = {}
for manifest in sorted((root / "crates").glob("*/Cargo.toml")):
    data = tomllib.loads(manifest.read_text(encoding="utf-8"))
    name = data["package"]["name"]
    deps = set()
    for section in ("dependencies", "build-dependencies", "dev-dependencies"):
        deps |= {d for d in data.get(section, {}) if d.startswith("robosync-")}
    crates[name] = deps

problems = []
for name in sorted(set(crates) - set(order)):
    problems.append(f"{name} is in crates/ but not in ARCHITECTURE.md's list: add it at its layer")
for name in [n for n in order if n not in crates]:
    problems.append(f"{name} is in ARCHITECTURE.md's list but not in crates/: remove it")
rank = {n: i for i, n in enumerate(order)}
for name, deps in sorted(crates.items()):
    for d in sorted(deps):
        if name in rank and d in rank and rank[d] >= rank[name]:
            problems.append(
                f"{name} depends on {d}, which ARCHITECTURE.md lists at or below it: "
                "move the shared code down, or the crate up"
            )
if problems:
    print("layer check FAILED:")
    for p in problems:
        print("  -", p)
    sys.exit(1)
print(f"layer check: {len(order)} crates, each depending only on crates above it: " + " < ".join(order))
