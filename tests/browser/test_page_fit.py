"""Every page of both editions fits its reader's screen, and its outputs read as text.

Run after both builds, with ``QUADTANK_HTML`` and ``QUADTANK_STUDENT_HTML`` pointing at their
``html`` folders (``scripts/test.sh`` does this).

- At 1280 px no table, code block, output, display equation, figure or image is wider than
  the text column (it would hide behind a scroll bar), once MathJax has typeset the page.
- At a 390 px phone width no page scrolls sideways (a wide block may scroll inside its own box).
- An executed cell's output is never a warning, a library path, a traceback, a numpy repr
  (``np.float64(...)``, ``array(...)``), a dict's repr where a table belongs, or a float
  printed to its last digit.
"""

import functools
import html
import http.server
import os
import re
import threading
from pathlib import Path

import pytest

EDITIONS = {name: os.environ.get(var) for name, var in
            (("main", "QUADTANK_HTML"), ("student", "QUADTANK_STUDENT_HTML"))}
if not all(EDITIONS.values()):
    pytest.skip("QUADTANK_HTML and QUADTANK_STUDENT_HTML must point at the two builds", allow_module_level=True)
PAGES = {name: sorted(p.relative_to(root).as_posix() for p in Path(root).glob("book/**/*.html"))
         for name, root in EDITIONS.items()}

#: Everything a reader sees that must fit the column, and how much it may exceed it [px] (rounding).
WIDE = "table, pre, div.math, mjx-container[display='true'], img, figure, div.cell_output, div.highlight"
SLACK = 1
#: In the page: the text column's width and every block wider than it.
MEASURE = """([selector, slack]) => {
  const column = document.querySelector('article.bd-article').getBoundingClientRect();
  const out = [];
  for (const el of document.querySelectorAll('article.bd-article ' + selector.split(', ').join(', article.bd-article '))) {
    const box = el.getBoundingClientRect();
    if (box.width === 0) continue;
    const width = Math.max(el.scrollWidth, box.width);
    if (width > column.width + slack || box.right > column.right + slack)
      out.push(`${el.tagName.toLowerCase()} ${Math.round(width)} px: ${(el.textContent || el.src || '').trim().slice(0, 60)}`);
  }
  return {column: column.width, wide: out, page: document.documentElement.scrollWidth, screen: innerWidth};
}"""


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def servers():
    running = {}
    for name, root in EDITIONS.items():
        httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_QuietHandler, directory=root))
        threading.Thread(target=httpd.serve_forever, daemon=True).start()
        running[name] = httpd
    yield {name: f"http://127.0.0.1:{h.server_address[1]}" for name, h in running.items()}
    for httpd in running.values():
        httpd.shutdown()


@pytest.fixture(scope="module")
def tabs(browser):
    return {width: browser.new_page(viewport={"width": width, "height": 900}) for width in (1280, 390)}


def _measure(tab, url):
    tab.goto(url, wait_until="load")
    if tab.evaluate("() => document.querySelectorAll('span.math, div.math').length"):
        tab.wait_for_function("() => window.MathJax && MathJax.startup && MathJax.startup.document", timeout=30000)
        tab.evaluate("() => MathJax.startup.promise")
    return tab.evaluate(MEASURE, [WIDE, SLACK])


@pytest.mark.parametrize("edition", sorted(EDITIONS))
def test_nothing_is_wider_than_the_column_at_1280_px(tabs, servers, edition):
    bad = []
    for page in PAGES[edition]:
        seen = _measure(tabs[1280], f"{servers[edition]}/{page}")
        assert seen["column"] > 600, f"{page}: a text column of {seen['column']} px"
        bad += [f"{page}: {w}" for w in seen["wide"]]
        if seen["page"] > seen["screen"]:
            bad.append(f"{page}: the page is {seen['page']} px wide")
    assert not bad, f"{len(bad)} blocks wider than the {edition} edition's column:\n" + "\n".join(bad)


@pytest.mark.parametrize("edition", sorted(EDITIONS))
def test_no_page_scrolls_sideways_on_a_phone(tabs, servers, edition):
    bad = []
    for page in PAGES[edition]:
        seen = _measure(tabs[390], f"{servers[edition]}/{page}")
        if seen["page"] > seen["screen"]:
            bad.append(f"{page}: {seen['page']} px on a {seen['screen']} px screen")
    assert not bad, "\n".join(bad)


#: What an output a reader can read never holds.
UNREADABLE = {
    "a warning": re.compile(r"\w*Warning\b"),
    "a library path": re.compile(r"site-packages|/usr/lib/python|\.venv/"),
    "a traceback": re.compile(r"Traceback \(most recent call last\)"),
    "a numpy scalar's repr": re.compile(r"\bnp\.(float|int)\d+\("),
    "an array's repr": re.compile(r"\barray\(\["),
    "a float to its last digit": re.compile(r"\d\.\d{7,}"),
}
OUTPUT = re.compile(r'<div class="output (stderr|stream|text_plain)[^"]*"[^>]*>(.*?)</pre>', re.S)


def _outputs(page: str):
    text = (Path(EDITIONS["main"]) / page).read_text(encoding="utf-8")
    for match in OUTPUT.finditer(text):
        yield match.group(1), html.unescape(re.sub(r"<[^>]+>", "", match.group(2))).strip()


@pytest.mark.parametrize("page", PAGES["main"])
def test_every_output_reads_as_text(page):
    bad = []
    for kind, text in _outputs(page):
        if kind == "stderr":
            bad.append(f"stderr reached the page: {text[:120]!r}")
        if text.startswith("{"):
            bad.append(f"a dict's repr where a table belongs: {text[:120]!r}")
        bad += [f"{what}: {text[:120]!r}" for what, pattern in UNREADABLE.items() if pattern.search(text)]
    assert not bad, f"{page}:\n" + "\n".join(bad)


def test_the_output_check_sees_the_outputs():
    # the pattern reads the outputs this build writes: a page that prints must have some
    kinds = [kind for kind, _ in _outputs("book/plant.html")]
    assert "stream" in kinds, kinds
