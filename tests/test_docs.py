"""The documentation ships with the code, and nothing cites what a user does not have.

Users clone the repository: they have ``docs/`` but not the project's internal specification files
nor its issue tracker. So code, presets, CLI text, the READMEs, the analysis, the benchmarks and the tests cite
``docs/`` or the literature, never ``system.md``, ``architecture.md`` (ours is ``docs/structure.md``), ``shared/``
or an issue number; and every ``docs/...`` path they cite, and every relative link of the Markdown
pages, leads to a file that exists.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: where a citation must not come back (README.md is a file, the rest are folders)
SCANNED = ("src", "docs", "analysis", "benchmarks", "tests", "README.md")
#: this file names the forbidden citations as its test data
NOT_SCANNED = ("tests/test_docs.py",)
TEXT_SUFFIXES = {".py", ".md", ".toml", ".txt", ".dbc", ".json", ".cfg", ".ini", ".rst"}


_FORBIDDEN = (
    ("the specification file system.md", re.compile(r"system\.md")),
    ("the specification file architecture.md (ours is docs/structure.md)", re.compile(r"architecture\.md")),
    ("the internal shared/ folder", re.compile(r"(?<![\w.-])(?:\.\./)*shared/")),
    ("an issue number", re.compile(r"\bissues?\s*(?:#\s*)?\d+", re.IGNORECASE)),
)
_DOCS_PATH = re.compile(r"(?<![\w/.-])docs/[\w./-]*")
_MD_LINK = re.compile(r"\]\(([^)\s]+)\)")


def _files():
    for name in SCANNED:
        top = ROOT / name
        paths = [top] if top.is_file() else sorted(top.rglob("*"))
        for p in paths:
            if p.is_file() and p.suffix in TEXT_SUFFIXES and _rel(p) not in NOT_SCANNED and not any(
                    part == "__pycache__" or part.endswith(".egg-info") for part in p.parts):
                yield p


def _rel(p: Path) -> str:
    return p.relative_to(ROOT).as_posix()


def citations(path: Path) -> list[str]:
    """Each citation in ``path`` that a user cannot follow, as ``file:line: what (text)``."""
    out = []
    for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        for what, pattern in _FORBIDDEN:
            for m in pattern.finditer(line):
                out.append(f"{_rel(path)}:{n}: {what} ({m.group(0)!r})")
    return out


def test_no_citation_a_user_cannot_follow():
    found = [c for p in _files() for c in citations(p)]
    assert not found, "cite docs/ or the literature instead:\n" + "\n".join(found)


def test_citation_patterns():
    # what the scan must catch, and what it must let through (closed list of both)
    bad = ["see system.md 2.5", "(issue #7: 300 ms)", "issue 6 default", "Issues #3", "../shared/spec/x",
           "`architecture.md`", "shared/seed/paper.txt", "(spec/architecture.md)"]
    good = ["docs/structure.md", "the issue is the sinkage", "Part 2, vol. 89", "tissue 3",
            "sharedbus", "canshare.SharedBus", "docs/theory/design.md"]
    for text in bad:
        assert [m for _, p in _FORBIDDEN for m in p.finditer(text)], text
    for text in good:
        assert not [m for _, p in _FORBIDDEN for m in p.finditer(text)], text


def _cited_docs_paths():
    for p in _files():
        if p.is_relative_to(DOCS):
            continue
        for n, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            for m in _DOCS_PATH.finditer(line):
                yield f"{_rel(p)}:{n}", m.group(0).rstrip(".")


def test_cited_docs_paths_exist():
    cited = list(_cited_docs_paths())
    assert len(cited) >= 10, cited  # the code does cite its docs (a broken scan would find nothing)
    missing = [f"{where}: {path}" for where, path in cited if not (ROOT / path).exists()]
    assert not missing, "cited docs/ paths that do not exist:\n" + "\n".join(missing)


def test_markdown_links_resolve():
    pages = [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]
    assert len(pages) >= 9  # README.md, docs/README.md, docs/structure.md and the six theory pages
    broken = []
    for page in pages:
        for m in _MD_LINK.finditer(page.read_text(encoding="utf-8")):
            target = m.group(1).split("#", 1)[0]
            if not target or "://" in target or target.startswith("mailto:"):
                continue
            if not (page.parent / target).exists():
                broken.append(f"{_rel(page)}: {m.group(1)}")
    assert not broken, "broken links:\n" + "\n".join(broken)


@pytest.mark.parametrize("page", ["hitch-and-tractor", "terrain-and-sensors", "identification", "design",
                                  "compaction", "field-trials", "true-depth"])
def test_theory_pages_cite_their_references(page):
    # scipy's '.. [n]' style: every reference listed is cited in the text, every citation is listed
    text = (DOCS / "theory" / f"{page}.md").read_text(encoding="utf-8")
    body, _, refs = text.partition("\n## References\n")
    listed = set(re.findall(r"^\.\. \[(\d+)\]", refs, re.MULTILINE))
    cited = {n for group in re.findall(r"\[(\d+(?:\]-\[\d+|\], \[\d+)*)\]", body)
             for n in re.findall(r"\d+", group)}
    # a range [1]-[3] cites 2 too
    for a, b in re.findall(r"\[(\d+)\]-\[(\d+)\]", body):
        cited |= {str(k) for k in range(int(a), int(b) + 1)}
    assert listed, f"{page}: no references"
    assert listed == {str(k) for k in range(1, len(listed) + 1)}, f"{page}: references not numbered 1..n"
    assert cited <= listed, f"{page}: cites {sorted(cited - listed, key=int)} which are not listed"
    assert listed <= cited, f"{page}: lists {sorted(listed - cited, key=int)} which the text never cites"


#: modules whose docstring ``Examples`` are run as tests (a few, so the suite stays fast)
DOCTESTED = ("subsoil.lti", "subsoil.design.controller_json", "subsoil.sim.metrics", "subsoil.design.for_machine",
             "subsoil.ident.multisine", "subsoil.prescription.zones", "subsoil.isoxml.zones")


@pytest.mark.parametrize("module", DOCTESTED)
def test_docstring_examples_run(module):
    import doctest
    import importlib

    mod = importlib.import_module(module)
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, report=True)
    assert result.attempted > 0, f"{module} has no examples to run"
    assert result.failed == 0, f"{module}: {result.failed} of {result.attempted} examples failed (see above)"
