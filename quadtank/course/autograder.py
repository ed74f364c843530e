"""Gradescope's autograder: a bundle that grades one submission of an assignment as ``quadtank`` grades a class.

:func:`bundle` writes the zip an instructor uploads to Gradescope: its
``setup.sh`` (run once, as root, when Gradescope builds the image: Python,
bubblewrap and the package's dependencies at the versions of the machine
that made the bundle), its ``run_autograder`` (run once per submission), the
package itself and, when given, the course secret. :func:`run` is what
``run_autograder`` calls: it finds the student's notebook in
``/autograder/submission``, grades it with :func:`quadtank.course.grader.grade`
and writes ``/autograder/results/results.json``, whatever happens.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

from quadtank.core.files import atomic_write
from quadtank.course.catalogue import STUDENT_ID, assignment_named
from quadtank.course.release import read_secret

__all__ = ["bundle", "run", "SETUP", "RUN"]

#: ``setup.sh`` of the bundle: Gradescope runs it once, as root, when it builds the autograder's image.
SETUP = """#!/usr/bin/env bash
# Gradescope runs this once, as root, when it builds the image of the autograder.
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive
apt-get update
apt-get install -y --no-install-recommends bubblewrap ca-certificates
apt-get install -y --no-install-recommends python3.11 python3.11-venv \\
  || apt-get install -y --no-install-recommends python3 python3-venv
PY=$(command -v python3.11 || command -v python3)
"$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))' \\
  || { echo "quadtank needs Python 3.11 or later: choose a newer base image" >&2; exit 1; }
"$PY" -m venv /autograder/venv
/autograder/venv/bin/pip install --quiet -r /autograder/source/requirements.txt
"""

#: ``run_autograder`` of the bundle: Gradescope runs it once per submission.
RUN = """#!/usr/bin/env bash
# Gradescope runs this once per submission: the student's files are in /autograder/submission,
# and the grade goes to /autograder/results/results.json.
ROOT=${{AUTOGRADER_ROOT:-/autograder}}
PY=${{QUADTANK_PYTHON:-$ROOT/venv/bin/python}}
export PYTHONPATH="$ROOT/source"
exec "$PY" -m quadtank.course.autograder "$ROOT" {name}
"""


def _requirements() -> str:
    """The package's dependencies, pinned to the versions installed here (the grader's numbers are these)."""
    lines = ["# the dependencies of quadtank, at the versions of the machine that made this bundle"]
    for req in importlib.metadata.requires("quadtank") or []:
        if "extra ==" in req:
            continue
        name = req.split(">")[0].split("=")[0].split("<")[0].split(";")[0].split("[")[0].strip()
        lines.append(f"{name}=={importlib.metadata.version(name)}")
    return "\n".join(lines) + "\n"


def bundle(name: str, out, secret: str | None = None) -> Path:
    """Write Gradescope's autograder bundle of an assignment.

    Parameters
    ----------
    name : str
        An assignment.
    out : str or os.PathLike
        The zip to write (``autograder.zip``).
    secret : str, optional
        The course secret the notebooks were released with. Without it the
        autograder grades the book's variant (a practice assignment).

    Returns
    -------
    pathlib.Path
        The zip.
    """
    a = assignment_named(name)
    out = Path(out)
    if out.suffix != ".zip":
        raise ValueError(f"out must be a .zip file, got {out}")
    package = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory(prefix="quadtank-autograder-") as tmp:
        zpath = Path(tmp) / "autograder.zip"
        with zipfile.ZipFile(zpath, "w", zipfile.ZIP_DEFLATED) as z:
            for script, text in (("setup.sh", SETUP), ("run_autograder", RUN.format(name=a.name))):
                info = zipfile.ZipInfo(script)
                info.external_attr = 0o100755 << 16
                z.writestr(info, text)
            z.writestr("requirements.txt", _requirements())
            if secret:
                info = zipfile.ZipInfo("secret.txt")
                info.external_attr = 0o100600 << 16
                z.writestr(info, secret + "\n")
            for folder, dirs, files in os.walk(package, followlinks=True):  # the assignments' link: their sources
                dirs[:] = sorted(d for d in dirs if d != "__pycache__")
                for f in sorted(files):
                    if f.endswith((".py", ".md")):
                        path = Path(folder) / f
                        z.write(path, Path("quadtank") / path.relative_to(package))
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(out, "wb") as fh, open(zpath, "rb") as src:
            shutil.copyfileobj(src, fh)
    return out


def _submitters(root: Path) -> list:
    """The student ids (Gradescope's ``sid``) of the submission's users, from its metadata; empty if none are given."""
    try:
        meta = json.loads((root / "submission_metadata.json").read_text())
    except (OSError, ValueError):
        return []
    users = meta.get("users", []) if isinstance(meta, dict) else []
    return [u["sid"] for u in users if isinstance(u, dict) and isinstance(u.get("sid"), str) and u["sid"]]


def _result(path: Path, score: float, output: str) -> None:
    with atomic_write(path, "w") as fh:
        json.dump({"score": score, "output": output, "tests": []}, fh, indent=1)


def run(root, name: str) -> int:
    """Grade the one submission of a Gradescope run and write its ``results/results.json``.

    The submission is the ``NAME.ipynb`` in ``root/submission`` (or in a
    folder of it). When Gradescope names the submitters' student ids, the
    notebook must be one released to one of them (``identity_mismatch``
    otherwise). The kernel runs in the bubblewrap sandbox where the image
    allows it; where it does not (a container without user namespaces), the
    container Gradescope starts for each submission is the only isolation,
    and the result says so.

    Parameters
    ----------
    root : str or os.PathLike
        Gradescope's ``/autograder``.
    name : str
        The assignment.

    Returns
    -------
    int
        0 (a results.json is written whatever the submission does).
    """
    from quadtank.course import sandbox
    from quadtank.course.grader import grade
    from quadtank.course.settings import GradingSettings

    root, a = Path(root), assignment_named(name)
    results = root / "results" / "results.json"
    results.parent.mkdir(parents=True, exist_ok=True)
    found = sorted(p for p in (root / "submission").rglob(f"{a.name}.ipynb") if not p.is_symlink())
    if len(found) != 1:
        _result(results, 0.0, f"submit one notebook named {a.name}.ipynb (found {len(found)})")
        return 0
    secret = _take_secret(root / "source" / "secret.txt")
    try:
        sandbox.check_sandbox(2048)
        isolated = True
    except RuntimeError:
        isolated = False
    ids = [i for i in _submitters(root) if STUDENT_ID.fullmatch(i)]
    with tempfile.TemporaryDirectory(prefix="quadtank-gradescope-") as tmp:
        if ids and secret:  # the class layout: the notebook must be one released to the submitter
            (Path(tmp) / "submitted" / ids[0]).mkdir(parents=True)
            given = Path(tmp) / "submitted" / ids[0] / f"{a.name}.ipynb"
            shutil.copyfile(found[0], given)
        else:
            given = found[0]
        settings = GradingSettings(gradescope=results, sandbox=isolated)
        grade(a.name, [given], Path(tmp) / "grades.csv", settings, students=ids if (ids and secret) else None,
              secret=secret)
    return 0


def _take_secret(path: Path) -> str | None:
    """The bundle's secret, read once and removed: this container grades one submission, which must not read it."""
    if not path.is_file() or path.is_symlink():
        return None
    os.chmod(path, 0o600)  # an unzip may not have kept the bundle's mode
    secret = read_secret(path)
    path.unlink()
    return secret


def _main(argv) -> int:
    """``python -m quadtank.course.autograder ROOT NAME``: what ``run_autograder`` runs."""
    root, name = argv
    try:
        return run(root, name)
    except Exception as exc:  # noqa: BLE001 - Gradescope needs a result, whatever failed
        results = Path(root) / "results" / "results.json"
        results.parent.mkdir(parents=True, exist_ok=True)
        _result(results, 0.0, f"the autograder failed ({type(exc).__name__}: {exc}); tell your instructor")
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
