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


@pytest.mark.parametrize("path", CHAPTERS + sorted(BOOK.glob("intro.md")), ids=lambda p: p.name)
def test_prose_speaks_to_readers(path):
    text = path.read_text()
    for pattern in (r"\bthe issue\b", r"\bissue's\b", r"\btargets? (of|from) the\b", r"\bthe chapter asserts\b",
                    r"\ba test in the chapter\b", r"\bstretch target\b"):
        assert not re.search(pattern, text, re.I), f"{path.name} speaks of the project: {pattern}"
