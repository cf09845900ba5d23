"""The documentation site and the README as its front page.

``mkdocs build --strict`` (a broken link or anchor, a page left out of the nav, a
mkdocstrings reference to a name that does not exist: each is a warning, so a failure),
the built site fetching nothing from the network, the README's length and its links.
The code blocks of the pages are run by ``tests/test_docs_blocks.py``.
"""

from __future__ import annotations

import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "-f",
         str(ROOT / "mkdocs.yml"), "-d", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
        env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


@pytest.mark.slow
def test_mkdocs_build_strict_passes_and_builds_every_page(site):
    nav = re.findall(r":\s+([\w./-]+\.(?:md|ipynb))\s*$", (ROOT / "mkdocs.yml").read_text(), re.M)
    assert len(nav) >= 18, nav
    for page in nav:
        built = site / ("index.html" if page == "index.md" else
                        f"{page.rsplit('.', 1)[0]}/index.html")
        assert built.is_file(), page
    api = (site / "api" / "index.html").read_text()
    for name in ("twinrotor.simulation.run.simulate", "twinrotor.simulation.batch.simulate_batch",
                 "twinrotor.compare.compare", "twinrotor.montecarlo.run_montecarlo",
                 "twinrotor.identify.core.identify", "twinrotor.linearize.linearize",
                 "twinrotor.gym.env.TwinRotorEnv"):
        assert f'id="{name}"' in api, name
    assert "| `[simulation]` | `dt` |" not in (site / "configuration" / "index.html").read_text()
    assert "<td><code>dt</code></td>" in (site / "configuration" / "index.html").read_text()


class _Assets(HTMLParser):
    """Every URL a browser would fetch by itself: script src, link href, img src."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag in ("script", "img", "iframe") and a.get("src"):
            self.urls.append(a["src"])
        if tag == "link" and a.get("rel") not in ("canonical",) and a.get("href"):
            self.urls.append(a["href"])


@pytest.mark.slow
def test_the_site_fetches_nothing_from_the_network(site):
    # `mkdocs serve` must work offline: no web fonts, no CDN script or stylesheet. (The
    # notebook page carries nbconvert's mermaid loader, whose import of a CDN module runs
    # only when the page holds a mermaid diagram; the tutorial has none.)
    remote = {}
    for page in site.rglob("*.html"):
        parser = _Assets()
        parser.feed(page.read_text())
        bad = [u for u in parser.urls if re.match(r"(https?:)?//", u)]
        if bad:
            remote[str(page.relative_to(site))] = bad
    assert remote == {}
    assert "fonts.googleapis" not in (site / "index.html").read_text()
    assert "class=\"mermaid\"" not in (site / "tutorial" / "index.html").read_text()


def test_incoming_doc_fragments_are_not_published():
    text = (ROOT / "mkdocs.yml").read_text()
    assert re.search(r"exclude_docs:\s*\|\s*\n\s+_incoming/", text)


def test_readme_is_a_front_page_of_at_most_200_lines():
    lines = README.read_text().splitlines()
    assert len(lines) <= 200, len(lines)
    text = README.read_text()
    assert 'pip install -e ".[test]" && python -m pytest -q' in text
    assert "pip install . && twinrotor simulate" in text


def test_readme_links_and_images_point_to_files_that_exist():
    text = README.read_text()
    targets = re.findall(r"\]\(([^)\s]+)\)", text)
    local = [t.split("#")[0] for t in targets if not re.match(r"[a-z]+:", t) and t[0] != "#"]
    assert len(local) >= 15, local
    missing = [t for t in local if not (ROOT / t).exists()]
    assert missing == []
    pages = {p.name for p in (ROOT / "docs").glob("*.md")}
    linked = {Path(t).name for t in local if t.startswith("docs/") and t.endswith(".md")}
    # the front page links every page of the site (the index and changelog aside)
    assert pages - linked <= {"index.md", "changelog.md"}, sorted(pages - linked)
