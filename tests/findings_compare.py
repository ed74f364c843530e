"""How a paper-scale build's figures are compared with the stored reference.

``tests/test_book.py`` compares every figure a chapter glued with
``tests/reference/findings.json``; ``scripts/store_findings.py --spread``
uses the same rules to find the figures that depend on the PINNs' training
seed. A figure is a glued value, or one cell of a glued table
(``table:KEY[ROW][COLUMN]``), and it is compared by its kind:

===============  =====================================================================
kind             rule
===============  =====================================================================
timing           never compared: it measures this machine's speed, or depends on it (a run on the rig)
exact            counts (JSON integers), flags and words without a number: equal
radius           spectral radii: within 1e-4, and on the same side of 1 as the reference
vaf              variance accounted for [%]: within 0.1
figure           any other number: within 2 % or 2e-4
===============  =====================================================================

A word such as ``'diverged'`` stands for an infinite number, and a phrase with
numbers in it (``'0.07 (lower)'``) must keep its words and have each number
within its kind's tolerance.

Seed-dependent figures
    A trained PINN depends on its seed and, in its last digits and then
    chaotically through thousands of L-BFGS iterations, on the CPU that
    trains it: another CPU is one more draw of the same spread. The figures
    that moved beyond their kind's tolerance when the book was built with
    PINNs trained otherwise (other seeds, ``scripts/pinn_spread.sh``, or
    another perturbation of the training such as another thread count) are
    listed in ``tests/reference/spread.json`` with the value each build gave. Each
    number of such a figure must lie within :data:`SPREAD_FACTOR` times the
    larger of its own largest deviation over those seeds and its chapter's
    pooled one (the median relative deviation of the chapter's seed-dependent
    figures, times the figure), and its words must be ones that the
    reference or a seed build gave. What the chapters conclude from these
    figures is asserted on its own by the statement tests of
    ``tests/test_book.py``.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import statistics

__all__ = ["TIMING", "TIMING_COLUMNS", "METRIC_COLUMN", "RTOL", "ATOL", "RADIUS_ATOL", "VAF_ATOL", "SPREAD_FACTOR",
           "digest", "flatten", "kind", "number", "numbers", "template", "close", "seed_dependent", "Spread", "compare"]

#: Keys that measure this machine's speed, not the book's results: never compared to the reference. A run on the
#: real-time rig (``rig-run-``) depends on the wall clock too; what its chapter says of it is asserted on its own.
TIMING = re.compile(r"(rtf|-med$|-p99$|minutes|-ms$|fit-s-|pinn-s-|train-s$|speedup|speed-|vs-paper|n-cores|batch-ran|rb-ran"
                    r"|^rig-run-)")
#: Table columns, and metrics of a table's rows, that measure this machine's speed.
TIMING_COLUMNS = re.compile(r"RTF|solve|training")
#: The column that names each row's metric in a table of one row per metric.
METRIC_COLUMN = "Metric"
#: Keys of spectral radii (not ``worst-u-*``, the input where the worst radius sits).
RADIUS = re.compile(r"(^rho-|-rho$|^worst-(?!u-)|-worst$)")
#: Keys and columns of a variance accounted for.
VAF = re.compile(r"vaf", re.IGNORECASE)
RTOL = 0.02  # relative tolerance of a reproduced figure [-]
ATOL = 2e-4  # absolute tolerance, for figures near zero (at the last printed digit of most cells)
RADIUS_ATOL = 1e-4  # absolute tolerance of a spectral radius [-]
VAF_ATOL = 0.1  # absolute tolerance of a VAF [%]
#: A seed-dependent number may lie this many times its measured spread from the reference.
SPREAD_FACTOR = 4.0
_NUMBER = re.compile(r"[-+]?\d+\.?\d*(?:e[-+]?\d+)?")
_INFINITE = ("diverged",)


def digest(chapter: dict) -> str:
    """A content hash of one chapter's stored reference (ties ``spread.json`` to it).

    Parameters
    ----------
    chapter : dict
        The chapter's findings.

    Returns
    -------
    str
        SHA-256 of its canonical JSON.
    """
    return hashlib.sha256(json.dumps(chapter, sort_keys=True, ensure_ascii=False).encode()).hexdigest()


def flatten(chapter: dict) -> dict:
    """Every figure of one chapter's findings, tables cell by cell.

    Parameters
    ----------
    chapter : dict
        A chapter's findings (``_build/findings/<chapter>.json``).

    Returns
    -------
    dict
        Figure name to value; a table ``table:KEY`` gives ``table:KEY[ROW][COLUMN]``
        for each cell and ``table:KEY:columns`` for its header. ROW is the row's index,
        followed by its metric (``3: RTF mean``) in a table with a ``Metric`` column.
    """
    out = {}
    for key, value in chapter.items():
        if key.startswith("table:") and isinstance(value, dict) and "rows" in value:
            columns = list(value["columns"])
            out[f"{key}:columns"] = " | ".join(columns)
            metric = columns.index(METRIC_COLUMN) if METRIC_COLUMN in columns else None
            for i, row in enumerate(value["rows"]):
                # a table of one row per metric names the row's metric: it decides the cells' kind
                at = f"{i}: {row[metric]}" if metric is not None else f"{i}"
                for column, cell in zip(columns, row):
                    out[f"{key}[{at}][{column}]"] = cell
            out[f"{key}:rows"] = len(value["rows"])
        else:
            out[key] = value
    return out


def _column(name: str) -> str:
    match = re.search(r"\]\[(.*)\]$", name)
    return match.group(1) if match else ""


def _row_metric(name: str) -> str:
    match = re.search(r"\[\d+: (.*?)\]\[", name)
    return match.group(1) if match else ""


def kind(name: str, value) -> str:
    """The kind of a figure: ``timing``, ``exact``, ``radius``, ``vaf`` or ``figure``.

    Parameters
    ----------
    name : str
        The figure's name (see :func:`flatten`).
    value : object
        Its reference value.

    Returns
    -------
    str
        The kind.
    """
    column = _column(name)
    base = name.split("[", 1)[0]
    metric = _row_metric(name)
    if TIMING.search(base) or any(label and TIMING_COLUMNS.search(label) for label in (column, metric)):
        return "timing"
    if value is None or isinstance(value, bool | int) or (isinstance(value, str) and not numbers(value)
                                                          and value.strip() not in _INFINITE):
        return "exact"
    if not column and RADIUS.search(name):
        return "radius"
    if VAF.search(column or name):
        return "vaf"
    return "figure"


def number(value) -> float:
    """A figure as one number (``'diverged'`` is infinite); ValueError when it is not one.

    Parameters
    ----------
    value : object
        A glued value.

    Returns
    -------
    float
        The number.
    """
    if isinstance(value, str) and value.strip() in _INFINITE:
        return math.inf
    if isinstance(value, bool) or value is None:
        raise ValueError(f"{value!r} is not a number")
    return float(value)


def numbers(value) -> list:
    """Every number in a glued phrase such as ``'0.203, 0.155, 0.077, 0.058'`` (``'diverged'``: one infinity).

    Parameters
    ----------
    value : object
        A glued value.

    Returns
    -------
    list of float
        Its numbers, in order.
    """
    if isinstance(value, str):
        if value.strip() in _INFINITE:
            return [math.inf]
        return [float(x) for x in _NUMBER.findall(value)]
    try:
        return [number(value)]
    except (TypeError, ValueError):
        return []


def template(value) -> str:
    """A phrase's words, with each number replaced by ``#``.

    Parameters
    ----------
    value : object
        A glued value.

    Returns
    -------
    str
        The template (a number alone gives ``'#'``).
    """
    if isinstance(value, str):
        return "#" if value.strip() in _INFINITE else _NUMBER.sub("#", value)
    return "#" if numbers(value) else repr(value)


def _tolerance(figure_kind: str, ref: float) -> float:
    if figure_kind == "radius":
        return RADIUS_ATOL
    if figure_kind == "vaf":
        return VAF_ATOL
    return max(RTOL * abs(ref), ATOL)


def _number_close(x: float, ref: float, figure_kind: str, tol: float | None = None) -> bool:
    if math.isnan(x) or math.isnan(ref):
        return False
    if math.isinf(x) or math.isinf(ref):
        return x == ref
    if figure_kind == "radius" and (x < 1.0) != (ref < 1.0):
        return False  # a stable model turned unstable, or the other way
    return abs(x - ref) <= (_tolerance(figure_kind, ref) if tol is None else tol)


def close(name: str, got, ref) -> bool:
    """Whether a figure reproduces its reference by its kind's rule (see the module's table).

    Parameters
    ----------
    name : str
        The figure's name.
    got, ref : object
        The built and the stored value.

    Returns
    -------
    bool
        True when it reproduces (always for a timing).
    """
    figure_kind = kind(name, ref)
    if figure_kind == "timing":
        return True
    if figure_kind == "exact":
        return got == ref
    if template(got) != template(ref):
        return False
    a, b = numbers(got), numbers(ref)
    return len(a) == len(b) and all(_number_close(x, y, figure_kind) for x, y in zip(a, b))


def seed_dependent(reference: dict, builds: list) -> dict:
    """The figures of one chapter that seed builds moved beyond their kind's tolerance.

    Parameters
    ----------
    reference : dict
        The chapter's stored reference (as in ``findings.json``).
    builds : list of dict
        The same chapter's findings from builds with other PINN seeds.

    Returns
    -------
    dict
        Figure name (see :func:`flatten`) to the list of the values the
        builds gave, for every figure that moved in at least one build.
    """
    ref = flatten(reference)
    flat = [flatten(b) for b in builds]
    out = {}
    for name, value in ref.items():
        got = [b.get(name) for b in flat]
        if any(name not in b for b in flat):
            raise ValueError(f"{name}: a seed build does not have this figure; build every chapter with each seed")
        if not all(close(name, g, value) for g in got):
            out[name] = got
    return out


class Spread:
    """The measured seed spread of one chapter's seed-dependent figures.

    Parameters
    ----------
    reference : dict
        The chapter's flattened reference (:func:`flatten`).
    values : dict
        Figure name to the values the seed builds gave (``spread.json``).
    factor : float
        :data:`SPREAD_FACTOR`.
    """

    def __init__(self, reference: dict, values: dict, factor: float = SPREAD_FACTOR):
        self.reference, self.values, self.factor = reference, values, factor
        relative = []
        for name, seen in values.items():
            for own, ref in self._deviations(name, seen):
                if math.isfinite(own) and math.isfinite(ref) and ref != 0:
                    relative.append(own / abs(ref))
        self.pooled = statistics.median(relative) if relative else 0.0

    def _deviations(self, name, seen):
        ref = numbers(self.reference[name])
        per = [numbers(v) for v in seen if template(v) == template(self.reference[name])]
        out = []
        for i, r in enumerate(ref):
            devs = [abs(p[i] - r) for p in per if len(p) == len(ref)]
            out.append((max(devs) if devs else 0.0, r))
        return out

    def tolerances(self, name: str) -> list:
        """The allowed deviation of each number of a seed-dependent figure.

        Parameters
        ----------
        name : str
            The figure's name.

        Returns
        -------
        list of float
            One tolerance per number, in the phrase's order.
        """
        figure_kind = kind(name, self.reference[name])
        out = []
        for own, ref in self._deviations(name, self.values[name]):
            base = _tolerance(figure_kind, ref) if figure_kind != "exact" else 0.0
            out.append(max(base, self.factor * max(own, self.pooled * abs(ref) if math.isfinite(ref) else 0.0)))
        return out

    def close(self, name: str, got) -> bool:
        """Whether a seed-dependent figure lies within its measured spread.

        Parameters
        ----------
        name : str
            The figure's name.
        got : object
            The built value.

        Returns
        -------
        bool
            True when its words are ones the reference or a seed build gave
            and each number lies within :meth:`tolerances`.
        """
        ref = self.reference[name]
        seen = [ref, *self.values[name]]
        if template(got) not in {template(v) for v in seen}:
            return False
        if not numbers(got) and not numbers(ref):
            return got in seen
        a, b = numbers(got), numbers(ref)
        if len(a) != len(b):
            return False
        infinite = {i for v in seen for i, x in enumerate(numbers(v)) if math.isinf(x)}
        for i, (x, r, tol) in enumerate(zip(a, b, self.tolerances(name))):
            if math.isnan(x):
                return False
            if math.isinf(x) or math.isinf(r):
                if not (x == r or (math.isinf(x) and i in infinite)):
                    return False
                continue
            if abs(x - r) > tol:
                return False
        return True


def compare(found: dict, reference: dict, spread: dict | None = None) -> tuple[list, list, list]:
    """Compare one chapter's build with its reference, figure by figure.

    Parameters
    ----------
    found : dict
        The chapter's findings from the build.
    reference : dict
        Its stored reference.
    spread : dict, optional
        Its seed-dependent figures (``spread.json``'s entry for the chapter).

    Returns
    -------
    missing : list of str
        Figures of the reference that the build lacks.
    new : list of str
        Figures of the build that the reference lacks.
    wrong : list of tuple
        ``(name, built, reference)`` of every figure that did not reproduce.
    """
    got, ref = flatten(found), flatten(reference)
    missing, new = sorted(set(ref) - set(got)), sorted(set(got) - set(ref))
    seeds = Spread(ref, spread or {})
    wrong = []
    for name in sorted(set(ref) & set(got)):
        ok = seeds.close(name, got[name]) if name in seeds.values else close(name, got[name], ref[name])
        if not ok:
            wrong.append((name, got[name], ref[name]))
    return missing, new, wrong
