"""No import cycles among the Rust core's files (`rust/src`), a static scan like the one of
`tests/test_deck_keys.py` for the Python package (docs/design.md §1, "Dependency directions").

A file *uses* another when one of its paths names an item that the other defines: a `use`
declaration (`crate::`, `super::`, `self::` or a child module's name first) or a path written in
the code (`super::params::Softening`, `crate::pd::equilibrium::residuals(...)`). Paths are
resolved through the modules' re-exports (`pub use`) to the file that defines the name, so a
caller of `crate::pd::PdBody` uses `pd/body.rs`, not `pd/mod.rs`. A re-export is itself a use
when it reaches outside its own file's child modules (`pub use super::adr::AdrStats` in
`body.rs` makes `body.rs` depend on `adr.rs`); a module's facade over its children (`pub use
body::PdBody` in `pd/mod.rs`) is not. A glob (`use x::*`) uses every file that defines a name
it brings in. Test code (`#[cfg(test)]` modules, inline or in their own files) is left out: tests
import what they check.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "rust" / "src"

ITEM = re.compile(
    r"^\s*(?:pub(?:\([^)]*\))?\s+)?(?:unsafe\s+|const\s+|async\s+|extern\s+\"C\"\s+)*"
    r"(fn|struct|enum|type|const|static|trait|union|macro_rules!)\s+([A-Za-z_]\w*)"
)
MOD_DECL = re.compile(r"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+([A-Za-z_]\w*)\s*;")
MOD_INLINE = re.compile(r"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+([A-Za-z_]\w*)\s*\{")
USE = re.compile(r"(?:^|(?<=[;{}]))[ \t]*(pub(?:\([^)]*\))?\s+)?use\s+([^;]+);", re.M)
PATH = re.compile(r"(?<![\w:])((?:crate|super|self)(?:\s*::\s*[A-Za-z_]\w*)+)")


def strip(text: str) -> str:
    """The code without comments, string and char literals (their lengths kept line by line)."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == "r" and re.match(r'r#*"', text[i:]) and not re.match(r"\w", text[i - 1 : i] or " "):
            hashes = re.match(r"r(#*)\"", text[i:]).group(1)
            end = '"' + hashes
            j = text.find(end, i + 2 + len(hashes))
            j = n if j < 0 else j + len(end)
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append(re.sub(r"[^\n]", " ", text[i : j + 1]))
            i = j + 1
        elif c == "'" and re.match(r"'(\\.|[^\\'])'", text[i:]):
            m = re.match(r"'(\\.|[^\\'])'", text[i:])
            out.append(" " * len(m.group(0)))
            i += len(m.group(0))
        else:
            out.append(c)
            i += 1
    return "".join(out)


@dataclass
class Module:
    path: tuple[str, ...]
    file: Path
    children: dict[str, "Module"] = field(default_factory=dict)
    defined: set[str] = field(default_factory=set)
    # Re-exports: name -> the path it names; globs.
    reexports: dict[str, list[str]] = field(default_factory=dict)
    glob_reexports: list[list[str]] = field(default_factory=list)
    # Paths used by the file's (non-test) code: (segments, is a glob, is a re-export).
    uses: list[tuple[list[str], bool, bool]] = field(default_factory=list)


def split_top(s: str) -> list[str]:
    """Split at the commas outside braces."""
    parts, depth, cur = [], 0, ""
    for ch in s:
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        depth += ch == "{"
        depth -= ch == "}"
        cur += ch
    if cur:
        parts.append(cur)
    return parts


def parse_use_tree(tree: str) -> list[list[str]]:
    """`a::{b, c::{d, self}}` -> [[a, b], [a, c, d], [a, c]] (`as` renames dropped)."""
    tree = re.sub(r"\s+", "", re.sub(r"\s+as\s+\w+", "", tree))

    def rec(s: str) -> list[list[str]]:
        if "{" not in s:
            return [[p for p in s.split("::") if p]]
        head, rest = s.split("{", 1)
        rest = rest[: rest.rfind("}")]
        prefix = [p for p in head.split("::") if p]
        return [
            prefix + (tail if tail != ["self"] else [])
            for part in split_top(rest)
            for tail in rec(part)
        ]

    return rec(tree)


def cfg_test_regions(code: str) -> list[tuple[int, int]]:
    """Character ranges of `#[cfg(test)] mod x { ... }` blocks."""
    out = []
    for m in re.finditer(r"#\[cfg\(test\)\]\s*(?:#\[[^\]]*\]\s*)*(?:pub(?:\([^)]*\))?\s+)?mod\s+\w+\s*\{", code):
        depth, j = 1, m.end()
        while j < len(code) and depth:
            depth += code[j] == "{"
            depth -= code[j] == "}"
            j += 1
        out.append((m.start(), j))
    return out


def top_level_items(code: str) -> set[str]:
    """Names of the items at brace depth 0 (methods in impl blocks are not module items)."""
    names, depth = set(), 0
    for line in code.split("\n"):
        if depth == 0:
            m = ITEM.match(line)
            if m:
                names.add(m.group(2))
            m = MOD_INLINE.match(line)
            if m:
                names.add(m.group(1))
        depth += line.count("{") - line.count("}")
    return names


def load(file: Path, path: tuple[str, ...], modules: dict[tuple[str, ...], Module]) -> Module:
    code = strip(file.read_text())
    for a, b in reversed(cfg_test_regions(code)):
        code = code[:a] + re.sub(r"[^\n]", " ", code[a:b]) + code[b:]
    mod = Module(path, file)
    modules[path] = mod
    mod.defined = top_level_items(code)
    lines = code.split("\n")
    for k, line in enumerate(lines):
        m = MOD_DECL.match(line)
        if not m:
            continue
        prev = "\n".join(lines[max(0, k - 3) : k])
        if re.search(r"#\[cfg\(test\)\]\s*$", prev):
            continue
        name = m.group(1)
        base = file.parent if file.name in ("mod.rs", "lib.rs") else file.with_suffix("")
        child = base / f"{name}.rs"
        if not child.exists():
            child = base / name / "mod.rs"
        mod.children[name] = load(child, path + (name,), modules)
    for m in USE.finditer(code):
        is_pub = bool(m.group(1))
        for seg in parse_use_tree(m.group(2)):
            if not seg:
                continue
            glob = seg[-1] == "*"
            if glob:
                seg = seg[:-1]
            mod.uses.append((seg, glob, is_pub))
            if is_pub:
                if glob:
                    mod.glob_reexports.append(seg)
                else:
                    mod.reexports[seg[-1]] = seg
    code_no_use = USE.sub(";", code)
    for m in PATH.finditer(code_no_use):
        seg = [s.strip() for s in m.group(1).split("::")]
        mod.uses.append((seg, False, False))
    return mod


def build(src: Path = SRC) -> dict[tuple[str, ...], Module]:
    modules: dict[tuple[str, ...], Module] = {}
    load(src / "lib.rs", (), modules)
    return modules


def start(mod: Module, seg: list[str], modules) -> tuple[Module, list[str]] | None:
    """The module a path starts from, and the segments left."""
    here = mod.path
    if seg[0] == "crate":
        return modules[()], seg[1:]
    if seg[0] in ("super", "self"):
        while seg and seg[0] in ("super", "self"):
            if seg[0] == "super":
                here = here[:-1]
            seg = seg[1:]
        return modules[here], seg
    if seg[0] in mod.children:
        return mod, seg
    return None  # an external crate or std


def resolve(mod: Module, seg: list[str], modules, seen=None) -> set[Path]:
    """The files defining what path `seg` (relative to `mod`) names."""
    s = start(mod, seg, modules)
    if s is None:
        return set()
    cur, rest = s
    seen = seen or set()
    while rest and rest[0] in cur.children:
        cur, rest = cur.children[rest[0]], rest[1:]
    if not rest:
        return {cur.file}
    name = rest[0]
    key = (cur.path, name)
    if key in seen:
        return set()
    seen = seen | {key}
    if name in cur.reexports:
        return resolve(cur, cur.reexports[name] + rest[1:], modules, seen)
    if name in cur.defined:
        return {cur.file}
    found: set[Path] = set()
    for g in cur.glob_reexports:
        found |= resolve(cur, g + rest, modules, seen)
    return found


def glob_files(mod: Module, seg: list[str], modules) -> set[Path]:
    """Every file defining a name that `use seg::*` brings into `mod`."""
    s = start(mod, seg, modules)
    if s is None:
        return set()
    cur, rest = s
    for r in rest:
        if r not in cur.children:
            return set()
        cur = cur.children[r]
    out = {cur.file} if cur.defined else set()
    for name, target in cur.reexports.items():
        out |= resolve(cur, target, modules)
    for g in cur.glob_reexports:
        out |= glob_files(cur, g, modules)
    return out


def is_facade(mod: Module, seg: list[str], modules) -> bool:
    """Whether a re-export of `mod` names one of its own child modules' items."""
    s = start(mod, seg, modules)
    return s is not None and s[0] is mod and bool(s[1]) and s[1][0] in mod.children


def graph(modules) -> dict[Path, set[Path]]:
    g: dict[Path, set[Path]] = {m.file: set() for m in modules.values()}
    for mod in modules.values():
        for seg, glob, is_pub in mod.uses:
            if is_pub and is_facade(mod, seg, modules):
                continue
            files = glob_files(mod, seg, modules) if glob else resolve(mod, seg, modules)
            g[mod.file] |= files - {mod.file}
    return g


def cycles(g: dict[Path, set[Path]]) -> list[list[Path]]:
    """Strongly connected components with more than one file (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(g[v]):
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

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def describe(g, comp: list[Path], src: Path = SRC) -> str:
    rel = lambda p: str(p.relative_to(src))  # noqa: E731
    edges = [f"{rel(a)} -> {rel(b)}" for a in comp for b in sorted(g[a]) if b in comp]
    return "import cycle among " + ", ".join(rel(p) for p in comp) + ":\n  " + "\n  ".join(edges)


def test_the_scan_sees_the_core():
    modules = build()
    g = graph(modules)
    rel = {str(p.relative_to(SRC)): {str(q.relative_to(SRC)) for q in v} for p, v in g.items()}
    sub = "coupling/substructure/mod.rs"
    assert "pd/body.rs" in rel and sub in rel
    # A re-export is followed to its definition: the coupling uses pd/body.rs, not pd/mod.rs.
    assert "pd/body.rs" in rel[sub]
    assert "error.rs" in rel["pd/body.rs"]
    assert "pd/mod.rs" not in rel[sub]


# Circles that are known and may only shrink (none since issue 24 split coupling/model's types from
# its `impl Model` files). An entry whose circle is gone fails too, so that the list never hides a
# new circle.
KNOWN_CYCLES: list[set[str]] = []


def found_cycles(src: Path = SRC) -> tuple[dict[Path, set[Path]], list[list[Path]]]:
    g = graph(build(src))
    return g, cycles(g)


def new_cycles(src: Path = SRC) -> list[str]:
    """The circles among the files of `src` that KNOWN_CYCLES does not cover, described."""
    g, found = found_cycles(src)
    names = lambda c: {str(p.relative_to(src)) for p in c}  # noqa: E731
    return [
        describe(g, c, src)
        for c in found
        if not any(names(c) <= known for known in KNOWN_CYCLES)
    ]


def test_no_import_cycles_among_rust_files():
    # Checked once against the code before issue 24 (commit c6cf706): it finds the circle of
    # pd/ (params, adr, kernel, bonds, body, linear, equilibrium, with held, particles, state).
    new = new_cycles()
    assert not new, "\n".join(new)


def test_every_known_cycle_is_still_there():
    _, found = found_cycles()
    names = [{str(p.relative_to(SRC)) for p in c} for c in found]
    stale = [sorted(k) for k in KNOWN_CYCLES if not any(n & k for n in names)]
    assert not stale, f"these circles are broken, delete them from KNOWN_CYCLES: {stale}"


def test_the_scan_finds_a_circle():
    # Two files that use each other, and a third through a re-export: one circle of three.
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        src = Path(d)
        (src / "lib.rs").write_text("pub mod a;\nmod b;\nmod c;\npub use c::C;\n")
        (src / "a.rs").write_text("use crate::b::B;\npub struct A;\n")
        (src / "b.rs").write_text("pub struct B(crate::C);\n#[cfg(test)]\nmod tests {\n    use crate::a::A;\n}\n")
        (src / "c.rs").write_text("use super::a::{self, A};\npub struct C;\n")
        g, found = found_cycles(src)
        assert [sorted(p.name for p in c) for c in found] == [["a.rs", "b.rs", "c.rs"]]
