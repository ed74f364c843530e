"""Per-student variants, and checking an answer against one."""

from __future__ import annotations

import dataclasses
import hashlib
import hmac

import numpy as np

from quadtank.core import scales
from quadtank.course.catalogue import assignment_named, plain

__all__ = ["variant", "student_variant", "shown_part", "variant_digest", "check", "Feedback"]


def variant(name: str) -> dict:
    """The book's variant of an assignment (what a notebook without a roster uses), hidden part and all.

    The book's variant is public: its hidden parameters are the chapters'
    (the theory chapter's map, Table IV's weights, Johansson's plant).

    Parameters
    ----------
    name : str
        An assignment of :data:`ASSIGNMENTS`.

    Returns
    -------
    dict
        The variant, as plain data.
    """
    return assignment_named(name).draw(None)


def student_variant(name: str, student: str, secret: str) -> dict:
    """A student's variant: drawn from a seed derived from the course secret, the assignment and the id.

    Parameters
    ----------
    name : str
        An assignment.
    student : str
        The student's id.
    secret : str
        The course secret (kept by the instructor: without it the variants cannot be told).

    Returns
    -------
    dict
        The variant.
    """
    a = assignment_named(name)
    if not isinstance(student, str) or not student.strip():
        raise ValueError(f"student must be a non-empty id, got {student!r}")
    if not isinstance(secret, str) or not secret:
        raise ValueError("secret: a roster's variants need the course secret (--secret-file)")
    digest = hmac.new(secret.encode(), f"{name}\0{student.strip()}".encode(), hashlib.sha256).digest()
    return a.draw(int.from_bytes(digest[:4], "big"))


def shown_part(name: str, variant_: dict) -> dict:
    """What a student's notebook carries of a variant: its data, without the parameters it was drawn from.

    Parameters
    ----------
    name : str
        An assignment.
    variant_ : dict
        A variant (:func:`student_variant`).

    Returns
    -------
    dict
        The keys of :attr:`Assignment.shown` only.
    """
    a = assignment_named(name)
    return {k: variant_[k] for k in a.shown}


def variant_digest(name: str, variant_: dict, secret: str | None) -> str:
    """A digest of a whole variant, keyed by the course secret: what a released notebook carries to be told apart.

    A submission whose digest is not the grader's was released with another
    secret (or another version of the variants), and is not scored. Keyed by
    the secret, it tells nothing about the hidden part.

    Parameters
    ----------
    name : str
        An assignment.
    variant_ : dict
        The variant.
    secret : str or None
        The course secret (None or empty for the book's variant).

    Returns
    -------
    str
        32 hexadecimal digits.
    """
    import json

    assignment_named(name)
    text = json.dumps({"assignment": name, "variant": variant_}, sort_keys=True, separators=(",", ":"))
    return hmac.new((secret or "").encode(), text.encode(), hashlib.sha256).hexdigest()[:32]


# ----- reading answers as plain data -----------------------------------------------------------------
def _read(ans, value):
    """An answer read as its kind and checked against its schema (sizes, bounds, its own reader).

    Raises ValueError with what is wrong; nothing of an answer outside its
    schema reaches a check, so no check runs for long on a huge answer.
    """
    out = _plain(ans.kind, value, ans.help)
    numbers = [out] if ans.kind in ("float", "int") else out if ans.kind == "floats" else []
    sized = out if ans.kind in ("floats", "strs", "dict", "str") else []
    if len(sized) > ans.size:
        raise ValueError(f"{len(sized)} {'characters' if ans.kind == 'str' else 'items'}, more than the "
                         f"{ans.size} allowed (it should be {ans.help})")
    if ans.kind == "strs" and any(len(x) > 64 for x in out):
        raise ValueError(f"a name over 64 characters (it should be {ans.help})")
    for x in numbers:
        if not ans.low <= x <= ans.high:
            raise ValueError(f"{x:g} is outside [{ans.low:g}, {ans.high:g}] (it should be {ans.help})")
    return out if ans.read is None else ans.read(out)


def _plain(kind: str, value, help_: str):
    """An answer read as ``kind``; raises ValueError with what is wrong (missing, empty, the wrong kind)."""
    if isinstance(value, dict) and "__missing__" in value:
        raise ValueError(f"missing ({value['__missing__']})")
    if value is None or value == "..." or (isinstance(value, (list, dict, str)) and len(value) == 0):
        raise ValueError("empty")
    try:
        if kind == "float":
            if isinstance(value, (bool, str, list, dict)):
                raise ValueError("not a number")
            out = float(value)
            if not np.isfinite(out):
                raise ValueError("not a finite number")
            return out
        if kind == "floats":
            if not isinstance(value, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                      for x in value):
                raise ValueError("not a list of numbers")
            out = [float(x) for x in value]
            if not np.all(np.isfinite(out)):
                raise ValueError("not finite numbers")
            return out
        if kind == "int":
            if isinstance(value, bool) or float(value) != int(value):
                raise ValueError("not a whole number")
            return int(value)
        if kind == "str":
            if not isinstance(value, str):
                raise ValueError("not text")
            return value.strip()
        if kind == "strs":
            if isinstance(value, str) or not all(isinstance(x, str) for x in value):
                raise ValueError("not a list of names")
            return [x.strip() for x in value]
        if kind == "dict":
            if not isinstance(value, dict):
                raise ValueError("not a set of named values")
            return value
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{exc} (it should be {help_})") from None
    raise ValueError(f"unknown answer kind {kind!r}")


def check(name: str, answers: dict, variant_: dict | None = None, scale: scales.Scale | None = None) -> dict:
    """Grade answers given as plain data: every weighted check, and the score.

    Each part earns its own points: a missing or unreadable answer fails
    the checks that need it, and the others are scored.

    Parameters
    ----------
    name : str
        An assignment.
    answers : dict
        The answers by variable name (plain data: numbers, text, lists, a dict).
    variant_ : dict, optional
        The whole variant, hidden part and all (the book's by default). A
        released notebook's ``VARIANT`` is only its shown part: it is graded
        by ``quadtank assignments grade``, which draws the rest from the secret.
    scale : Scale, optional
        The scale of the record and runs the checks rebuild (:func:`quadtank.core.scales.scale` by default).

    Returns
    -------
    dict
        ``status`` ("graded", or "missing_answer" when an answer is missing),
        ``score``, ``max_score``, ``checks`` (each :class:`Check` as a dict) and ``message``.
    """
    a = assignment_named(name)
    v = variant(name) if variant_ is None else variant_
    hidden = sorted(set(variant(name)) - set(v)) if isinstance(v, dict) else None
    if hidden is None or hidden:
        raise ValueError(f"variant must be a whole variant of {name!r}; it lacks {hidden}: a released notebook's "
                         "hidden part stays with the instructor, who grades it with `quadtank assignments grade`")
    scale = scales.scale() if scale is None else scale
    if not isinstance(answers, dict):
        raise ValueError(f"answers must be a dict of the answers by name, got {type(answers).__name__}")
    answers = {k: plain(x) for k, x in answers.items()}
    read, missing = {}, []
    for ans in a.answers:
        try:
            read[ans.name] = _read(ans, answers.get(ans.name, {"__missing__": "not defined"}))
        except ValueError as exc:
            read[ans.name] = None
            missing.append(f"`{ans.name}`: {exc}")
    checks = a.score(read, v, scale)
    score = float(sum(c.weight for c in checks if c.passed))
    failed = [c.name for c in checks if not c.passed]
    message = "every check passed" if not failed else "not yet: " + "; ".join(failed)
    if missing:
        message = "; ".join(missing) + (f" ({message})" if score else "")
    return {"status": "missing_answer" if missing else "graded", "score": score, "max_score": float(a.points),
            "checks": [dataclasses.asdict(c) for c in checks], "message": message}


class Feedback:
    """A check's result as the book shows it (markdown), from :func:`check`'s dict.

    Parameters
    ----------
    result : dict
        :func:`check`'s result.
    """

    def __init__(self, result: dict):
        self.result = result

    def _repr_markdown_(self) -> str:
        return feedback_markdown(self.result, None)

    def __repr__(self) -> str:
        return f"{self.result['score']:g} of {self.result['max_score']:g}: {self.result['message']}"


def feedback_markdown(result: dict, title: str | None) -> str:
    lines = [f"## {title}", ""] if title else []
    lines.append(f"**{result['score']:g} of {result['max_score']:g} points** ({result['status']}): {result['message']}")
    lines.append("")
    for c in result.get("checks", []):
        points = f"{c['weight']:g} point{'' if c['weight'] == 1 else 's'}"
        lines.append(f"- {'passed' if c['passed'] else 'not yet'} ({points}) {c['name']}: {c['message']}")
    return "\n".join(lines) + "\n"
