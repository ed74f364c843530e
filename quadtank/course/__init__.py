"""The course's graded assignments: the catalogue, per-student variants, release, the checks
a student runs, and grading a class out of process.

Modules of quadtank.course
--------------------------
- :mod:`quadtank.course.checks`: The course's one result type, :class:`Check`, and the checks of the
  dictionary and NMPC assignments.
- :mod:`quadtank.course.catalogue`: The course's graded assignments: their answers, variants and checks.
- :mod:`quadtank.course.variants`: Per-student variants, and checking an answer against one.
- :mod:`quadtank.course.release`: Releasing an assignment: student notebooks without solutions, one per
  student of a roster.
- :mod:`quadtank.course.sandbox`: The sandbox a submission's kernel runs in: bubblewrap, with no network and
  a read-only system (used by the grader; its names are not re-exported here).
- :mod:`quadtank.course.settings`: How a class's submissions are graded: their limits, how many at once,
  the checks' scale, the extra outputs.
- :mod:`quadtank.course.worker`: The processes one submission is graded in: the worker that drives its
  sandboxed kernel, and the check's (its names but ``extract_answers`` are not re-exported here).
- :mod:`quadtank.course.grader`: Grading a class's submissions, each out of process.
"""

from quadtank.course.catalogue import (
    ASSIGNMENTS,
    MEMORY_MB,
    STATUSES,
    TIMEOUT,
    Answer,
    Assignment,
    dictionary_record,
    nmpc_checks,
    plain,
)
from quadtank.course.checks import (
    DICTIONARY_POINTS,
    NMPC_POINTS,
    Check,
    check_dictionary,
    check_nmpc_weights,
    dictionary_baseline,
    holdout_score,
    settings_check,
    weights_baseline,
)
from quadtank.course.grader import grade, submission_paths
from quadtank.course.release import (
    SECRET_VARIABLE,
    read_roster,
    read_secret,
    release,
    strip_solutions,
    student_notebook,
    variant_cell,
)
from quadtank.course.settings import GradingSettings
from quadtank.course.variants import Feedback, check, shown_part, student_variant, variant, variant_digest
from quadtank.course.worker import extract_answers

__all__ = [
    "Check",
    "dictionary_record",
    "check_dictionary",
    "check_nmpc_weights",
    "dictionary_baseline",
    "holdout_score",
    "settings_check",
    "weights_baseline",
    "DICTIONARY_POINTS",
    "NMPC_POINTS",
    "TIMEOUT",
    "MEMORY_MB",
    "STATUSES",
    "Answer",
    "Assignment",
    "nmpc_checks",
    "ASSIGNMENTS",
    "plain",
    "variant",
    "student_variant",
    "check",
    "Feedback",
    "strip_solutions",
    "student_notebook",
    "read_roster",
    "read_secret",
    "SECRET_VARIABLE",
    "release",
    "extract_answers",
    "grade",
    "submission_paths",
    "shown_part",
    "variant_digest",
    "variant_cell",
    "GradingSettings",
]
