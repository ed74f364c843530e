"""``quadtank data``: generate the identification record of Section V-B and write it as CSV."""

from __future__ import annotations

import argparse
import json

from quadtank.core.files import writable_path
from quadtank.data import dataset

__all__ = ["add_parser", "run"]


def add_parser(sub, shared: dict) -> argparse.ArgumentParser:
    """Add ``data`` to the command line.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The command line's subcommands.
    shared : dict of argparse.ArgumentParser
        The shared options, as parents (:func:`quadtank.cli.options.shared_options`).

    Returns
    -------
    argparse.ArgumentParser
        The command's parser.
    """
    p = sub.add_parser("data", parents=[shared["seed"]],
                       help="write the identification dataset (Section V-B) as CSV")
    p.add_argument("--out", required=True, help="CSV file to write")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run ``quadtank data`` with its parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments.

    Returns
    -------
    int
        The exit status.
    """
    writable_path(args.out, "--out")
    config = dataset.ExcitationConfig(seed=args.seed)
    data = dataset.generate(config)
    data.to_csv(args.out)
    print(json.dumps({"out": args.out, "samples": int(data.t.size), "seed": config.seed,
                      "duration_s": config.duration, "dt_s": config.dt}))
    return 0
