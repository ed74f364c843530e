"""The student edition (scripts/student.sh): the same chapters, every exercise kept, every solution gone.

Run after both builds, with ``QUADTANK_HTML`` and ``QUADTANK_STUDENT_HTML`` pointing at their
``html`` folders (``scripts/test.sh`` does this).
"""

import html
import os
import re
from pathlib import Path

import pytest

MAIN = os.environ.get("QUADTANK_HTML")
STUDENT = os.environ.get("QUADTANK_STUDENT_HTML")
if not (MAIN and STUDENT):
    pytest.skip("QUADTANK_HTML and QUADTANK_STUDENT_HTML must point at the two builds", allow_module_level=True)

PAGES = ["book/theory.html", "book/identification.html", "book/generalisation.html",
         "book/collocation.html",
         "book/nmpc.html", "book/statistics.html", "book/robustness.html",
         "book/offsetfree.html", "book/nonminimum.html",
         "book/nonminimum_study.html", "book/assignments/edmd.html", "book/assignments/dictionary.html",
         "book/assignments/nmpc_tuning.html", "book/assignments/significance.html", "book/assignments/offset_free.html"]
SOLUTION = re.compile(r'<div[^>]*class="[^"]*\bsolution\b')
EXERCISE = re.compile(r'<div[^>]*class="[^"]*\bexercise\b')


@pytest.mark.parametrize("page", PAGES)
def test_solutions_are_removed_and_exercises_kept(page):
    main = (Path(MAIN) / page).read_text(encoding="utf-8")
    student = (Path(STUDENT) / page).read_text(encoding="utf-8")
    n_ex = len(EXERCISE.findall(main))
    assert n_ex >= 1 and len(SOLUTION.findall(main)) >= 1, f"{page}: the main edition has no exercises/solutions"
    assert len(EXERCISE.findall(student)) == n_ex, f"{page}: exercises lost in the student edition"
    assert not SOLUTION.findall(student), f"{page}: a solution survived in the student edition"


@pytest.mark.parametrize("page", PAGES)
def test_the_student_notebooks_have_no_solution(page):
    import nbformat

    html = (Path(STUDENT) / page).read_text(encoding="utf-8")
    link = re.search(r'href="([^"]+\.ipynb)"', html)
    assert link, f"{page}: the student edition offers no notebook"
    nb = nbformat.read(str(((Path(STUDENT) / page).parent / link.group(1)).resolve()), as_version=4)
    text = "\n".join(c.source for c in nb.cells)
    assert "{solution}" not in text, f"{page}: a solution survived in the student notebook"
    if "/assignments/" in page:  # the released notebook: its checks stay with the instructor
        tags = [t for c in nb.cells for t in c.metadata.get("tags", [])]
        assert "answer" in tags and "check" not in tags and "assignments.check(" not in text


def test_student_edition_keeps_the_computed_results():
    # the figures and glued numbers come from the executed chapters of the main build
    page = (Path(STUDENT) / "book/nmpc.html").read_text(encoding="utf-8")
    assert "<img" in page and "tab-v-seed0" in page


SOURCES = Path(__file__).resolve().parents[2] / "book"


def _solution_lines() -> set:
    """A long line of every solution block of the book's sources that appears nowhere outside such a block."""
    inside, outside = [], []
    for md in SOURCES.rglob("*.md"):
        depth = None
        for line in md.read_text(encoding="utf-8").splitlines():
            fence = re.match(r"^(`{3,}|:{3,})\{solution\}", line)
            if depth is None and fence:
                depth = fence.group(1)
                block = []
                inside.append(block)
                continue
            if depth is not None and line.strip() == depth:
                depth = None
                continue
            (block if depth is not None else outside).append(line.strip())
    common = set(outside)
    found = set()
    for block in inside:
        lines = sorted((x for x in block if len(x) >= 30 and x not in common), key=len, reverse=True)
        if lines:
            found.add(lines[0])
    return found


def test_no_student_artifact_holds_a_solution():
    """Every file of the student edition, pages, sources, notebooks and search index, is free of every solution."""
    lines = _solution_lines()
    assert len(lines) >= 10, "the sources' solution blocks were not found"
    leaks = []
    for path in Path(STUDENT).rglob("*"):
        if not path.is_file() or path.suffix not in (".html", ".md", ".ipynb", ".txt", ".js", ".json", ".py"):
            continue
        text = html.unescape(path.read_text(encoding="utf-8", errors="replace"))
        if "{solution}" in text:
            leaks.append(f"{path.relative_to(STUDENT)}: a {{solution}} directive")
        text = text.replace("\\n", "\n").replace('\\"', '"')  # a notebook's JSON escapes
        leaks += [f"{path.relative_to(STUDENT)}: {line[:60]}" for line in lines if line in text]
    assert not leaks, leaks[:10]
