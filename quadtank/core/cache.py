"""On-disk cache of trained models, tuning studies and batch runs.

The folder is ``$QUADTANK_CACHE`` if set, else ``~/.cache/quadtank``.
Entries are keyed by a hash of everything they depend on
(:func:`quadtank.core.hashing.content_hash`): the data, the settings, and the
code, as :func:`code_fingerprint` of the package modules that computed them,
so a stale entry is never reused. Changing a setting, editing or upgrading
a module those results depend on, or upgrading a library that computes them
changes the key; editing a module they do not depend on does not. This module only names
the places; the modules that own a kind of file read and write it
(:func:`quadtank.models.pinn.save` and :func:`quadtank.models.pinn.load` for networks,
read back with ``torch.load(..., weights_only=True)``).
"""

from __future__ import annotations

import ast
import contextlib
import fcntl
import functools
import hashlib
import os
import sys
from importlib import metadata
from pathlib import Path

__all__ = ["CACHE_ENV", "LIBRARIES", "KINDS", "cache_dir", "code_fingerprint", "import_closure", "entry", "optuna_storage",
           "locked", "claim", "summary", "clear"]

CACHE_ENV = "QUADTANK_CACHE"
#: Libraries whose version is part of every code fingerprint: an upgrade of one changes what they compute.
LIBRARIES = ("numpy", "scipy", "casadi", "torch", "optuna", "filterpy")
_PACKAGE = Path(__file__).resolve().parent.parent
#: What the cache holds: kind -> the files of that kind (relative to the cache folder).
KINDS = {"pinn": ("pinn", "pinn-locks"), "estimates": ("estimates", "estimates-locks"), "batch": ("batch",),
         "compiled": ("compiled",), "studies": ("optuna.db", "optuna.db.lock", "optuna-locks")}


def _file(name: str) -> Path:
    """The source file of package module ``name`` (dotted below the package: ``"models.pinn"``, ``"plant"``)."""
    parts = name.split(".")
    if not name or not all(p.isidentifier() for p in parts):
        raise ValueError(f"modules: quadtank has no module {name!r}")
    base = _PACKAGE.joinpath(*parts)
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    raise ValueError(f"modules: quadtank has no module {name!r}")


def _is_module(name: str) -> bool:
    try:
        _file(name)
    except ValueError:
        return False
    return True


def _stat(name: str) -> tuple:
    stat = _file(name).stat()
    return stat.st_mtime_ns, stat.st_size


def _imports(name: str) -> frozenset:
    """The package modules that module ``name`` imports anywhere in its source (lazy imports included)."""
    return _parsed_imports(name, *_stat(name))


def _absolute(name: str, node: ast.ImportFrom) -> str:
    """The dotted module (below the package) an ``ImportFrom`` of module ``name`` names; "" outside the package."""
    if node.level == 0:
        parts = (node.module or "").split(".")
        return ".".join(parts[1:]) if parts[0] == "quadtank" else ""
    package = name.split(".") if _file(name).name == "__init__.py" else name.split(".")[:-1]
    base = package[: len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


@functools.cache
def _parsed_imports(name: str, mtime_ns: int, size: int) -> frozenset:
    tree = ast.parse(_file(name).read_text(), filename=str(_file(name)))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and (node.module or "").split(".")[0] != "quadtank":
                continue
            module = _absolute(name, node)
            for alias in node.names:  # from quadtank.a import b: module a.b, or a name of module a
                child = f"{module}.{alias.name}" if module else alias.name
                out.add(child if _is_module(child) else module)
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".", 1)[1] for a in node.names if a.name.startswith("quadtank."))
    return frozenset(m for m in out if m and _is_module(m))


def import_closure(*modules: str) -> tuple:
    """The package modules that ``modules`` depend on: themselves and all they import, directly or not.

    Parameters
    ----------
    *modules : str
        Module names inside the package, dotted below it (``"models.pinn"``, ``"studies.batch"``).

    Returns
    -------
    tuple of str
        The closure, sorted.

    Examples
    --------
    >>> "plant.ode" in import_closure("models.pinn") and "nmpc" not in import_closure("models.pinn")
    True
    """
    todo = list(modules)
    seen = set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        _file(name)  # refuses a name that is no module of the package
        seen.add(name)
        todo.extend(_imports(name) - seen)
    return tuple(sorted(seen))


@functools.cache
def _module_digest(name: str, mtime_ns: int, size: int) -> str:
    # the syntax tree, not the text: an edit of a comment or of the layout changes no result
    tree = ast.parse(_file(name).read_text())
    return hashlib.sha256(ast.dump(tree).encode()).hexdigest()


def code_fingerprint(*modules: str) -> str:
    """A hash of the code that computes a cached result: its modules' import closure and the libraries' versions.

    Parameters
    ----------
    *modules : str
        The package modules that compute the result (their imports are followed).

    Returns
    -------
    str
        SHA-256 over the syntax tree of every module of :func:`import_closure`
        and the installed versions of :data:`LIBRARIES`.
    """
    h = hashlib.sha256()
    for name in import_closure(*modules):
        h.update(f"{name}:{_module_digest(name, *_stat(name))};".encode())
    h.update(_library_versions().encode())
    return h.hexdigest()


@functools.cache
def _library_versions() -> str:
    out = []
    for library in LIBRARIES:
        try:
            out.append(f"{library}={metadata.version(library)}")
        except metadata.PackageNotFoundError:
            out.append(f"{library}=absent")
    return ";".join(out)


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


#: Longest wait for a lock another process holds [s]: six hours, longer than any computation the book makes.
LOCK_TIMEOUT = 6 * 3600.0


@contextlib.contextmanager
def locked(path, waiting: str | None = None):
    """Hold an exclusive ``flock`` on the file ``path`` (created if missing).

    The lock ends with the block, or with the process that holds it, however it ends. A lock
    another process holds is waited for, up to :data:`LOCK_TIMEOUT` (then a ``ValueError``).

    Parameters
    ----------
    path : str or pathlib.Path
        The lock file.
    waiting : str, optional
        Printed on stderr if another process holds the lock and this one must wait.

    Yields
    ------
    None
        While the lock is held.
    """
    import stat
    import time

    try:  # without blocking: a FIFO in its place never hangs the process
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NONBLOCK, 0o644)
    except OSError as exc:
        raise ValueError(f"cache: the lock {path} is not a regular file ({exc.strerror})") from None
    with os.fdopen(fd, "a") as lock:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ValueError(f"cache: the lock {path} is not a regular file")
        deadline, said = time.monotonic() + LOCK_TIMEOUT, False
        while True:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if waiting and not said:
                    print(waiting, file=sys.stderr)
                    said = True
                if time.monotonic() > deadline:
                    raise ValueError(f"cache: another process has held {path} for over {LOCK_TIMEOUT:g} s; "
                                     "if it hangs, stop it (its lock ends with it)") from None
                time.sleep(0.2)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


@contextlib.contextmanager
def claim(kind: str, key: str, what: str):
    """Compute the entry ``key`` of one kind in one process at a time.

    The caller looks the entry up again inside the block: a process that
    had to wait finds what the other one stored, and reads it instead of
    computing it a second time. Two chapters that ask for the same PINN at
    once thus train it once. The lock files live in the kind's lock folder
    (its entry of :data:`KINDS` that ends in ``-locks``), which :func:`clear`
    removes with the kind.

    Parameters
    ----------
    kind : {"pinn", "estimates", "studies"}
        A kind of :data:`KINDS` with a lock folder.
    key : str
        The entry's key (as for :func:`entry`).
    what : str
        What is computed, for the line printed on stderr when this process waits.

    Yields
    ------
    None
        While this process alone may compute the entry.
    """
    folders = [name for name in KINDS.get(kind, ()) if name.endswith("-locks")]
    if not folders:
        with_locks = [k for k, names in KINDS.items() if any(n.endswith("-locks") for n in names)]
        raise ValueError(f"kind must be one with locks ({', '.join(with_locks)}), got {kind!r}")
    path = entry(folders[0], key, ".lock")
    path.parent.mkdir(parents=True, exist_ok=True)
    with locked(path, f"{what}: another process is computing it; waiting for it to finish"):
        yield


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


def _files(kind: str) -> list:
    out = []
    for name in KINDS[kind]:
        path = cache_dir() / name
        if path.is_dir() and not path.is_symlink():
            out.extend(p for p in path.rglob("*") if p.is_file() or p.is_symlink())
        elif path.exists() or path.is_symlink():
            out.append(path)
    return out


def _count(files: list) -> dict:
    """``{"files", "bytes"}`` of ``files``, a file with several hard links (a batch's run, filed twice) counted once.

    Lock files (``*.lock``, see :func:`locked`) hold nothing and are not counted.
    """
    sizes = {}
    for p in files:
        if p.name.endswith(".lock"):
            continue
        st = p.lstat()
        sizes[st.st_dev, st.st_ino] = st.st_size
    return {"files": len(sizes), "bytes": sum(sizes.values())}


def summary() -> dict:
    """What the cache folder holds, by kind.

    Returns
    -------
    dict
        ``{"folder": str, "kinds": {kind: {"files": int, "bytes": int}}}``
        for every kind of :data:`KINDS`; a file linked under two names
        (a batch's run is also filed in the batches' shared folder) counts
        once, and lock files are not counted.
    """
    kinds = {kind: _count(_files(kind)) for kind in KINDS}
    return {"folder": str(cache_dir()), "kinds": kinds}


def clear(kinds=None) -> dict:
    """Remove cached entries: every kind of :data:`KINDS`, or those named.

    Only the cache's own entries are removed; anything else in the folder stays.

    Parameters
    ----------
    kinds : iterable of str, optional
        Kinds to remove (default: all).

    Returns
    -------
    dict
        ``{kind: {"files": int, "bytes": int}}`` of what was removed.
    """
    import shutil

    names = list(KINDS) if kinds is None else list(kinds)
    bad = [k for k in names if k not in KINDS]
    if bad or not names:
        raise ValueError(f"kinds must be among {tuple(KINDS)}, got {names!r}")
    removed = {}
    for kind in names:
        removed[kind] = _count(_files(kind))
        for name in KINDS[kind]:
            path = cache_dir() / name
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            elif path.exists() or path.is_symlink():
                path.unlink()
    return removed
