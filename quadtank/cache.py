"""On-disk cache of trained models, tuning studies and batch runs.

The folder is ``$QUADTANK_CACHE`` if set, else ``~/.cache/quadtank``.
Entries are keyed by a hash of everything they depend on (data, settings,
:data:`VERSION`; :func:`quadtank._checks.content_hash`), so a stale entry is
never reused: changing any setting changes the key. This module only names
the places; the modules that own a kind of file read and write it
(:func:`quadtank.pinn.save` and :func:`quadtank.pinn.load` for networks,
read back with ``torch.load(..., weights_only=True)``).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["VERSION", "CACHE_ENV", "cache_dir", "entry", "optuna_storage"]

#: Bump when a change to the code invalidates cached results.
VERSION = "2"
CACHE_ENV = "QUADTANK_CACHE"


def cache_dir() -> Path:
    """The cache folder, created on first use.

    Returns
    -------
    pathlib.Path
        ``$QUADTANK_CACHE``, or ``~/.cache/quadtank``.
    """
    folder = Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "quadtank")
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{CACHE_ENV}: {folder} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{CACHE_ENV}: cannot create the cache folder {folder} ({exc.strerror})") from None
    return folder


def entry(kind: str, key: str, suffix: str = "") -> Path:
    """Path of the cache entry ``key`` of one kind (the file may not exist yet).

    Parameters
    ----------
    kind : str
        Sub-folder, e.g. ``"pinn"`` or ``"batch"``.
    key : str
        Content hash of what the entry depends on.
    suffix : str
        File-name suffix, e.g. ``".pt"``.

    Returns
    -------
    pathlib.Path
        ``cache_dir() / kind / (key + suffix)``.
    """
    for name, value in (("kind", kind), ("key", key)):
        if not value or os.sep in value or value.startswith("."):
            raise ValueError(f"{name} must be a plain, non-empty file name, got {value!r}")
    return cache_dir() / kind / f"{key}{suffix}"


def optuna_storage(url: str | None = None) -> str:
    """Optuna storage URL: ``url`` if given, else a SQLite file in the cache folder.

    Parameters
    ----------
    url : str, optional
        Any Optuna RDB URL.

    Returns
    -------
    str
        The storage URL.
    """
    return url or f"sqlite:///{cache_dir() / 'optuna.db'}"
