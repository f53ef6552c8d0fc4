"""The repository stands on its own (issue 12): no file refers to a document outside it, every
section that the code cites exists in docs/, and docs/design.md's module map lists exactly the
source files of the tree."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
TEXT = (".rs", ".py", ".pyi", ".md", ".toml", ".sh", ".txt", ".cfg", ".json")


def tracked_text_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files"], capture_output=True, text=True, check=True).stdout
        files = [ROOT / f for f in out.splitlines()]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout (an sdist): walk the tree
        files = [p for p in ROOT.rglob("*") if p.is_file() and ".git" not in p.parts and "target" not in p.parts]
    return [f for f in files if f.suffix in TEXT and f.exists()]


def sections(doc: Path) -> set[str]:
    """Section numbers of a doc's headings: '## 5. Coupling' -> '5', '### 5.6 The stable step' -> '5.6';
    the numbered items of a section count as its subsections ('14. ...' under '## 9.' -> '9.14')."""
    out, current = set(), None
    for line in doc.read_text().splitlines():
        m = re.match(r"#+\s+§?(\d+(?:\.\d+)*)\.?\s", line)
        if m:
            current = m.group(1)
            out.add(current)
            continue
        item = re.match(r"(\d+)\.\s", line)
        if item and current:
            out.add(f"{current}.{item.group(1)}")
    return out


#: What a reference outside the repository looks like: the first specification's file names, the
#: folder beside the checkout, or this machine's absolute work path (assembled, so that this file
#: does not hold the path it looks for).
OUTSIDE = re.compile(r"\bPHYSICS(\.md)?\b|\bDESIGN(\.md)?\b|\.\./shared|" + re.escape("/" + "work" + "/"))


def test_no_file_refers_to_a_document_outside_the_repository():
    bad = []
    for f in tracked_text_files():
        text = f.read_text(errors="replace")
        for n, line in enumerate(text.splitlines(), 1):
            if OUTSIDE.search(line):
                bad.append(f"{f.relative_to(ROOT)}:{n}: {line.strip()[:100]}")
    assert not bad, "references outside the repository:\n" + "\n".join(bad[:40])


@pytest.mark.parametrize("doc", ["physics.md", "design.md"])
def test_every_cited_section_exists(doc: str):
    have = sections(DOCS / doc)
    missing = {}
    for f in tracked_text_files():
        for m in re.finditer(rf"docs/{re.escape(doc)} §(\d+(?:\.\d+)*)", f.read_text(errors="replace")):
            if m.group(1) not in have:
                missing.setdefault(m.group(1), str(f.relative_to(ROOT)))
    assert not missing, f"docs/{doc} has no section for: {missing}"


def test_section_parser_reads_headings(tmp_path: Path):
    d = tmp_path / "x.md"
    d.write_text("# T\n## 5. Coupling\n### 5.6 The stable step\n#### 5.6.1. Detail\ntext 7.1 here\n"
                 "## 9. Ambiguities\n1. one\n   2. not an item (indented)\n14. fourteen\n")
    assert sections(d) == {"5", "5.6", "5.6.1", "9", "9.1", "9.14"}


def module_map() -> set[str]:
    text = (DOCS / "design.md").read_text()
    m = re.search(r"^## Module map\s*$(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert m, "docs/design.md has no '## Module map' section"
    return set(re.findall(r"`((?:rust|python)/[^`\s]+\.(?:rs|py|pyi))`", m.group(1)))


def source_files() -> set[str]:
    out = set()
    for base, pats in (("rust/src", ("*.rs",)), ("rust/tests", ("*.rs",)), ("rust/benches", ("*.rs",)),
                       ("python/pdnsm_rs", ("*.py", "*.pyi"))):
        for pat in pats:
            out |= {str(p.relative_to(ROOT)) for p in (ROOT / base).rglob(pat)}
    return out


def test_module_map_lists_exactly_the_source_files():
    listed, actual = module_map(), source_files()
    assert not (listed - actual), f"listed in docs/design.md but not in the tree: {sorted(listed - actual)}"
    assert not (actual - listed), f"source files missing from docs/design.md's module map: {sorted(actual - listed)}"
