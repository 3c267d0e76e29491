#!/usr/bin/env python3
"""Fails when the modules of one crate import each other in a loop.

Every crate under crates/ and the Python package's crate (python/) is read from its src/
folder: a file is one module (`foo.rs` or `foo/mod.rs`), its test code (anything from the first
`#[cfg(test)]` at the start of a line, and files declared under `#[cfg(test)]`) is left out.
An arrow A -> B is drawn when A names B's items through `crate::`, `super::` or `self::`
paths, in a `use` or inline; a name that B only re-exports (`pub use`) is followed to the
module that defines it, and a re-export itself draws no arrow. A folder module is one room:
arrows between a module and the modules inside it (a `mod.rs` calling its files, a file using
its `super::` items) are not drawn; arrows between siblings, cousins and strangers are. Declaring a submodule (`mod b;`) is no arrow. A circle is a strongly
connected component of two or more modules; each is printed with the names that tie it."""
import pathlib
import re
import sys

root = pathlib.Path(__file__).resolve().parent.parent


def strip(text):
    """Text without comments, string and char literals (lines kept)."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text.startswith("/*", i):
            depth, i = 1, i + 2
            while i < n and depth:
                if text.startswith("/*", i):
                    depth, i = depth + 1, i + 2
                elif text.startswith("*/", i):
                    depth, i = depth - 1, i + 2
                else:
                    out.append("\n" if text[i] == "\n" else "")
                    i += 1
        elif c == "r" and re.match(r'r#*"', text[i:i + 10]) and not re.match(r"\w", text[i - 1:i] or " "):
            m = re.match(r'r(#*)"', text[i:])
            end = text.find('"' + m.group(1), i + len(m.group(0)))
            end = n if end < 0 else end + 1 + len(m.group(1))
            out.append('""' + "\n" * text.count("\n", i, end))
            i = end
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append('""' + "\n" * text.count("\n", i, j))
            i = j + 1
        elif c == "'" and re.match(r"'(\\.[^']*|[^\\'])'", text[i:i + 12]):
            m = re.match(r"'(\\.[^']*|[^\\'])'", text[i:])
            out.append("' '")
            i += len(m.group(0))
        else:
            out.append(c)
            i += 1
    return "".join(out)


def production(text):
    """The part of a file before its test module."""
    m = re.search(r"^#\[cfg\(test\)\]\s*\n\s*(pub(\([^)]*\))?\s+)?mod\s+\w+\s*\{", text, re.M)
    return text[: m.start()] if m else text


def parse_use_tree(s):
    """Expands `a::{b, c::{d, e}}` into paths ['a::b', 'a::c::d', 'a::c::e']."""
    s = re.sub(r"\s+", "", s)

    def expand(prefix, body):
        paths, depth, start = [], 0, 0
        parts = []
        for k, ch in enumerate(body):
            if ch == "{":
                depth += 1
            elif ch == "}":
                depth -= 1
            elif ch == "," and depth == 0:
                parts.append(body[start:k])
                start = k + 1
        parts.append(body[start:])
        for part in filter(None, parts):
            if "{" in part:
                head, rest = part.split("{", 1)
                paths += expand(prefix + head, rest[:-1])
            else:
                paths.append(prefix + re.sub(r"\bas\w+$", "", part.replace("as", " as ", 1)).split(" as ")[0])
        return paths

    return expand("", s)


class Crate:
    def __init__(self, src):
        self.src = src
        self.modules = {}  # module path tuple -> file
        self.test_files = set()
        self._walk(src / ("lib.rs" if (src / "lib.rs").exists() else "main.rs"), ())

    def _walk(self, file, path):
        self.modules[path] = file
        text = strip(file.read_text(encoding="utf-8"))
        for m in re.finditer(r"^(#\[[^\]]*\]\s*)*\s*(pub(\([^)]*\))?\s+)?mod\s+(\w+)\s*;", text, re.M):
            attrs, name = m.group(0), m.group(4)
            base = file.parent if file.name in ("lib.rs", "main.rs", "mod.rs") else file.parent / file.stem
            pm = re.search(r'#\[path\s*=\s*"([^"]+)"\]', file.read_text(encoding="utf-8")[m.start():m.end() + 200])
            child = base / f"{name}.rs"
            if not child.exists():
                child = base / name / "mod.rs"
            if "cfg(test)" in attrs or pm or not child.exists():
                continue
            self._walk(child, path + (name,))

    def resolve(self, here, segs):
        """The module path and the item names a path names, from module `here`."""
        segs = list(segs)
        if segs[0] == "crate":
            cur, segs = (), segs[1:]
        elif segs[0] in ("super", "self"):
            cur = here
            while segs and segs[0] in ("super", "self"):
                if segs[0] == "super":
                    cur = cur[:-1]
                segs = segs[1:]
        elif here + (segs[0],) in self.modules:
            cur = here  # a child module named without `self::`
        else:
            return None
        while segs and cur + (segs[0],) in self.modules:
            cur, segs = cur + (segs[0],), segs[1:]
        return cur, (segs[0] if segs else None)


def read_crate(src):
    crate = Crate(src)
    texts = {p: production(strip(f.read_text(encoding="utf-8"))) for p, f in crate.modules.items()}
    # Re-exports: module -> name -> path segments it hands on.
    reexports = {}
    for p, text in texts.items():
        for m in re.finditer(r"\bpub(\([^)]*\))?\s+use\s+([^;]+);", text):
            for path in parse_use_tree(m.group(2)):
                segs = path.split("::")
                reexports.setdefault(p, {})[segs[-1]] = segs
    edges = {}

    def target(here, segs, seen=0):
        r = crate.resolve(here, segs)
        if r is None:
            return None
        mod, item = r
        if item and item in reexports.get(mod, {}) and seen < 8:
            t = target(mod, reexports[mod][item], seen + 1)
            if t is not None:
                return t
        return mod, item

    for p, text in texts.items():
        paths = []
        for m in re.finditer(r"(\bpub(\([^)]*\))?\s+)?\buse\s+([^;]+);", text):
            if not m.group(1):  # a re-export hands names on: followed above, no arrow itself
                paths += parse_use_tree(m.group(3))
        rest = re.sub(r"\buse\s+[^;]+;", "", text)
        paths += re.findall(r"(?<![\w:])\w+(?:::\w+)+", rest)
        for path in paths:
            segs = [s for s in path.split("::") if s]
            if not segs:
                continue
            t = target(p, segs)
            if t is None:
                continue
            mod, item = t
            if mod[: len(p)] == p or p[: len(mod)] == mod:
                continue  # itself, a module inside it, or one it stands inside: one folder
            edges.setdefault(p, {}).setdefault(mod, set()).add(item or "*")
    return crate, edges


def circles(nodes, edges):
    """Strongly connected components of two or more nodes (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in nodes:
        if v not in index:
            visit(v)
    return out


srcs = sorted(root.glob("crates/*/src")) + [root / "python" / "src"]
problems, modules = [], 0
for src in srcs:
    crate, edges = read_crate(src)
    modules += len(crate.modules)
    for comp in circles(sorted(crate.modules), edges):
        lines = [f"{src.relative_to(root).parent}: {len(comp)} modules import each other in a loop:"]
        for a in comp:
            for b in comp:
                if b in edges.get(a, {}):
                    names = ", ".join(sorted(edges[a][b]))
                    lines.append(
                        f"      {crate.modules[a].relative_to(root)} -> {crate.modules[b].relative_to(root)}: {names}"
                    )
        problems.append("\n".join(lines))
if problems:
    print("circle check FAILED: move what both sides need into a module that imports neither")
    for p in problems:
        print("  -", p)
    sys.exit(1)
print(f"circle check: {len(srcs)} crates, {modules} modules, no module imports itself through others")
