"""The built HTML book, opened in headless Debian Chromium.

Run after a build, with ``QUADTANK_HTML`` pointing at ``_build/html`` (``scripts/test.sh``
does this). Every page must load without JavaScript errors and without reaching outside this
machine, every image must load, every formula must be typeset by the bundled MathJax, and every
internal link and anchor must resolve.
"""

import argparse
import functools
import html
import http.server
import os
import re
import threading
from pathlib import Path
from urllib.parse import unquote, urldefrag, urlparse

import pytest

HTML = os.environ.get("QUADTANK_HTML")
if not HTML:
    pytest.skip("QUADTANK_HTML is not set: build the book and point it at _build/html", allow_module_level=True)

ROOT = Path(HTML).resolve()
PAGES = sorted(p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*.html") if "_static" not in p.parts)
CHAPTERS = ["book/intro.html", "book/theory.html", "book/plant.html", "book/identification.html",
            "book/generalisation.html", "book/collocation.html", "book/nmpc.html",
            "book/statistics.html", "book/robustness.html", "book/offsetfree.html",
            "book/nonminimum.html", "book/nonminimum_study.html", "book/assignments/index.html",
            "book/assignments/edmd.html", "book/assignments/dictionary.html", "book/assignments/nmpc_tuning.html",
            "book/assignments/significance.html", "book/assignments/offset_free.html", "book/teaching.html",
            "book/execution.html", "book/bibliography.html"]
#: Pages that are notebooks: each offers its .ipynb in the download menu.
NOTEBOOKS = [p for p in CHAPTERS if p.split("/")[-1] not in ("intro.html", "index.html", "teaching.html",
                                                             "execution.html", "bibliography.html")]


@pytest.fixture(scope="module")
def server():
    handler = functools.partial(_QuietHandler, directory=str(ROOT))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def test_book_has_its_chapters():
    assert ROOT.is_dir(), f"{ROOT} does not exist: build the book first"
    for page in CHAPTERS:
        assert page in PAGES, f"{page} missing from the build"


@pytest.mark.parametrize("page", NOTEBOOKS)
def test_every_notebook_page_offers_its_notebook(page):
    import nbformat

    html = (ROOT / page).read_text(encoding="utf-8")
    link = re.search(r'href="([^"]+\.ipynb)"', html)
    assert link, f"{page} has no .ipynb download"
    target = (ROOT / page).parent / unquote(link.group(1))
    nb = nbformat.read(str(target.resolve()), as_version=4)
    nbformat.validate(nb)
    assert sum(c.cell_type == "code" for c in nb.cells) >= 2, f"{target} has no code"


def test_the_execution_page_times_every_chapter_of_this_build():
    html = (ROOT / "book" / "execution.html").read_text(encoding="utf-8")
    assert "Run Time (s)" in html
    for chapter in ("theory", "plant", "identification", "generalisation", "collocation", "nmpc", "statistics", "robustness",
                    "offsetfree", "nonminimum", "nonminimum_study"):
        row = re.search(rf">book/{chapter}</span>.*?</tr>", html, re.S)
        assert row, f"{chapter} has no row in the execution table"
        times = re.findall(r"<td[^>]*>\s*(?:<p>)?\s*([0-9]+\.?[0-9]*)\s*(?:</p>)?\s*</td>", row.group(0))
        assert times and float(times[-1]) > 0, f"{chapter}: no run time in {row.group(0)[:300]}"
        assert "✅" in row.group(0), f"{chapter} did not execute cleanly"


def _visit(browser, server, page):
    tab = browser.new_page()
    errors, outside = [], []
    tab.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
    tab.on("console", lambda msg: errors.append(f"console: {msg.text}") if msg.type == "error" else None)

    def route(r):
        if r.request.url.startswith(server):
            return r.continue_()
        outside.append(r.request.url)
        return r.abort()

    tab.route("**/*", route)
    response = tab.goto(f"{server}/{page}", wait_until="load")
    return tab, response, errors, outside


@pytest.mark.parametrize("page", PAGES)
def test_page_loads_cleanly(browser, server, page):
    tab, response, errors, outside = _visit(browser, server, page)
    try:
        assert response is not None and response.ok, f"{page}: HTTP {response and response.status}"
        tab.wait_for_load_state("networkidle")
        # images
        broken = tab.eval_on_selector_all(
            "img", "imgs => imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)")
        assert not broken, f"{page}: images that did not load: {broken}"
        # math: wait for MathJax, then every formula must hold a typeset container and no error
        n_math = tab.eval_on_selector_all("span.math, div.math", "els => els.length")
        if n_math:
            tab.wait_for_function("() => window.MathJax && MathJax.startup && MathJax.startup.document", timeout=30000)
            tab.evaluate("() => MathJax.startup.promise")
            untypeset = tab.eval_on_selector_all(
                "span.math, div.math", "els => els.filter(e => !e.querySelector('mjx-container')).length")
            assert untypeset == 0, f"{page}: {untypeset} of {n_math} formulas not rendered"
            assert tab.eval_on_selector_all("mjx-merror", "els => els.length") == 0, f"{page}: MathJax errors"
        assert not errors, f"{page}: JavaScript errors: {errors}"
        assert not outside, f"{page}: requests outside the book (offline build must not need them): {outside}"
    finally:
        tab.close()


def test_figures_and_tables_are_numbered(browser, server):
    tab, _, _, _ = _visit(browser, server, "book/plant.html")
    try:
        figs = tab.eval_on_selector_all("figure img, div.figure img", "els => els.length")
        captions = tab.eval_on_selector_all("span.caption-number", "els => els.map(e => e.textContent.trim())")
        assert figs >= 4, f"expected at least 4 figures on the plant chapter, found {figs}"
        assert sum(c.startswith("Fig.") for c in captions) >= 4, captions
        assert sum(c.startswith("Table") for c in captions) >= 3, captions
        # cross references resolved into numbers
        refs = tab.eval_on_selector_all("a.reference.internal span.std-numref", "els => els.map(e => e.textContent)")
        assert refs and all(re.match(r"(Fig\.|Table) \d", r) for r in refs), refs
    finally:
        tab.close()


def _ids(path: Path) -> set:
    return set(re.findall(r'\bid="([^"]+)"', path.read_text(encoding="utf-8")))


def test_internal_links_resolve():
    """Every relative link points at a file of the build, and every #anchor exists there."""
    bad = []
    for page in PAGES:
        src = ROOT / page
        html = src.read_text(encoding="utf-8")
        for href in re.findall(r'<a\s[^>]*href="([^"]+)"', html):
            if urlparse(href).scheme or href.startswith(("//", "mailto:")):
                continue
            target, frag = urldefrag(unquote(href))
            dest = (src.parent / target).resolve() if target else src
            if dest.is_dir():
                dest = dest / "index.html"
            if not dest.exists():
                bad.append(f"{page}: {href} (no file)")
            elif frag and dest.suffix == ".html" and frag not in _ids(dest):
                bad.append(f"{page}: {href} (no anchor)")
    assert not bad, "\n".join(bad)


def test_the_command_line_reference_is_what_help_prints():
    from quadtank.cli.main import build_parser

    page = html.unescape(re.sub(r"<[^>]+>", "", (ROOT / "book" / "reference" / "cli.html").read_text(encoding="utf-8")))
    todo = [("quadtank", build_parser())]
    while todo:
        name, parser = todo.pop(0)
        assert f"usage: {name}" in page, f"{name} is not in the command-line reference"
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                todo += [(f"{name} {sub}", p) for sub, p in action.choices.items()]
    for option in ("--scenario", "--controllers", "--secret-file", "--scheduler"):
        assert option in page


def test_chapter_code_links_to_the_api_reference():
    # every name in a chapter's code links to its entry: sphinx-codeautolink
    for page in ("book/plant.html", "book/nmpc.html", "book/identification.html"):
        text = (ROOT / page).read_text(encoding="utf-8")
        links = set(re.findall(r'class="sphinx-codeautolink-a" href="([^"]+)"', text))
        outside = sorted(href for href in links if not re.match(r"(\.\./)*book/reference/(api_\w+|index)\.html#", href))
        assert len(links) >= 10 and not outside, (page, len(links), outside[:5])
