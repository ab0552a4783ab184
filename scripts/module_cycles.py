#!/usr/bin/env python3
"""Import circles between the modules of a crate (issue 30: one job a module).

Usage: scripts/module_cycles.py CRATE_DIR [CRATE_DIR ...]   (e.g. scenarios lab)

The graph: one node per module file (src/lib.rs is the crate root, a/b.rs or a/b/mod.rs
the module a::b); an edge A -> B when A's code names a path into B: `use crate::b::…`,
`super::…`, `self::…`, an inline `crate::b::x(…)`, or a path through one of A's own child
modules (`pattern::thesis_value`) or through a module it imported (`use crate::studies;`,
then `studies::suite::Suite`). Comments and `#[cfg(test)]` modules are left out (test
code may import what it tests); `mod x;` declarations are not edges. A path is resolved to
the deepest module that exists, so `crate::study::Context` is an edge to `study`.

Prints every strongly connected component of more than one module (Tarjan) and exits 1
if there is one, 0 if the crate's module graph has no circle.
"""

import re
import sys
from pathlib import Path

PATH = re.compile(r"\b((?:crate|super|self)(?:::\w+)+|[a-z_][a-z0-9_]*(?:::\w+)+)")
USE = re.compile(r"\buse\s+([^;]+);", re.S)


def modules(src: Path) -> dict[tuple[str, ...], Path]:
    """Module path -> file, for every .rs file under src."""
    out = {}
    for f in sorted(src.rglob("*.rs")):
        rel = f.relative_to(src).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] in ("mod", "lib", "main"):
            parts = parts[:-1]
        if "bin" in rel.parts[:1]:
            continue
        out[tuple(parts)] = f
    return out


def strip(text: str) -> str:
    """The code without comments, string contents and #[cfg(test)] modules."""
    text = re.sub(r"//[^\n]*", "", text)
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    text = re.sub(r'"(?:\\.|[^"\\])*"', '""', text, flags=re.S)
    out, i = [], 0
    for m in re.finditer(r"#\[cfg\(test\)\]\s*(?:pub\s+)?mod\s+\w+\s*\{", text):
        if m.start() < i:
            continue
        out.append(text[i : m.start()])
        depth, j = 1, m.end()
        while j < len(text) and depth:
            depth += {"{": 1, "}": -1}.get(text[j], 0)
            j += 1
        i = j
    out.append(text[i:])
    return "".join(out)


def expand(tree: str) -> list[str]:
    """The paths of a use tree: `a::{b, c::{d, e}}` -> a::b, a::c::d, a::c::e."""
    tree = re.sub(r"\s+", "", tree)
    m = re.match(r"^(.*?)::\{(.*)\}$", tree)
    if not m:
        return [re.sub(r"\bas\w+$", "", tree)]
    head, body = m.groups()
    parts, depth, cur = [], 0, ""
    for ch in body:
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        depth += {"{": 1, "}": -1}.get(ch, 0)
        cur += ch
    parts.append(cur)
    return [p2 for p in parts if p for p2 in expand(f"{head}::{p}")]


def resolve(path: str, here: tuple[str, ...], mods, children, aliases) -> tuple[str, ...] | None:
    segs = path.split("::")
    if segs[0] in aliases:
        cur, segs = aliases[segs[0]], segs[1:]
    elif segs[0] == "crate":
        cur, segs = (), segs[1:]
    elif segs[0] in ("super", "self"):
        cur = here
        while segs and segs[0] in ("super", "self"):
            if segs[0] == "super":
                cur = cur[:-1]
            segs = segs[1:]
    elif segs[0] in children.get(here, ()):
        cur = here
    else:
        return None
    for s in segs:
        if cur + (s,) in mods:
            cur = cur + (s,)
        else:
            break
    return cur


def graph(src: Path):
    mods = modules(src)
    children = {}
    for m in mods:
        if m:
            children.setdefault(m[:-1], set()).add(m[-1])
    edges = {m: set() for m in mods}
    for m, f in mods.items():
        code = strip(f.read_text())
        used = [p for u in USE.findall(code) for p in expand(u)]
        # `use crate::studies;` brings the module `studies` into scope by its last name.
        aliases = {}
        for p in used:
            t = resolve(p, m, mods, children, {})
            if t is not None and t and t[-1] == p.split("::")[-1]:
                aliases[t[-1]] = t
        for p in used + PATH.findall(USE.sub("", code)):
            t = resolve(p, m, mods, children, aliases)
            if t is not None and t != m:
                edges[m].add(t)
    return edges


def sccs(edges):
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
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
            out.append(comp)

    sys.setrecursionlimit(10000)
    for v in edges:
        if v not in index:
            visit(v)
    return out


def name(m):
    return "::".join(m) or "crate"


def main(argv):
    bad = False
    for crate in argv or ["."]:
        edges = graph(Path(crate) / "src")
        circles = [c for c in sccs(edges) if len(c) > 1]
        for c in circles:
            bad = True
            print(f"{crate}: circle of {len(c)} modules: " + ", ".join(sorted(map(name, c))))
        if not circles:
            print(f"{crate}: {len(edges)} modules, no import circle")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
