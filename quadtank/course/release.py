"""Releasing an assignment: student notebooks without solutions, one per student of a roster."""

from __future__ import annotations

import csv
import io
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING

from quadtank.core.files import atomic_write, open_regular
from quadtank.course.catalogue import SOURCES, STUDENT_ID, assignment_named
from quadtank.course.variants import shown_part, student_variant, variant, variant_digest

if TYPE_CHECKING:
    from quadtank.course.catalogue import Assignment

__all__ = ["strip_solutions", "student_notebook", "variant_cell", "read_roster", "read_secret", "release",
           "SECRET_VARIABLE"]

#: The environment variable a course secret may come from (it is removed as soon as it is read).
SECRET_VARIABLE = "QUADTANK_SECRET"


# ----- release ----------------------------------------------------------------------------------------
def _source(a: Assignment, book: Path | None) -> Path:
    path = (SOURCES if book is None else Path(book)) / a.source
    if not path.is_file():
        raise ValueError(f"sources: no {a.source} under {path.parent} (the folder of the assignment notebooks)")
    return path


_SOLUTION = re.compile(r"^(`{3,})\{solution\}[^\n]*\n.*?^\1[ \t]*$\n?", re.M | re.S)

_DIRECTIVE = re.compile(r"^(`{3,})\{(exercise|admonition)\}([^\n]*)\n(.*?)^\1[ \t]*$", re.M | re.S)


def strip_solutions(text: str) -> str:
    """A page's markdown with every solution block of sphinx-exercise taken out.

    Parameters
    ----------
    text : str
        MyST markdown.

    Returns
    -------
    str
        The markdown without solutions.
    """
    return _SOLUTION.sub("", text)


def _plain_markdown(text: str) -> str:
    """MyST as Jupyter renders it: solutions out, exercises and hints as plain markdown."""
    text = _SOLUTION.sub("", text)

    def directive(m):
        body = "\n".join(ln for ln in m.group(4).splitlines() if not ln.startswith(":")).strip()
        head = "**Exercise.**" if m.group(2) == "exercise" else f"**{m.group(3).strip() or 'Note'}.**"
        return f"{head} {body}" if m.group(2) == "exercise" else f"{head}\n\n{body}"

    return _DIRECTIVE.sub(directive, text).strip()


def variant_cell(name: str, variant_: dict) -> str:
    """The source of a notebook's variant cell: the variant's shown part, as a Python literal.

    Parameters
    ----------
    name : str
        An assignment.
    variant_ : dict
        The whole variant.

    Returns
    -------
    str
        ``VARIANT = {...}``, in lines of at most 79 characters.
    """
    import pprint

    body = pprint.pformat(shown_part(name, variant_), width=68, compact=True, sort_dicts=False)
    return "# your variant of this assignment: keep it as it is\nVARIANT = " + body.replace("\n", "\n" + " " * 10)


def student_notebook(name: str, student: str | None = None, variant_: dict | None = None, book: Path | None = None,
                     secret: str | None = None):
    """The student notebook of an assignment: checks and solutions out, the variant's shown part in, answers tagged.

    Parameters
    ----------
    name : str
        An assignment.
    student : str, optional
        The student's id, recorded in the notebook's metadata.
    variant_ : dict, optional
        The student's whole variant (the book's by default).
    book : pathlib.Path, optional
        The folder of the assignment notebooks (the package's by default).
    secret : str, optional
        The course secret the variant was drawn with: it keys the digest the
        notebook's metadata carries (:func:`~quadtank.course.variants.variant_digest`).

    Returns
    -------
    nbformat.NotebookNode
        The notebook.
    """
    import jupytext

    a = assignment_named(name)
    nb = jupytext.read(_source(a, book))
    v = variant(name) if variant_ is None else variant_
    cells, answers = [], 0
    for cell in nb.cells:
        tags = set(cell.get("metadata", {}).get("tags", []))
        if cell.cell_type == "code" and "check" in tags:
            if cells and cells[-1].cell_type == "markdown" and re.fullmatch(r"#+ [^\n]*", cells[-1].source):
                cells.pop()  # the check's heading goes with it
            continue  # hidden checks stay with the instructor
        if cell.cell_type == "markdown":
            cell.source = _plain_markdown(cell.source)
            if not cell.source:
                continue
        if cell.cell_type == "code" and "variant" in tags:
            cell.source = variant_cell(name, v)
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
            answers += "answer" in tags
        cells.append(cell)
    if answers == 0:
        raise ValueError(f"{a.source}: no cell is tagged 'answer'")
    nb.cells = cells
    nb.metadata.pop("jupytext", None)
    nb.metadata.pop("mystnb", None)
    nb.metadata["kernelspec"] = {"display_name": "Python 3", "language": "python", "name": "python3"}
    nb.metadata["quadtank"] = {"assignment": name, "student": student, "variant": variant_digest(name, v, secret)}
    return nb


def read_secret(path) -> str:
    """The course secret from a file only its owner can read (its first line, stripped).

    Parameters
    ----------
    path : str or os.PathLike
        The secret's file: a regular file, not a link, with no permission
        for its group or others (``chmod 600``).

    Returns
    -------
    str
        The secret.
    """
    import stat

    with open_regular(path, "secret-file", follow=False) as fh:
        info = os.fstat(fh.fileno())
        if info.st_mode & 0o077:
            raise ValueError(f"secret-file: {path} may be read by others (mode {stat.S_IMODE(info.st_mode):o}): "
                             "chmod 600 it")
        text = fh.read(4097)
    try:
        lines = text.decode().splitlines() if len(text) <= 4096 else []
    except UnicodeDecodeError:
        raise ValueError(f"secret-file: {path} is not UTF-8 text") from None
    secret = lines[0].strip() if lines else ""
    if not secret:
        raise ValueError(f"secret-file: {path} holds no secret on its first line (or more than 4096 bytes)")
    return secret


#: Largest roster read [bytes].
ROSTER_MAX = 10_000_000


def read_roster(path) -> list:
    """Student ids from a roster CSV: its ``student`` column, named in its header row.

    A roster without that column is refused: its first row would be
    released as a student.

    Parameters
    ----------
    path : str or os.PathLike
        The roster.

    Returns
    -------
    list of str
        The ids, in the roster's order.
    """
    path = Path(path)
    with open_regular(path, "students", limit=ROSTER_MAX) as fh:
        try:
            text = fh.read().decode("utf-8-sig")
        except UnicodeDecodeError:
            raise ValueError(f"students: {path} is not a UTF-8 text file") from None
    rows = [r for r in csv.reader(io.StringIO(text, newline="")) if r and any(x.strip() for x in r)]
    if not rows:
        raise ValueError(f"students: {path} is empty")
    head = [c.strip().lower() for c in rows[0]]
    if "student" not in head:
        raise ValueError(f"students: {path} has no 'student' column in its header row (it reads {rows[0][:4]})")
    col = head.index("student")
    ids = [(r[col] if col < len(r) else "").strip() for r in rows[1:]]
    if not ids or not all(ids):
        raise ValueError(f"students: {path} has an empty student id")
    twice = sorted({i for i in ids if ids.count(i) > 1})
    if twice:
        raise ValueError(f"students: {path} lists {twice[0]!r} twice")
    for i in ids:
        if not STUDENT_ID.fullmatch(i) or i.startswith(("+", "-", "@", ".")):
            raise ValueError(f"students: id {i!r} has characters a file name cannot carry")
    return ids


def release(name: str, out, students=None, secret: str | None = None, book: Path | None = None) -> list:
    """Write the student notebooks of an assignment: one, or one per student of a roster, each with its variant.

    Parameters
    ----------
    name : str
        An assignment.
    out : str or os.PathLike
        Folder to write to (``NAME.ipynb``, or ``STUDENT/NAME.ipynb`` per student).
    students : str or os.PathLike or list, optional
        A roster CSV (:func:`read_roster`) or a list of ids.
    secret : str, optional
        The course secret; needed with a roster.
    book : pathlib.Path, optional
        The folder of the assignment notebooks (the package's by default).

    Returns
    -------
    list of pathlib.Path
        The notebooks written.
    """
    import nbformat

    assignment_named(name)
    ids = None if students is None else (read_roster(students) if isinstance(students, (str, os.PathLike))
                                         else list(students))
    if ids is not None and not secret:
        raise ValueError("secret: a roster's variants need the course secret (--secret-file)")
    for i in ids or []:
        if not (isinstance(i, str) and STUDENT_ID.fullmatch(i)) or i.startswith(("+", "-", "@", ".")):
            raise ValueError(f"students: id {i!r} has characters a file name cannot carry")
    out = Path(out)
    written = []
    for sid in ids or [None]:
        v = variant(name) if sid is None else student_variant(name, sid, secret)
        nb = student_notebook(name, sid, v, book, secret if sid is not None else None)
        path = out / f"{name}.ipynb" if sid is None else out / sid / f"{name}.ipynb"
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, "w") as fh:
            nbformat.write(nb, fh)
        written.append(path)
    return written
