"""Command line: ``python -m quadtank <command>``."""

from __future__ import annotations

import argparse
import os
import signal
import sys

from quadtank import __version__
from quadtank.cli import (
    assignments_command,
    batch_command,
    cache_command,
    control_command,
    data_command,
    identify_command,
    rig_command,
    tune_command,
)
from quadtank.cli.options import check_environment, shared_options
from quadtank.core.interrupts import terminate_on_sigterm, terminated

__all__ = ["COMMANDS", "build_parser", "main"]


#: The commands, in the order ``--help`` lists them: each module adds its parser and runs it.
COMMANDS = (data_command, identify_command, tune_command, control_command, batch_command, cache_command,
            rig_command, assignments_command)


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser: one subcommand per module of :data:`COMMANDS`, sharing their common options.

    Returns
    -------
    argparse.ArgumentParser
        The parser of ``python -m quadtank``.
    """
    parser = argparse.ArgumentParser(prog="quadtank", description="Identification and NMPC of the quadruple-tank "
                                     "process: the command line of the quadtank book (also python -m quadtank).",
                                     epilog="Every command checks its arguments before it starts; a rejected one "
                                     "ends with exit status 2 and a one-line message.")
    parser.add_argument("--version", action="version", version=f"quadtank {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    shared = shared_options()
    for command in COMMANDS:
        command.add_parser(sub, shared)
    return parser


def main(argv=None) -> int:
    """Entry point of ``python -m quadtank``.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (``sys.argv[1:]`` by default).

    Returns
    -------
    int
        Exit status: 0, 2 for a rejected argument, 1 when the system refuses a
        write (a full disk, a read-only place), 130 after Ctrl-C (SIGINT).
    """
    args = build_parser().parse_args(argv)
    previous = terminate_on_sigterm()  # SIGTERM unwinds: temporary files are removed, workers stop
    try:
        check_environment()
        return args.func(args)
    except (ValueError, ImportError) as exc:
        if terminated():
            raise SystemExit(143) from None
        print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except OSError as exc:  # the system refused: a full disk, a read-only place, a name too long (nothing half-written)
        if terminated():
            raise SystemExit(143) from None
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"error: {where}{exc.strerror or str(exc).splitlines()[0]}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # Ctrl-C: everything has unwound (temporary files removed, workers stopped)
        print("interrupted", file=sys.stderr)
        return 130
    except Exception:
        if terminated():  # a library that turned the SIGTERM into an error of its own: still just a SIGTERM
            raise SystemExit(143) from None
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
        if terminated() and _stranded_heartbeats():
            # everything has unwound (temporary files removed, workers stopped), but the signal cut an Optuna
            # trial off while its heartbeat thread was starting: that thread would keep the process alive
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(143)


def _stranded_heartbeats() -> list:
    """Optuna heartbeat threads still running once the command has unwound (never joined: a SIGTERM cut in)."""
    import threading

    return [t for t in threading.enumerate() if t.is_alive() and not t.daemon and "_record_heartbeat" in t.name]
