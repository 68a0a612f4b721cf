"""The repository documents itself: no reference to files outside it, and every ``docs/`` citation resolves.

Users of the repository have ``docs/`` but not the design notes the code was written from, so source,
tests, notebooks, recipes and the documentation must cite ``docs/<page>.md`` (section ``§N`` = the page's
heading ``## N.``) and never a path outside the repository.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

_SCANNED = (
    "src/**/*.py",
    "tests/**/*.py",
    "notebooks/*.ipynb",
    "recipes/**/*.yaml",
    "docs/**/*.md",
    "benchmarks/**/*.py",
    "README.md",
    "Makefile",
)

# Built from pieces so that this file does not match itself.
_OUTSIDE = re.compile(
    "|".join(
        (
            "shared" + r"/spec",
            r"\.\./" + "shared",
            "/work" + "/shared",
            r"(?<![\w/])" + "spec" + r"/(?:formats|metrics|models|simulator)\.md",
            r"\bARCHITECTURE" + r"\.md",
            r"\bSTYLE" + r"\.md",
        )
    )
)
_CITATION = re.compile(r"docs/([a-z_]+\.md)([^\n]{0,40})")
_SECTION = re.compile(r"§(\d+)")
_LINK = re.compile(r"\]\(([^)#\s]*)(?:#([^)\s]+))?\)")


def _files() -> list[Path]:
    out: set[Path] = set()
    for pattern in _SCANNED:
        out.update(p for p in ROOT.glob(pattern) if p.is_file() and ".venv" not in p.parts)
    return sorted(out)


def _sections(page: Path) -> set[int]:
    return {int(m) for m in re.findall(r"^## (\d+)\.", page.read_text(encoding="utf-8"), flags=re.M)}


def _anchors(page: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    out = set()
    for line in page.read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            text = line.lstrip("#").strip().lower()
            out.add(re.sub(r"\s", "-", re.sub(r"[^\w\s-]", "", text)))
    return out


def test_files_are_scanned() -> None:
    names = {p.relative_to(ROOT).as_posix() for p in _files()}
    assert "README.md" in names and "docs/README.md" in names and "src/evo_toolkit/__init__.py" in names


def test_no_reference_to_files_outside_the_repository() -> None:
    bad = []
    for path in _files():
        for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            m = _OUTSIDE.search(line)
            if m:
                bad.append(f"{path.relative_to(ROOT)}:{lineno}: {m.group(0)!r} in {line.strip()[:100]!r}")
    assert not bad, "references to files outside the repository (cite docs/ instead):\n" + "\n".join(bad)


def test_docs_citations_resolve() -> None:
    bad = []
    for path in _files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for m in _CITATION.finditer(text):
            page = DOCS / m.group(1)
            where = f"{path.relative_to(ROOT)}: docs/{m.group(1)}"
            if not page.is_file():
                bad.append(f"{where}: no such page")
                continue
            missing = {int(n) for n in _SECTION.findall(m.group(2))} - _sections(page)
            if missing:
                bad.append(f"{where}: no section(s) {sorted(missing)}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("page", sorted(p.name for p in DOCS.glob("*.md")))
def test_docs_links_resolve(page: str) -> None:
    src = DOCS / page
    bad = []
    for target, anchor in _LINK.findall(src.read_text(encoding="utf-8")):
        if target.startswith(("http://", "https://")):
            continue
        dst = (src.parent / target) if target else src
        if not dst.is_file():
            bad.append(f"{target}: no such file")
        elif anchor and dst.suffix == ".md" and anchor not in _anchors(dst):
            bad.append(f"{target}#{anchor}: no such heading")
    assert not bad, f"docs/{page}: " + "; ".join(bad)
