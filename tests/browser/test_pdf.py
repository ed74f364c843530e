"""The PDF edition (``_build/pdf/quadtank.pdf``), read back with poppler's tools.

Run after ``scripts/book.sh``, with ``QUADTANK_PDF``, ``QUADTANK_SINGLEHTML`` and
``QUADTANK_HTML`` pointing at the PDF, the single-page build it was printed from and the
HTML build (``scripts/test.sh`` does this). Every chapter's title is in it, no formula is left
as raw TeX, and every figure of the book is embedded at its own resolution.
"""

import os
import re
import struct
import subprocess
from pathlib import Path

import pytest

PDF = os.environ.get("QUADTANK_PDF")
SINGLE = os.environ.get("QUADTANK_SINGLEHTML")
HTML = os.environ.get("QUADTANK_HTML")
if not (PDF and SINGLE and HTML):
    pytest.skip("QUADTANK_PDF, QUADTANK_SINGLEHTML and QUADTANK_HTML must point at the builds", allow_module_level=True)

#: What a formula MathJax did not typeset would leave in the text.
RAW_TEX = re.compile(r"\$\$|\\(frac|begin|end|mathrm|mathcal|text|hat|dot|sqrt|sum|left|right|qquad)\b")
TOC = Path(__file__).resolve().parents[2] / "_toc.yml"


def _run(*args) -> str:
    return subprocess.run(args, check=True, capture_output=True, text=True, timeout=300).stdout


@pytest.fixture(scope="module")
def text():
    assert Path(PDF).is_file(), f"{PDF} does not exist: run bash scripts/book.sh"
    return re.sub(r"\s+", " ", _run("pdftotext", PDF, "-"))


def _chapter_titles() -> dict:
    pages = re.findall(r"file:\s*(\S+)", TOC.read_text())
    titles = {}
    for page in pages:
        html = (Path(HTML) / f"{page}.html").read_text(encoding="utf-8")
        # the page's own title: the first heading of its article (the theme prints another one)
        title = re.search(r"<h1[^>]*>(.*?)<a class=\"headerlink\"", html[html.index("<article"):], re.S)
        assert title, f"{page}: no title"
        titles[page] = re.sub(r"\s+", " ", re.sub(r"<[^>]+>", "", title.group(1))).strip()
    return titles


def test_every_page_of_the_book_is_in_the_pdf(text):
    titles = _chapter_titles()
    assert len(titles) >= 20
    missing = [f"{page}: {title!r}" for page, title in titles.items()
               if title.replace("&amp;", "&") not in text]
    assert not missing, f"titles not in the PDF: {missing}"


def test_the_pdf_opens_with_its_contents(text):
    info = _run("pdfinfo", PDF)
    pages = int(re.search(r"Pages:\s+(\d+)", info).group(1))
    assert pages >= 50, f"{pages} pages"
    first = re.sub(r"\s+", " ", _run("pdftotext", "-f", "1", "-l", "1", PDF, "-"))
    assert "Contents" in first and "Theory: MPC" in first and "Bibliography" in first, first[:400]


def test_no_formula_is_left_as_raw_tex(text):
    raw = sorted({m.group(0) for m in RAW_TEX.finditer(text)})
    assert not raw, f"raw TeX in the PDF: {raw}"


def _png_size(path: Path) -> tuple:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", head[16:24])


def test_every_figure_is_embedded_at_its_resolution():
    page = next(Path(SINGLE).glob("**/intro.html")).read_text(encoding="utf-8")
    figures = sorted(set(re.findall(r'<img[^>]*src="([^"]*_images/[^"]+\.png)"', page)))
    assert len(figures) >= 15, f"{len(figures)} figures in the single page"
    embedded = {tuple(map(int, row.split()[3:5])) for row in _run("pdfimages", "-list", PDF).splitlines()[2:]
                if row.split()[2] == "image"}
    sizes = {src: _png_size(Path(SINGLE) / src[src.index("_images/"):]) for src in figures}
    missing = [src for src, size in sizes.items() if size not in embedded]
    assert not missing, f"figures not embedded in the PDF: {missing}"
