"""Utilities every layer uses: validators, atomic files, SIGTERM deferral, content hashes, threads,
the scale a run is made at, the model and controller names, the cache, CasADi's tools and the roles.

Modules of quadtank.core
------------------------
- :mod:`quadtank.core.validate`: Validators shared by every layer: each names the field it rejects, in one
  ``ValueError``.
- :mod:`quadtank.core.files`: Atomic writes, output paths and the sweep of temporary files a killed writer left behind.
- :mod:`quadtank.core.interrupts`: SIGTERM deferral: sections a termination must not cut in half.
- :mod:`quadtank.core.hashing`: Content hashes of arrays and settings, the keys of every cached result.
- :mod:`quadtank.core.threads`: Worker counts, compute threads and the allocator's kept memory.
- :mod:`quadtank.core.scales`: Run-time settings: the scale a chapter runs at, and what is read from the environment.
- :mod:`quadtank.core.names`: The book's model and controller names, with the labels and line styles every
  table and figure uses.
- :mod:`quadtank.core.cache`: On-disk cache of trained models, tuning studies and batch runs.
- :mod:`quadtank.core.casadi_tools`: CasADi plumbing kept out of the optimal-control code: qpOASES's banner
  and JIT builds.
- :mod:`quadtank.core.roles`: The roles of a closed loop, as small protocols: what a controller and an
  estimator must offer.
"""

from quadtank.core.cache import (
    CACHE_ENV,
    KINDS,
    LIBRARIES,
    cache_dir,
    claim,
    clear,
    code_fingerprint,
    entry,
    import_closure,
    locked,
    optuna_storage,
    summary,
)
from quadtank.core.casadi_tools import (
    COMPILE_FLAGS,
    DENSE_PRODUCT,
    FAST_DENSE_PRODUCT,
    VECTOR_FLAGS,
    can_compile,
    compile_flags,
    compiled,
    compiler,
    faster_products,
    jit_options,
    scratch_directory,
    silenced_stdout,
)
from quadtank.core.files import atomic_write, pending_temporaries, sweep_temporaries, writable_path
from quadtank.core.hashing import content_hash, describe
from quadtank.core.interrupts import sigterm_allowed, sigterm_deferred, terminate_on_sigterm, terminated
from quadtank.core.names import CONTROLLER_NAMES, MODEL_NAMES, NAMES, Name, label, short_label, style
from quadtank.core.roles import Controller, Decision, Estimator, Policy
from quadtank.core.scales import FAST, FAST_ENV, PAPER, PINN_SEED_ENV, Scale, fast_mode, pinn_seed, progress_disabled, scale
from quadtank.core.threads import (
    MAX_JOBS,
    THREADS_ENV,
    check_jobs,
    compute_threads,
    keep_freed_memory,
    thread_limit,
)
from quadtank.core.validate import (
    as_finite_array,
    nearest_index,
    non_negative,
    non_negative_int,
    positive,
    positive_int,
    voltages,
)

__all__ = [
    "as_finite_array",
    "voltages",
    "positive",
    "non_negative",
    "positive_int",
    "non_negative_int",
    "nearest_index",
    "atomic_write",
    "sweep_temporaries",
    "pending_temporaries",
    "writable_path",
    "sigterm_deferred",
    "sigterm_allowed",
    "terminate_on_sigterm",
    "terminated",
    "content_hash",
    "describe",
    "THREADS_ENV",
    "MAX_JOBS",
    "check_jobs",
    "compute_threads",
    "thread_limit",
    "keep_freed_memory",
    "Scale",
    "PAPER",
    "FAST",
    "scale",
    "FAST_ENV",
    "PINN_SEED_ENV",
    "fast_mode",
    "pinn_seed",
    "progress_disabled",
    "Name",
    "NAMES",
    "MODEL_NAMES",
    "CONTROLLER_NAMES",
    "label",
    "short_label",
    "style",
    "CACHE_ENV",
    "LIBRARIES",
    "KINDS",
    "cache_dir",
    "code_fingerprint",
    "import_closure",
    "entry",
    "optuna_storage",
    "locked",
    "claim",
    "summary",
    "clear",
    "silenced_stdout",
    "scratch_directory",
    "jit_options",
    "compiled",
    "compiler",
    "can_compile",
    "faster_products",
    "COMPILE_FLAGS",
    "VECTOR_FLAGS",
    "compile_flags",
    "DENSE_PRODUCT",
    "FAST_DENSE_PRODUCT",
    "Decision",
    "Controller",
    "Estimator",
    "Policy",
]
