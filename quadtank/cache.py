"""On-disk cache of trained models and tuning studies.

The folder is ``$QUADTANK_CACHE`` if set, else ``~/.cache/quadtank``.
Entries are keyed by a hash of everything they depend on (data, settings,
:data:`VERSION`), so a stale entry is never reused: changing any setting
changes the key. Files are written atomically; PINNs are read back with
``torch.load(..., weights_only=True)`` (:func:`quadtank.pinn.load`).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["VERSION", "CACHE_ENV", "cache_dir", "load_pinn", "store_pinn", "optuna_storage"]

#: Bump when a change to the code invalidates cached results.
VERSION = "2"
CACHE_ENV = "QUADTANK_CACHE"


def cache_dir() -> Path:
    """The cache folder (created on first use)."""
    folder = Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "quadtank")
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _pinn_path(key: str) -> Path:
    return cache_dir() / "pinn" / f"{key}.pt"


def load_pinn(key: str):
    """The cached PINN for ``key``, or None. A corrupt file is ignored (and retrained)."""
    from . import pinn

    path = _pinn_path(key)
    if not path.exists():
        return None
    try:
        return pinn.load(path)
    except Exception:  # a truncated or foreign file: train again rather than fail
        return None


def store_pinn(key: str, model) -> Path:
    """Store a trained PINN under ``key``; returns the path."""
    from . import pinn

    path = _pinn_path(key)
    pinn.save(model, path)
    return path


def optuna_storage(url: str | None = None) -> str:
    """Optuna storage URL: ``url`` if given, else a SQLite file in the cache folder."""
    return url or f"sqlite:///{cache_dir() / 'optuna.db'}"
