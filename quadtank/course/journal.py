"""The journal of a grading: each finished row, as soon as it is done, so that a killed grading resumes."""

from __future__ import annotations

import hashlib
import json
import os
import stat
import threading
from pathlib import Path

__all__ = ["Journal", "JOURNAL_MAX"]

#: Largest journal read back [bytes]; a larger one is not trusted, and the grading starts over.
JOURNAL_MAX = 256_000_000


class Journal:
    """Finished rows of one grading request, one JSON line each, beside the grade sheet (``SHEET.journal``).

    A row is reused only for the same request (assignment, roster, secret,
    limits, scale, package source) and the same submission: its path and the
    digest of its bytes. The journal is written as rows finish, read back by
    the next grading of the same sheet, and removed once the sheet is written.

    Parameters
    ----------
    sheet : pathlib.Path
        The grade sheet.
    request : str
        A digest of everything besides the submission that a row depends on.

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> j = Journal(folder / "grades.csv", "request-1")
    >>> j.put(j.key(Path("s001/edmd.ipynb"), b"{}"), {"score": 6.0})
    >>> Journal(folder / "grades.csv", "request-1").get(j.key(Path("s001/edmd.ipynb"), b"{}"))
    {'score': 6.0}
    >>> Journal(folder / "grades.csv", "request-2").get(j.key(Path("s001/edmd.ipynb"), b"{}")) is None
    True
    """

    def __init__(self, sheet: Path, request: str):
        self.path = Path(sheet).with_name(Path(sheet).name + ".journal")
        self.request = request
        self._lock = threading.Lock()
        self._closed = False
        self._rows = self._load()

    def _load(self) -> dict:
        """The rows of this request in a journal left by an earlier run (a torn last line is not one)."""
        try:
            fd = os.open(self.path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
        except OSError:
            return {}
        with os.fdopen(fd, "rb") as fh:
            info = os.fstat(fh.fileno())
            if not stat.S_ISREG(info.st_mode) or info.st_size > JOURNAL_MAX:
                return {}
            lines = fh.read().decode(errors="replace").splitlines()
        rows = {}
        for line in lines:
            try:
                entry = json.loads(line)
            except ValueError:
                continue
            if isinstance(entry, dict) and entry.get("request") == self.request and isinstance(entry.get("row"), dict):
                rows[entry.get("key")] = entry["row"]
        return rows

    @property
    def resumed(self) -> int:
        """How many rows an earlier run of the same request left."""
        return len(self._rows)

    def key(self, path: Path, content: bytes) -> str:
        """The key of one submission: this request, its path and its bytes (or why they were not read).

        Parameters
        ----------
        path : pathlib.Path
            The submission.
        content : bytes
            Its bytes, or why they were not read.

        Returns
        -------
        str
            64 hexadecimal digits.
        """
        return hashlib.sha256(json.dumps([self.request, str(path), hashlib.sha256(content).hexdigest()]).encode()
                              ).hexdigest()

    def get(self, key: str) -> dict | None:
        """The row an earlier run finished for this key, or None.

        Parameters
        ----------
        key : str
            :meth:`key`.

        Returns
        -------
        dict or None
            The row.
        """
        return self._rows.get(key)

    def put(self, key: str, row: dict) -> None:
        """Append a finished row, on disk before this returns; nothing once the journal is closed.

        Parameters
        ----------
        key : str
            :meth:`key`.
        row : dict
            The row, as plain data.
        """
        line = json.dumps({"request": self.request, "key": key, "row": row}) + "\n"
        with self._lock:
            if self._closed:
                return
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o600)
            with os.fdopen(fd, "a") as fh:
                fh.write(line)
                fh.flush()
                os.fsync(fh.fileno())

    def close(self) -> None:
        """Take no more rows (an interrupted run's rows from now on are not finished ones)."""
        with self._lock:
            self._closed = True

    def remove(self) -> None:
        """The grading is over: its journal goes."""
        self.close()
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass
