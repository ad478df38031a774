"""The documentation's relative links resolve, and the README stays a front page.

Every markdown link `[text](path)` and image `![alt](path)` in README.md and docs/*.md that is not http(s) or mailto
must name an existing file (relative to the page); a `#anchor` into a markdown file (or into the page itself) must
name one of its headings under GitHub's slug rule. Links inside code (fenced blocks, inline code spans) are text, not
links, and are ignored.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
MAX_README_LINES = 250
PREREGISTRATION = "### Table 2 v2: protocol and reading (written 2026-12-25, before any v2 run was trained)"

FENCE = re.compile(r"^\s*(```|~~~)")
INLINE_CODE = re.compile(r"(`+)(.+?)\1")
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
EXTERNAL = ("http://", "https://", "mailto:")


def prose_lines(text: str) -> list[str]:
    """The page's lines outside fenced code blocks (lines inside are returned empty, so numbers stay)."""
    out, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            out.append("")
        else:
            out.append("" if fenced else line)
    return out


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: markup dropped, lowercase, punctuation but hyphens and spaces (and
    underscores, word characters) removed, each space a hyphen."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links and images: their text
    text = re.sub(r"<[^>]+>", "", text)  # inline html
    text = text.lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """The anchors of a markdown page's headings (repeated headings get -1, -2, ... as on GitHub)."""
    seen: dict[str, int] = {}
    found = set()
    for line in prose_lines(page.read_text(encoding="utf-8")):
        match = HEADING.match(line)
        if not match:
            continue
        base = slug(match.group(2))
        n = seen.get(base, 0)
        seen[base] = n + 1
        found.add(base if n == 0 else f"{base}-{n}")
    return found


def links(page: Path) -> list[tuple[int, str]]:
    """(line number, target) of every link and image outside code on the page."""
    out = []
    for number, line in enumerate(prose_lines(page.read_text(encoding="utf-8")), start=1):
        line = INLINE_CODE.sub("code", line)
        out += [(number, m.group(1)) for m in LINK.finditer(line)]
    return out


def broken_links(page: Path, root: Path = ROOT) -> list[str]:
    """One line per link on `page` whose file or heading is missing."""
    problems = []
    for number, target in links(page):
        if target.startswith(EXTERNAL):
            continue
        path, _, anchor = target.partition("#")
        where = f"{page.relative_to(root)}:{number}: {target}"
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            problems.append(f"{where}: no such file")
            continue
        if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            problems.append(f"{where}: no heading with anchor #{anchor} in {dest.relative_to(root)}")
    return problems


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page: Path):
    assert broken_links(page) == []


def test_docs_exist_and_are_linked_from_readme():
    docs = {p for p in PAGES if p != README}
    assert docs, "docs/*.md: no pages"
    linked = {(ROOT / t.partition("#")[0]).resolve() for _, t in links(README) if not t.startswith(EXTERNAL)}
    assert sorted(str(p.relative_to(ROOT)) for p in docs - linked) == []


def test_readme_is_a_front_page():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= MAX_README_LINES, f"README.md has {len(lines)} lines; move reference text into docs/"
    assert PREREGISTRATION in lines


@pytest.mark.parametrize(
    ("heading", "anchor"),
    [
        ("Table 1: the generation benchmark", "table-1-the-generation-benchmark"),
        ("The sweep (`python -m catbench bench training`)", "the-sweep-python--m-catbench-bench-training"),
        ("The closed-loop agent (`--agent closed_loop`)", "the-closed-loop-agent---agent-closed_loop"),
        ("Scoring the opponent's candidates (`catbench.adversary.cat`)",
         "scoring-the-opponents-candidates-catbenchadversarycat"),
        ("Pre-registered contrasts (written 2026-12-18, before seeds 3 and 4 were trained or read)",
         "pre-registered-contrasts-written-2026-12-18-before-seeds-3-and-4-were-trained-or-read"),
        ("See [the docs](docs/x.md) — 4 × 3", "see-the-docs--4--3"),
    ],
)  # fmt: skip
def test_slug_follows_github(heading: str, anchor: str):
    assert slug(heading) == anchor


def test_checker_finds_broken_links(tmp_path: Path):
    page = tmp_path / "page.md"
    (tmp_path / "other.md").write_text("# Other page\n\n## A section\n", encoding="utf-8")
    page.write_text(
        "# Title\n[ok](other.md#a-section) [self](#title) ![img](other.md) [web](https://example.com/x)\n"
        "[gone](missing.md) [bad](other.md#no-such) `[code](missing.md)`\n```\n[fenced](missing.md)\n```\n",
        encoding="utf-8",
    )
    assert broken_links(page, root=tmp_path) == [
        "page.md:3: missing.md: no such file",
        "page.md:3: other.md#no-such: no heading with anchor #no-such in other.md",
    ]
