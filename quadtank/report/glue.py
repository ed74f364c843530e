"""The shared glue of the chapters: :class:`Findings` and the cell formats every chapter uses.

:class:`Findings` glues what a chapter shows (numbers and phrases for the
prose, whole tables, figures) and writes everything it glued to
``$QUADTANK_FINDINGS/<chapter>.json`` when that variable is set (the book
build sets it), for the regression tests of ``tests/test_book.py``.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from quadtank.core.files import atomic_write
from quadtank.core.names import short_label
from quadtank.studies import book_models, stats

__all__ = ["FINDINGS_ENV", "Findings", "cell", "tank_list", "mean_ci", "metrics_as_rows"]

#: Folder the chapters' findings are written to (unset: nothing is written).
FINDINGS_ENV = "QUADTANK_FINDINGS"


def _plain(value):
    """A JSON-ready copy: numpy scalars become Python numbers; non-finite floats stay as strings."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else str(float(value))
    return value


class Findings:
    """What one chapter glues: findings, tables and figures, recorded for the regression tests.

    Parameters
    ----------
    chapter : str
        Name of the chapter's file (``"identification"``); the JSON record is
        ``$QUADTANK_FINDINGS/<chapter>.json``.
    """

    def __init__(self, chapter: str):
        if not chapter or os.sep in chapter:
            raise ValueError(f"chapter must be a plain name, got {chapter!r}")
        self.chapter = chapter
        self.values = {}
        self.started = time.perf_counter()  # the chapter's set-up cell: the clock of :meth:`elapsed`

    def _glue(self, key, value):
        from myst_nb import glue

        glue(key, value, display=False)

    def _write(self):
        folder = os.environ.get(FINDINGS_ENV)
        if folder:
            with atomic_write(Path(folder) / f"{self.chapter}.json", "w") as fh:
                json.dump(_plain(self.values), fh, indent=1, sort_keys=True)

    def add(self, values: dict) -> dict:
        """Glue every ``key: value`` (for ``{glue:text}`` in the prose) and record them.

        Parameters
        ----------
        values : dict
            Findings by glue key.

        Returns
        -------
        dict
            ``values``, for use in later cells.
        """
        for key, value in values.items():
            self._glue(key, value)
            self.values[key] = value
        self._write()
        return values

    def elapsed(self, key: str) -> dict:
        """Glue and record the minutes since this object was made: the chapter's own execution time.

        Called in a chapter's last cell, it measures the chapter in the build
        that executes it (from its set-up cell on), so the prose can quote
        the build's figure instead of a typed one.

        Parameters
        ----------
        key : str
            Glue key; it must name minutes (contain ``minutes``).

        Returns
        -------
        dict
            ``{key: minutes}``, the minutes as text with one decimal.
        """
        if not isinstance(key, str) or "minutes" not in key:
            raise ValueError(f"key must be a glue key that names minutes, got {key!r}")
        return self.add({key: f"{(time.perf_counter() - self.started) / 60:.1f}"})

    def table(self, key: str, frame: pd.DataFrame) -> pd.DataFrame:
        """Glue a whole table as MyST markdown (use ``{glue:md}`` with ``:format: myst``) and record its cells.

        Parameters
        ----------
        key : str
            Glue key.
        frame : pandas.DataFrame
            The table, cells already formatted.

        Returns
        -------
        pandas.DataFrame
            ``frame``.
        """
        from IPython.display import Markdown

        self._glue(key, Markdown(frame.to_markdown(index=False, disable_numparse=True)))
        self.values[f"table:{key}"] = {"columns": list(frame.columns), "rows": frame.astype(str).values.tolist()}
        self._write()
        return frame

    def figure(self, key: str, fig) -> None:
        """Glue a matplotlib figure and close it (so it is shown only where the chapter places it).

        Parameters
        ----------
        key : str
            Glue key.
        fig : matplotlib.figure.Figure
            The figure.
        """
        import matplotlib.pyplot as plt

        self._glue(key, fig)
        plt.close(fig)


def cell(x: float, digits: int) -> str:
    """A table cell: the number with ``digits`` decimals, or ``"diverged"``.

    Parameters
    ----------
    x : float
        The value.
    digits : int
        Decimals.

    Returns
    -------
    str
        The cell.
    """
    return "diverged" if not np.isfinite(x) else f"{x:.{digits}f}"


def tank_list(tanks) -> str:
    """``"h1, h2"``, or ``"no tank"`` for an empty list.

    Parameters
    ----------
    tanks : sequence of str
        Tank names.

    Returns
    -------
    str
        The phrase.
    """
    return ", ".join(tanks) or "no tank"


def mean_ci(values, digits: int) -> str:
    """A table cell: the mean over seeds and its 99 % confidence interval, or the value of a single seed.

    Parameters
    ----------
    values : sequence of float
        One value per seed.
    digits : int
        Decimals.

    Returns
    -------
    str
        ``"mean (low, high)"``, or ``"mean"`` when no interval can be given.
    """
    s = stats.summary(values) if len(values) > 1 else {"mean": float(values[0]), "ci": (float("nan"),) * 2}
    if not np.isfinite(s["ci"][0]):
        return f"{s['mean']:.{digits}f}"
    return f"{s['mean']:.{digits}f} ({s['ci'][0]:.{digits}f}, {s['ci'][1]:.{digits}f})"


def metrics_as_rows(findings: dict, scenarios, names, metrics, paper=()) -> pd.DataFrame:
    """A closed-loop table narrow enough for a page: one row per metric, one column per controller.

    Parameters
    ----------
    findings : dict
        Cells by ``"<scenario>-<controller>-<metric key>"``.
    scenarios : sequence of str
        Row groups, named on their first row.
    names : sequence of str
        Controllers, in column order.
    metrics : sequence of tuple
        ``(row label, metric key)``; a pair of keys gives ``"first / second"``.
    paper : sequence of tuple
        ``(row label, key of book_models.PAPER_TABLE_V)``: the paper's figures, ``–`` where it has none.

    Returns
    -------
    pandas.DataFrame
        Formatted cells, columns ``Scenario``, ``Metric`` and one per controller.
    """
    labels = ["Oracle" if n == "oracle" else short_label(n) for n in names]
    rows = []
    for s in scenarios:
        for i, (label, key) in enumerate((*metrics, *paper)):
            row = {"Scenario": s if i == 0 else "", "Metric": label}
            for n, column in zip(names, labels):
                if i >= len(metrics):
                    ours = book_models.PAPER_TABLE_V[s].get(n)
                    row[column] = f"{ours[key]}" if ours else "–"
                elif isinstance(key, tuple):
                    row[column] = " / ".join(f"{findings[f'{s}-{n}-{k}']}" for k in key)
                else:
                    row[column] = findings[f"{s}-{n}-{key}"]
            rows.append(row)
    return pd.DataFrame(rows)
