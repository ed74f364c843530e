"""``quadtank assignments list|release|grade|autograder``: the assignments, student notebooks, a class's grades.

``autograder`` writes Gradescope's bundle (:mod:`quadtank.course.autograder`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from quadtank import course
from quadtank.core.files import writable_folder, writable_path

__all__ = ["add_parser", "run", "secret_of"]


def add_parser(sub, shared: dict) -> argparse.ArgumentParser:
    """Add ``assignments`` and its three verbs, each with its own options, to the command line.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The command line's subcommands.
    shared : dict of argparse.ArgumentParser
        The shared options, as parents (:func:`quadtank.cli.options.shared_options`).

    Returns
    -------
    argparse.ArgumentParser
        The command's parser.
    """
    p = sub.add_parser("assignments", help="list the assignments, release student notebooks, grade submissions")
    verbs = p.add_subparsers(dest="action", required=True, metavar="{list,release,grade,autograder}")
    listed = verbs.add_parser("list", parents=[shared["json"]], help="the assignments, their parts and points")
    listed.set_defaults(func=run)
    release = verbs.add_parser("release", parents=[shared["json"]], help="write the student notebooks",
                               allow_abbrev=False)  # no --secret for --secret-file
    release.add_argument("name", help="the assignment (see list)")
    release.add_argument("--out", default=None, help="the folder to write the notebooks to")
    release.add_argument("--sources", default=None,
                         help="a folder of assignment notebooks of your own (the package's by default)")
    _class_options(release)
    release.set_defaults(func=run)
    grade = verbs.add_parser("grade", parents=[shared["json"]], help="grade a class's submissions", allow_abbrev=False)
    grade.add_argument("name", help="the assignment (see list)")
    grade.add_argument("submissions", nargs="*", metavar="SUBMISSION",
                       help="submitted notebooks, or a class's submitted/ folder of STUDENT/NAME.ipynb")
    grade.add_argument("--out", default=None, help="the grade sheet (CSV)")
    _class_options(grade)
    grade.add_argument("--timeout", type=float, default=course.TIMEOUT,
                       help=f"seconds one submission may run ({course.TIMEOUT:g})")
    grade.add_argument("--memory", type=int, default=course.MEMORY_MB,
                       help=f"MiB of memory one submission may use ({course.MEMORY_MB})")
    grade.add_argument("--jobs", type=int, default=1, help="submissions run at once (1)")
    grade.add_argument("--feedback", default=None, help="a folder for each submission's feedback (markdown)")
    grade.add_argument("--gradescope", default=None, help="a Gradescope results.json (one submission)")
    grade.add_argument("--scheduler", default=None,
                       help="grade on a dask.distributed cluster: its scheduler's address (tcp://HOST:8786); "
                            "every worker runs each kernel in its own sandbox")
    grade.add_argument("--no-sandbox", action="store_true",
                       help="run the kernels without the bubblewrap sandbox (every row says so)")
    grade.set_defaults(func=run)
    bundle = verbs.add_parser("autograder", parents=[shared["json"]], allow_abbrev=False,
                              help="write Gradescope's autograder bundle of an assignment")
    bundle.add_argument("name", help="the assignment (see list)")
    bundle.add_argument("--out", default=None, help="the zip to write (autograder.zip)")
    bundle.add_argument("--secret-file", default=None,
                        help=f"the course secret the notebooks were released with (or ${course.SECRET_VARIABLE}); "
                             "without it the book's variant is graded")
    bundle.set_defaults(func=run, students=None)
    return p


def _class_options(p) -> None:
    p.add_argument("--students", default=None, help="a roster CSV (a 'student' column): one variant per student")
    p.add_argument("--secret-file", default=None,
                   help=f"the course secret, in a file only you can read (or ${course.SECRET_VARIABLE}); "
                        "never on the command line")


def secret_of(args) -> str | None:
    """The course secret: from ``--secret-file``, else from the environment, which then forgets it.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments.

    Returns
    -------
    str or None
        The secret, if one was given.
    """
    from_env = os.environ.pop(course.SECRET_VARIABLE, None)  # gone before anything runs, given or not
    if args.secret_file is not None:
        return course.read_secret(args.secret_file)
    return (from_env.strip() or None) if from_env is not None else None


def run(args) -> int:
    """Run ``quadtank assignments`` with its parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments.

    Returns
    -------
    int
        The exit status.
    """
    if args.action == "list":
        rows = [{"name": a.name, "title": a.title, "part": a.part, "points": a.points,
                 "answers": [x.name for x in a.answers]} for a in course.ASSIGNMENTS.values()]
        if args.json:
            print(json.dumps(rows))
        else:
            for r in rows:
                print(f"{r['name']:14s} {r['part']:15s} {r['points']:g} points  {r['title']}")
        return 0
    if args.out is None:
        raise ValueError({"release": "--out: the folder to write the student notebooks to",
                          "autograder": "--out: the zip to write (autograder.zip)"}.get(
                              args.action, "--out: the grade sheet (CSV) to write"))
    if args.action == "grade" and not args.submissions:
        raise ValueError("SUBMISSION: give the notebooks to grade")
    secret = secret_of(args)
    if args.students is not None and not secret:
        raise ValueError(f"--secret-file: a roster's variants need the course secret (or ${course.SECRET_VARIABLE})")
    if args.action == "autograder":
        from quadtank.course import autograder

        path = autograder.bundle(args.name, args.out, secret)
        if args.json:
            print(json.dumps({"assignment": args.name, "bundle": str(path), "secret": bool(secret)}))
        else:
            print(f"wrote {path}: upload it as the autograder of {args.name} on Gradescope"
                  + ("" if secret else " (no secret: it grades the book's variant)"))
        return 0
    if args.action == "release":
        writable_folder(args.out, "--out")
        paths = course.release(args.name, args.out, args.students, secret, args.sources)
        if args.json:
            print(json.dumps({"assignment": args.name, "notebooks": [str(p) for p in paths]}))
        else:
            print(f"released {len(paths)} notebook(s) of {args.name} to {args.out}")
        return 0
    return _grade(args, secret)


def _grade(args, secret) -> int:
    writable_path(args.out, "--out")
    if args.gradescope is not None:
        writable_path(args.gradescope, "--gradescope")
    if args.feedback is not None:
        writable_folder(args.feedback, "--feedback")
    settings = course.GradingSettings(timeout=args.timeout, memory_mb=args.memory, jobs=args.jobs,
                                      feedback=args.feedback, gradescope=args.gradescope, sandbox=not args.no_sandbox,
                                      scheduler=args.scheduler)
    try:
        rows = course.grade(args.name, args.submissions, args.out, settings, students=args.students, secret=secret,
                            progress=True)
    except RuntimeError as exc:  # no sandbox, or the package changed under the grader: no sheet is written
        print(f"error: {exc}", file=sys.stderr)
        return 1
    keys = ("submission", "student", "assignment", "score", "max_score", "status", "feedback")
    if args.json:
        print(json.dumps([{k: r[k] for k in keys} for r in rows]))
    else:
        for r in rows:
            print(f"{r['score']:4g}/{r['max_score']:g}  {r['status']:15s} {r['submission']}")
    return 0
