"""The student edition (scripts/student.sh): the same chapters, every exercise kept, every solution gone.

Run after both builds, with ``QUADTANK_HTML`` and ``QUADTANK_STUDENT_HTML`` pointing at their
``html`` folders (``scripts/test.sh`` does this).
"""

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
