r"""What the chapters show, formatted: one module per chapter and the shared glue.

The report layer only formats. The numbers are computed by the modules of
their concept (:mod:`quadtank.plant`, :mod:`quadtank.models.evaluation`,
:mod:`quadtank.sysid`, :mod:`quadtank.studies.stats`, :mod:`quadtank.studies.batch`,
:mod:`quadtank.studies`, ...), in a visible cell of the chapter; a
function here turns their results into what the page quotes:

- a *findings* function returns a ``{key: value}`` dict of the numbers and
  short phrases the prose quotes (formatted as the prose shows them);
- a *table* function returns a :class:`pandas.DataFrame` of formatted cells,
  which :meth:`~quadtank.report.glue.Findings.table` glues as one MyST table
  inside the chapter's ``{table}`` directive (so it is numbered);
- figures come from :mod:`quadtank.plotting` and are glued with
  :meth:`~quadtank.report.glue.Findings.figure`.

Modules: :mod:`~quadtank.report.glue` (:class:`Findings`, the cell formats),
and one per chapter: :mod:`~quadtank.report.theory`,
:mod:`~quadtank.report.plant`, :mod:`~quadtank.report.identification`,
:mod:`~quadtank.report.generalisation`,
:mod:`~quadtank.report.nmpc`, :mod:`~quadtank.report.statistics`,
:mod:`~quadtank.report.robustness`, :mod:`~quadtank.report.nonminimum`,
:mod:`~quadtank.report.rig`.

:class:`Findings` also writes everything a chapter glued to
``$QUADTANK_FINDINGS/<chapter>.json`` when that variable is set (the book
build sets it). ``tests/test_book.py`` reads those files after a paper-scale
build and checks the chapters' statements and the stored reference figures
(``tests/reference/findings.json``), with a tolerance per kind of figure.
"""

from . import generalisation, identification, nmpc, nonminimum, plant, rig, robustness, statistics, theory
from .glue import FINDINGS_ENV, Findings, cell, mean_ci, metrics_as_rows, tank_list

__all__ = ["FINDINGS_ENV", "Findings", "cell", "mean_ci", "metrics_as_rows", "tank_list", "generalisation",
           "identification", "nmpc", "nonminimum", "plant", "rig", "robustness", "statistics", "theory"]
