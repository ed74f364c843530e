"""CasADi plumbing kept out of the optimal-control code: qpOASES's banner and JIT builds.

- :func:`silenced_stdout` swallows the licence banner qpOASES prints when a
  solver is made and first run;
- :func:`scratch_directory` works in a temporary folder while CasADi JIT
  writes its C sources (it writes them to the working directory);
- :func:`jit_options` are CasADi's options for a JIT build through the
  system compiler.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import sys
import tempfile

__all__ = ["silenced_stdout", "scratch_directory", "jit_options"]


@contextlib.contextmanager
def silenced_stdout():
    """Swallow what C code prints to standard output inside the block.

    CasADi routes qpOASES's banner through Python's ``sys.stdout`` (so it
    would land in a notebook cell), or through file descriptor 1 when that
    redirection is off; both are silenced.

    Yields
    ------
    None
        Nothing; the block runs with standard output discarded.
    """
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            sys.__stdout__.flush()
            saved = os.dup(1)
        except (OSError, ValueError, AttributeError):  # no usable descriptor 1
            yield
            return
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        try:
            yield
        finally:
            ctypes.CDLL(None).fflush(None)  # C stdio buffers go to /dev/null, not into later output
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)


@contextlib.contextmanager
def scratch_directory(active: bool):
    """Work in a temporary folder inside the block when ``active``; the folder is removed after.

    Parameters
    ----------
    active : bool
        Without it the block runs where it is.

    Yields
    ------
    None
        Nothing; the block runs in the scratch folder.
    """
    if not active:
        yield
        return
    with tempfile.TemporaryDirectory() as tmp, contextlib.chdir(tmp):
        yield


def jit_options(name: str) -> dict:
    """CasADi options for a JIT build through the system compiler (``-O2``).

    Parameters
    ----------
    name : str
        Stem of the generated file names (non-alphanumerics dropped).

    Returns
    -------
    dict
        Options for :class:`casadi.Function`.
    """
    return {"jit": True, "compiler": "shell", "jit_name": f"quadtank_jit_{''.join(ch for ch in name if ch.isalnum())}",
            "jit_temp_suffix": True, "jit_cleanup": False, "jit_options": {"flags": ["-O2"], "verbose": False}}
