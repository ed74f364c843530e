"""``quadtank assignments``: list the graded assignments, release student notebooks, or grade a class's submissions."""

from __future__ import annotations

import argparse
import json
import sys

from quadtank import course
from quadtank.core.files import writable_path

__all__ = ["add_parser", "run"]


def add_parser(sub, shared: dict) -> argparse.ArgumentParser:
    """Add ``assignments`` to the command line.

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
    p = sub.add_parser("assignments", parents=[shared["json"]],
                       help="list the assignments, release student notebooks, grade submissions")
    p.add_argument("action", choices=("list", "release", "grade"))
    p.add_argument("name", nargs="?", default=None, help="the assignment (see list)")
    p.add_argument("submissions", nargs="*", help="with grade: the submitted notebooks")
    p.add_argument("--out", default=None, help="release: the folder; grade: the grade sheet (CSV)")
    p.add_argument("--students", default=None, help="a roster CSV (a 'student' column): one variant per student")
    p.add_argument("--secret", default=None, help="the course secret the variants are drawn from")
    p.add_argument("--timeout", type=float, default=course.TIMEOUT,
                   help=f"grade: seconds one submission may run ({course.TIMEOUT:g})")
    p.add_argument("--memory", type=int, default=course.MEMORY_MB,
                   help=f"grade: MiB of memory one submission may use ({course.MEMORY_MB})")
    p.add_argument("--jobs", type=int, default=1, help="grade: submissions run at once (1)")
    p.add_argument("--feedback", default=None, help="grade: a folder for each submission's feedback (markdown)")
    p.add_argument("--gradescope", default=None, help="grade: a Gradescope results.json (one submission)")
    p.set_defaults(func=run)
    return p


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
    if args.name is None:
        raise ValueError(f"NAME: {args.action} needs an assignment, one of {tuple(course.ASSIGNMENTS)}")
    if args.action == "release":
        if args.out is None:
            raise ValueError("--out: the folder to write the student notebooks to")
        if args.submissions:
            raise ValueError("SUBMISSION: only grade takes submissions")
        if args.students is not None and not args.secret:
            raise ValueError("--secret: a roster's variants need the course secret")
        paths = course.release(args.name, args.out, args.students, args.secret)
        if args.json:
            print(json.dumps({"assignment": args.name, "notebooks": [str(p) for p in paths]}))
        else:
            print(f"released {len(paths)} notebook(s) of {args.name} to {args.out}")
        return 0
    if args.out is None:
        raise ValueError("--out: the grade sheet (CSV) to write")
    if not args.submissions:
        raise ValueError("SUBMISSION: give the notebooks to grade")
    writable_path(args.out, "--out")
    if args.gradescope is not None:
        writable_path(args.gradescope, "--gradescope")
    try:
        settings = course.GradingSettings(timeout=args.timeout, memory_mb=args.memory, jobs=args.jobs,
                                          feedback=args.feedback, gradescope=args.gradescope)
        rows = course.grade(args.name, args.submissions, args.out, settings, students=args.students,
                            secret=args.secret, progress=True)
    except RuntimeError as exc:  # the package changed under the grader: no sheet is written
        print(f"error: {exc}", file=sys.stderr)
        return 1
    keys = ("submission", "student", "assignment", "score", "max_score", "status", "feedback")
    if args.json:
        print(json.dumps([{k: r[k] for k in keys} for r in rows]))
    else:
        for r in rows:
            print(f"{r['score']:4g}/{r['max_score']:g}  {r['status']:15s} {r['submission']}")
    return 0
