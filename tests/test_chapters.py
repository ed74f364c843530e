"""The chapters read as a textbook: short visible calls into the package, no reporting layer of their own.

Checked on the MyST sources: no function defined in a chapter, no assertion
(the paper-scale checks live in ``tests/test_book.py``), no direct ``glue``
call (a chapter glues what :mod:`quadtank.report` returns, tables whole),
no retyped label dictionaries, short hidden cells, and prose that speaks to
readers rather than about how the project is run.
"""

import re
from pathlib import Path

import pytest

BOOK = Path(__file__).resolve().parent.parent / "book"
CHAPTERS = sorted(p for p in BOOK.rglob("*.md") if p.read_text().startswith("---\njupytext:"))
#: Longest hidden (remove-cell) code cell a chapter may have [lines].
HIDDEN_MAX = 15
#: Largest share of a chapter's code lines that may sit in hidden cells (its first, set-up cell not counted).
HIDDEN_SHARE = 0.25
#: Reference values that are verdict words: a chapter states the numbers, or glues a whole sentence.
VERDICT_WORDS = {"yes", "no", "supported", "not supported", "below", "not below", "lower", "higher"}


def _cells(path):
    """(tags line, code lines) of every executed code cell."""
    out, inside, lines = [], False, []
    for line in path.read_text().splitlines():
        if line.startswith("```{code-cell}"):
            inside, lines = True, []
        elif inside and line == "```":
            out.append(lines)
            inside = False
        elif inside:
            lines.append(line)
    return out


def test_there_are_chapters():
    assert len(CHAPTERS) >= 7


@pytest.mark.parametrize("path", CHAPTERS, ids=lambda p: p.name)
def test_code_cells_are_calls_not_a_reporting_layer(path):
    for lines in _cells(path):
        code = [ln for ln in lines if not ln.startswith(":")]
        text = "\n".join(code)
        assert not re.search(r"^\s*def \w+\(", text, re.M), f"{path.name}: a function is defined in a chapter:\n{text}"
        assert not re.search(r"^\s*assert\b", text, re.M), f"{path.name}: an assertion in a chapter:\n{text}"
        assert not re.search(r"(?<![.\w])glue\(", text), f"{path.name}: a direct glue() call:\n{text}"
        assert not re.search(r"^LABEL\s*=", text, re.M), f"{path.name}: labels retyped instead of the registry"
        hidden = any("remove-cell" in ln for ln in lines if ln.startswith(":tags:"))
        body = [ln for ln in code if ln.strip()]
        assert not hidden or len(body) <= HIDDEN_MAX, f"{path.name}: a hidden cell of {len(body)} lines:\n{text}"


@pytest.mark.parametrize("path", CHAPTERS, ids=lambda p: p.name)
def test_the_reader_sees_the_code_that_computes(path):
    """At most a quarter of the code lines (comments and blank lines aside) are hidden, the set-up cell aside."""
    shown = hidden = 0
    for lines in _cells(path)[1:]:
        body = [ln for ln in lines if not ln.startswith(":") and ln.strip() and not ln.strip().startswith("#")]
        if any("remove-cell" in ln or "remove-input" in ln for ln in lines if ln.startswith(":tags:")):
            hidden += len(body)
        else:
            shown += len(body)
    assert hidden <= HIDDEN_SHARE * (shown + hidden), f"{path.name}: {hidden} of {shown + hidden} code lines hidden"


@pytest.mark.parametrize("path", CHAPTERS + sorted(BOOK.glob("intro.md")), ids=lambda p: p.name)
def test_prose_speaks_to_readers(path):
    text = path.read_text()
    for pattern in (r"\bthe issue\b", r"\bissue's\b", r"\btargets? (of|from) the\b", r"\bthe chapter asserts\b",
                    r"\ba test in the chapter\b", r"\bstretch target\b", r"\bthe tests\b", r"\ba test of the package\b",
                    r"\ba test checks\b", r"\bunit tests? (check|require)"):
        assert not re.search(pattern, _prose(text), re.I), f"{path.name} speaks of the project: {pattern}"


def _prose(text: str) -> str:
    """The markdown of a chapter without its code cells and code blocks."""
    return re.sub(r"^(`{3,})[^\n]*\n.*?^\1\s*$", "", text, flags=re.M | re.S)


@pytest.mark.parametrize("path", CHAPTERS, ids=lambda p: p.name)
def test_no_machine_time_is_typed_into_a_chapter(path):
    """A chapter's running time is glued from the build or left to the execution page."""
    prose = _prose(path.read_text())
    for pattern in (r"re-execut\w* (it|the chapter) (takes|costs) (about|well|under)", r"\d+(\.\d+)? minutes on a",
                    r"\b\d+(\.\d+)? ?(µs|ms|microseconds?|milliseconds?)\b(?! ?\})"):
        hit = re.search(pattern, prose, re.I)
        assert not hit, f"{path.name} types a measured time: {hit.group(0)!r}"


def test_no_verdict_word_is_glued_inside_a_sentence():
    """A glued key whose value is a verdict word may stand in a table cell, never inside a sentence."""
    import json

    reference = json.loads((BOOK.parent / "tests" / "reference" / "findings.json").read_text())
    words = {k for figures in reference.values() for k, v in figures.items()
             if isinstance(v, str) and v.strip().lower() in VERDICT_WORDS}
    for path in CHAPTERS:
        for line in _prose(path.read_text()).splitlines():
            if line.lstrip().startswith("|"):
                continue  # a table row
            for key in re.findall(r"\{glue:text\}`([^`:]+)", line):
                assert key not in words, f"{path.name}: the verdict {key!r} is glued inside a sentence: {line.strip()}"


#: Widest line of code a page shows [characters]: what the text column holds without a scroll bar.
CODE_WIDTH = 79


@pytest.mark.parametrize("path", sorted(BOOK.rglob("*.md")), ids=lambda p: p.name)
def test_every_line_of_code_a_page_shows_fits_the_column(path):
    """Visible code cells, and fenced code blocks of every page, at most 79 characters a line."""
    wide, inside, hidden, fence = [], False, False, None
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        block = re.fullmatch(r"(`{3,})[A-Za-z][\w+-]*", line)  # a fenced block with a language: ```bash
        if not inside and block:
            inside, hidden, fence = True, False, block.group(1)
        elif not inside and line.startswith("```{code-cell}"):
            inside, hidden, fence = True, False, "```"
        elif inside and line == fence:
            inside = False
        elif inside and line.startswith(":tags:"):
            hidden = "remove-cell" in line or "remove-input" in line
        elif inside and not hidden and len(line) > CODE_WIDTH:
            wide.append(f"{path.name}:{number}: {len(line)}: {line}")
    assert not wide, "\n".join(wide)


@pytest.mark.parametrize("path", [p for p in CHAPTERS if p.parent == BOOK], ids=lambda p: p.name)
def test_ruff_finds_nothing_in_a_chapters_code(path, tmp_path):
    """Every code cell of a chapter, as jupytext writes it as a script, passes ruff (no unused import, no lambda
    bound to a name, no undefined name); a notebook's trailing semicolon and its later imports are allowed."""
    import subprocess
    import sys

    script = tmp_path / f"{path.stem}.py"
    subprocess.run([sys.executable, "-m", "jupytext", "--quiet", "--to", "py:percent", "-o", str(script),
                    str(path)], check=True)
    ruff = Path(sys.executable).with_name("ruff")
    run = subprocess.run([str(ruff), "check", "--isolated", "--select", "E,F,W", "--ignore", "E501,E703,E402",
                          "--output-format", "concise", str(script)], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr


def test_the_api_reference_covers_every_folder_of_the_package():
    """Each folder of the package has its ``quadtank-api`` page section (the directive walks its modules)."""
    package = BOOK.parent / "quadtank"
    folders = {p.name for p in package.iterdir() if (p / "__init__.py").exists()}
    shown = set()
    for page in (BOOK / "reference").glob("*.md"):
        shown |= set(re.findall(r"^```\{quadtank-api\} (\w+)$", page.read_text(), re.M))
    assert shown == folders, f"folders without a reference page: {folders - shown}; unknown: {shown - folders}"
