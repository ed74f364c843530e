"""Atomic writes, output paths and the sweep of temporary files a killed writer left behind."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import time

from quadtank.core.interrupts import uninterrupted

__all__ = ["atomic_write", "sweep_temporaries", "pending_temporaries", "writable_path", "writable_folder",
           "open_regular", "NAME_MAX"]

#: Mark in the name of every temporary file the package writes (only such files are ever swept).
TEMPORARY_MARK = "quadtank-tmp-"


@contextlib.contextmanager
def atomic_write(path, mode: str = "wb", follow: bool = True):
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
    at ``path`` is followed, and the file it names is replaced; with
    ``follow=False`` the link itself is replaced (for files in a folder the
    package owns: a run, a cache entry), so nothing outside is written.

    Parameters
    ----------
    path : str or os.PathLike
        Target file.
    mode : {"wb", "w"}
        Binary or text mode of the temporary file.
    follow : bool
        Follow a symbolic link at ``path`` (the default) or replace it; then
        a directory at ``path`` (in a folder the package owns) is renamed
        aside, with a line on stderr, instead of blocking the write.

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
    if follow:
        path = os.path.realpath(writable_path(path, "path"))  # a symbolic link: the file it names is replaced
    else:  # the link itself is replaced: the folder is resolved, the name kept
        path = os.path.join(os.path.realpath(os.path.dirname(os.path.abspath(path))), os.path.basename(path))
        if os.path.isdir(path) and not os.path.islink(path):  # in the package's own folder: set aside, named
            aside = f"{path}.damaged-{int(time.time())}-{os.getpid()}"
            os.rename(path, aside)
            print(f"{os.path.basename(path)}: a directory stood where this file belongs; it is set aside as {aside}",
                  file=sys.stderr)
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


def _temporary_pattern(name=None):
    """The names :func:`atomic_write` gives its temporaries (of ``name``, of any of several names, or of any file).

    Group 1 is the writer's pid.
    """
    import re

    names = [name] if isinstance(name, str) else (None if name is None else sorted(name))
    target = ".+" if names is None else "(?:" + "|".join(re.escape(n) for n in names) + ")"
    return re.compile(rf"\.{target}\.(\d+)\.{re.escape(TEMPORARY_MARK)}[^/]+\.tmp")


def sweep_temporaries(folder, name=None) -> int:
    """Remove the temporary files :func:`atomic_write` left in ``folder`` for processes that no longer run.

    Only files with the package's own mark (``.<name>.<pid>.quadtank-tmp-*.tmp``),
    owned by this user and left by a process that has ended are removed:
    another program's ``.tmp`` file, or a user's, is never touched.

    Parameters
    ----------
    folder : str or os.PathLike
        Folder to sweep (nothing happens if it does not exist).
    name : str or collection of str, optional
        Only the temporaries of this target file, or of these (a batch
        sweeps those of the runs it writes, never another file's).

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


def pending_temporaries(folder, name=None) -> list:
    """The package's temporary files in ``folder`` (of writes still under way, or of processes not yet swept).

    Parameters
    ----------
    folder : str or os.PathLike
        Folder to look in.
    name : str or collection of str, optional
        Only the temporaries of this target file, or of these.

    Returns
    -------
    list of str
        Their names.
    """
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        return []
    pattern = _temporary_pattern(name)
    return sorted(entry for entry in os.listdir(folder) if pattern.fullmatch(entry))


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
    if len(os.path.basename(target).encode()) + _TEMPORARY_EXTRA > NAME_MAX:
        raise ValueError(f"{name}: the name {os.path.basename(target)[:40]}... is too long to be written atomically "
                         f"(at most {NAME_MAX - _TEMPORARY_EXTRA} bytes)")
    if os.path.exists(target) and not os.access(target, os.W_OK):
        raise ValueError(f"{name}: {path} is not writable")
    _probe(os.path.dirname(target), name)
    return path


#: Longest file name most file systems take [bytes].
NAME_MAX = 255
#: What a temporary name adds to its target's: a dot, the pid, the mark, a random part and ".tmp" [bytes].
_TEMPORARY_EXTRA = 40


def _probe(folder: str, name: str) -> None:
    """Refuse, naming ``name``, a folder that cannot be created or cannot take a new file (tried, then removed)."""
    existing = folder
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        raise ValueError(f"{name}: cannot create {folder}: {existing} is a file")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{name}: {folder} is not writable")
    with uninterrupted():  # what os.access cannot see: a file system that takes no new files
        try:
            fd, probe = tempfile.mkstemp(dir=existing, prefix=".quadtank-probe-")
        except OSError as exc:
            raise ValueError(f"{name}: cannot write in {existing} ({exc.strerror})") from None
        os.close(fd)
        os.unlink(probe)


def writable_folder(path, name: str) -> str:
    """Check, before any long work, that files can be written in the folder ``path``; ``ValueError`` if not.

    An existing folder, or a name that can be created as one, will do; a
    file, a link to one, or a place that takes no new files (``/proc``, a
    read-only mount) is refused now, not after the work.

    Parameters
    ----------
    path : str or os.PathLike
        The folder to write in later.
    name : str
        The option or argument that gave it.

    Returns
    -------
    str
        ``path``.
    """
    path = os.fspath(path)
    if not path:
        raise ValueError(f"{name} must be a folder name, got an empty string")
    target = os.path.realpath(path)
    if os.path.exists(target) and not os.path.isdir(target):
        raise ValueError(f"{name}: {path} is a file, not a folder")
    _probe(target, name)
    return path


def open_regular(path, name: str, follow: bool = True, limit: int | None = None):
    """Open ``path`` for reading only if it is a regular file; ``ValueError`` naming ``name`` otherwise.

    The file is opened without blocking (a FIFO never hangs the reader) and
    checked on the open descriptor, so what is checked is what is read: a
    directory, a FIFO, a socket, a device, or a link to one of them, is
    refused before a byte is read. With ``follow=False`` a symbolic link is
    refused too.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    name : str
        What the file is, for the message (an option, or a kind of file).
    follow : bool
        Follow a symbolic link to the file it names.
    limit : int, optional
        Largest size accepted [bytes].

    Returns
    -------
    io.BufferedReader
        The file, open in binary mode (the caller closes it).

    Examples
    --------
    >>> open_regular("/dev/null", "data")
    Traceback (most recent call last):
    ...
    ValueError: data: /dev/null is not a regular file (a character device)
    """
    import stat

    path = os.fspath(path)
    flags = os.O_RDONLY | os.O_NONBLOCK | (0 if follow else os.O_NOFOLLOW)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        if not follow and os.path.islink(path):
            raise ValueError(f"{name}: {path} is a symbolic link, which is not followed") from None
        raise ValueError(f"{name}: cannot open {path} ({exc.strerror})") from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        raise ValueError(f"{name}: {path} is not a regular file ({_kind(info.st_mode)})")
    if limit is not None and info.st_size > limit:
        os.close(fd)
        raise ValueError(f"{name}: {path} is over {limit} bytes ({info.st_size})")
    os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")


def _kind(mode: int) -> str:
    """What a file that is not regular is, in words."""
    import stat

    kinds = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
             (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))
    return next((word for test, word in kinds if test(mode)), "not a file")
