"""The book's studies: its models and the paper's tables, the real-time factor, multi-seed
batches with their statistics, robustness, the non-minimum-phase plant and the theory
chapter's small systems.

Modules of quadtank.studies
---------------------------
- :mod:`quadtank.studies.stats`: Statistics over seeds (Table V and the paper's claims).
- :mod:`quadtank.studies.book_models`: The book's models: the identification setting behind its controllers,
  and the paper's tables.
- :mod:`quadtank.studies.rti_speed`: How fast the book's controllers run: the real-time factor of the compiled loop.
- :mod:`quadtank.studies.runspec`: What a closed-loop run of a batch is asked for, in one frozen object.
- :mod:`quadtank.studies.batch`: Multi-seed closed-loop batches (Sections V-G to V-I), parallel and resumable.
- :mod:`quadtank.studies.robustness`: Plants that are not the model: mismatch, a disturbance, offset-free control.
- :mod:`quadtank.studies.nonminimum`: The non-minimum-phase plant in closed loop: the rim, the study, the horizon.
- :mod:`quadtank.studies.toys`: Small systems for the theory chapter (Section II): each shows one idea in isolation.
"""

from quadtank.studies.batch import (
    BATCH_CONTROLLERS,
    MAX_SEEDS,
    METRICS,
    SHARED_RUNS,
    bands,
    cluster_speedup,
    connect,
    run_batch,
    run_key,
    run_name,
    summarize,
)
from quadtank.studies.book_models import (
    ORACLE_SUBSTEPS,
    PAPER_TABLE_III,
    PAPER_TABLE_V,
    control_data,
    control_models,
    control_setup,
    tanks_at_or_below_paper,
)
from quadtank.studies.nonminimum import (
    HORIZON_VARIANTS,
    NONMINIMUM_FORMULATIONS,
    NONMINIMUM_SCENARIO,
    STEADY_WEIGHT,
    horizon_study,
    nonminimum_loop,
    nonminimum_study,
    rim_runs,
)
from quadtank.studies.robustness import (
    FORMULATIONS,
    SCENARIO,
    TAIL,
    TOLERANCE,
    Formulation,
    compare_formulations,
    disturbance,
    load_run,
    mismatch_cases,
    recovery_time,
    run_study,
)
from quadtank.studies.rti_speed import SPEED_VARIANTS  # rti_speed itself: quadtank.studies.rti_speed.rti_speed
from quadtank.studies.runspec import RunSpec
from quadtank.studies.stats import hedges_g, rank_biserial, summary
from quadtank.studies.toys import (
    STATE_ONLY,
    OneTank,
    OneTankResult,
    control_affine_toy,
    edmd,
    one_tank_pinn,
    slow_manifold,
    slow_manifold_koopman,
)

__all__ = [
    "RunSpec",
    "summary",
    "hedges_g",
    "rank_biserial",
    "PAPER_TABLE_III",
    "PAPER_TABLE_V",
    "control_data",
    "control_setup",
    "control_models",
    "tanks_at_or_below_paper",
    "ORACLE_SUBSTEPS",
    "SPEED_VARIANTS",
    "connect",
    "cluster_speedup",
    "run_batch",
    "run_key",
    "summarize",
    "bands",
    "METRICS",
    "BATCH_CONTROLLERS",
    "run_name",
    "MAX_SEEDS",
    "SHARED_RUNS",
    "SCENARIO",
    "TAIL",
    "TOLERANCE",
    "Formulation",
    "FORMULATIONS",
    "mismatch_cases",
    "disturbance",
    "recovery_time",
    "run_study",
    "load_run",
    "compare_formulations",
    "rim_runs",
    "STEADY_WEIGHT",
    "NONMINIMUM_SCENARIO",
    "NONMINIMUM_FORMULATIONS",
    "HORIZON_VARIANTS",
    "nonminimum_loop",
    "nonminimum_study",
    "horizon_study",
    "slow_manifold",
    "slow_manifold_koopman",
    "edmd",
    "control_affine_toy",
    "STATE_ONLY",
    "one_tank_pinn",
    "OneTank",
    "OneTankResult",
]
