"""Atomic writes, output paths and the sweep of temporary files a killed writer left behind."""

from __future__ import annotations

import contextlib
import os
import tempfile

from quadtank.core.interrupts import uninterrupted

__all__ = ["atomic_write", "sweep_temporaries", "pending_temporaries", "writable_path"]

#: Mark in the name of every temporary file the package writes (only such files are ever swept).
TEMPORARY_MARK = "quadtank-tmp-"


@contextlib.contextmanager
def atomic_write(path, mode: str = "wb"):
    """Open a hidden temporary file beside ``path`` and move it over ``path`` on success.

    A reader never sees a partial file: the data appear under ``path`` only
    once the block has finished without an exception. On any exception
    (``KeyboardInterrupt`` included, and SIGTERM in the command line, which
    turns it into ``SystemExit``) the temporary file is removed. A process
    killed outright leaves a hidden ``.<name>.<pid>.quadtank-tmp-<random>.tmp``
    behind; :func:`sweep_temporaries` removes it on the next write of the same
    file (or the next batch in its folder), once that process has ended and
    only if this user owns it. The folder is created if needed; the file gets
    the usual permissions of a new file (the umask applies). A symbolic link
    at ``path`` is followed: the file it names is replaced.

    Parameters
    ----------
    path : str or os.PathLike
        Target file.
    mode : {"wb", "w"}
        Binary or text mode of the temporary file.

    Yields
    ------
    file object
        The open temporary file.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "out.txt"
    >>> with atomic_write(target, "w") as fh:
    ...     _ = fh.write("done")
    >>> target.read_text()
    'done'
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
    path = os.path.realpath(writable_path(path, "path"))  # a symbolic link: the file it names is replaced
    folder = os.path.dirname(path)
    os.makedirs(folder, exist_ok=True)
    sweep_temporaries(folder, os.path.basename(path))  # what a killed earlier write of this file left behind
    tmp = None
    try:
        with uninterrupted():  # a SIGTERM now is raised once the name below is kept, never in between
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{os.path.basename(path)}.{os.getpid()}.{TEMPORARY_MARK}",
                                       suffix=".tmp")
        with os.fdopen(fd, mode, **({"newline": ""} if mode == "w" else {})) as fh:
            yield fh
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def _temporary_pattern(name: str | None = None):
    """The names :func:`atomic_write` gives its temporaries (of ``name``, or of any file); group 1 is the writer's pid."""
    import re

    target = re.escape(name) if name is not None else ".+"
    return re.compile(rf"\.{target}\.(\d+)\.{re.escape(TEMPORARY_MARK)}[^/]+\.tmp")


def sweep_temporaries(folder, name: str | None = None) -> int:
    """Remove the temporary files :func:`atomic_write` left in ``folder`` for processes that no longer run.

    Only files with the package's own mark (``.<name>.<pid>.quadtank-tmp-*.tmp``),
    owned by this user and left by a process that has ended are removed:
    another program's ``.tmp`` file, or a user's, is never touched.

    Parameters
    ----------
    folder : str or os.PathLike
        Folder to sweep (nothing happens if it does not exist).
    name : str, optional
        Only the temporaries of this target file.

    Returns
    -------
    int
        How many files were removed.
    """
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        return 0
    pattern = _temporary_pattern(name)
    removed = 0
    for entry in os.listdir(folder):
        m = pattern.fullmatch(entry)
        if not m or _alive(int(m.group(1))):
            continue
        full = os.path.join(folder, entry)
        try:
            st = os.lstat(full)
            if st.st_uid != os.getuid() or not os.path.isfile(full) or os.path.islink(full):
                continue
            os.unlink(full)
            removed += 1
        except FileNotFoundError:
            pass
    return removed


def pending_temporaries(folder) -> list:
    """The package's temporary files in ``folder`` (of writes still under way, or of processes not yet swept).

    Parameters
    ----------
    folder : str or os.PathLike
        Folder to look in.

    Returns
    -------
    list of str
        Their names.
    """
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        return []
    pattern = _temporary_pattern()
    return sorted(name for name in os.listdir(folder) if pattern.fullmatch(name))


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def writable_path(path, name: str) -> str:
    """Check, before any long work, that a file can be written at ``path``; ``ValueError`` naming ``name`` if not.

    Only a regular file or a new name will do: a directory, a device, a FIFO
    or a socket at ``path`` is refused (a symbolic link is followed to what it
    names, and that is checked). The folder is probed by creating and removing
    a temporary file in it, so a place that cannot hold files (``/proc``, a
    read-only mount) is refused now, not after the work.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write later.
    name : str
        The option or argument that gave it.

    Returns
    -------
    str
        ``path``.
    """
    import stat

    path = os.fspath(path)
    if not path:
        raise ValueError(f"{name} must be a file name, got an empty string")
    if os.path.isdir(path) or path.endswith(os.sep):
        raise ValueError(f"{name}: {path} is a directory, not a file")
    target = os.path.realpath(path)
    if os.path.lexists(target):
        mode = os.stat(target).st_mode
        if not stat.S_ISREG(mode):
            raise ValueError(f"{name}: {path} is not a regular file (a device, FIFO, socket or directory is never "
                             "replaced)")
    folder = os.path.dirname(target)
    existing = folder
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        raise ValueError(f"{name}: cannot create {folder}: {existing} is a file")
    if not os.access(existing, os.W_OK | os.X_OK) or (os.path.exists(target) and not os.access(target, os.W_OK)):
        raise ValueError(f"{name}: {path} is not writable")
    with uninterrupted():  # what os.access cannot see: a file system that takes no new files
        try:
            fd, probe = tempfile.mkstemp(dir=existing, prefix=".quadtank-probe-")
        except OSError as exc:
            raise ValueError(f"{name}: cannot write in {existing} ({exc.strerror})") from None
        os.close(fd)
        os.unlink(probe)
    return path
