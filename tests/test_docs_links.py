"""Every relative link of README.md and docs/ names a file of the checkout, and every #anchor into a
Markdown page names one of its headings (GitHub's rule: lower case, punctuation dropped, spaces
to hyphens). Links to the web are not fetched."""

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.M | re.S)


def anchors(page: pathlib.Path) -> set[str]:
    out = set()
    for line in FENCE.sub("", page.read_text(encoding="utf-8")).splitlines():
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            text = re.sub(r"[`*_]|\[([^\]]*)\]\([^)]*\)", r"\1", m.group(1)).strip().lower()
            slug = re.sub(r"[^\w\- ]", "", text, flags=re.U).replace(" ", "-")
            n, s = 1, slug
            while s in out:
                s, n = f"{slug}-{n}", n + 1
            out.add(s)
    return out


def links(page: pathlib.Path):
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    for m in LINK.finditer(text):
        target = m.group(1)
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        yield target


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    bad = []
    for target in links(page):
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{target}: no heading #{anchor} in {dest.relative_to(ROOT)}")
        elif ROOT not in dest.parents and dest != ROOT:
            bad.append(f"{target}: outside the checkout")
    assert not bad, bad


def test_the_check_finds_a_broken_link(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# A title\n\n[ok](#a-title) [gone](nope.md) [bad anchor](p.md#other)\n"
                    "```\n[in a code block](ignored.md)\n```\n")
    found = [t for t in links(page)]
    assert found == ["#a-title", "nope.md", "p.md#other"]
    assert anchors(page) == {"a-title"}
