"""``quadtank cache``: say what the cache folder holds (``info``), or remove it (``clear``)."""

from __future__ import annotations

import argparse
import json

__all__ = ["add_parser", "run"]


def add_parser(sub, shared: dict) -> argparse.ArgumentParser:
    """Add ``cache`` to the command line.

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
    p = sub.add_parser("cache", parents=[shared["json"]],
                       help="what the cache folder holds (info), or remove it (clear)")
    p.add_argument("action", choices=("info", "clear"))
    kinds = ("pinn", "estimates", "batch", "compiled", "studies")
    p.add_argument("--kind", nargs="+", default=None, choices=kinds, metavar="KIND",
                   help=f"with clear: only these kinds, of {', '.join(kinds)} (default: all)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run ``quadtank cache`` with its parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments.

    Returns
    -------
    int
        The exit status.
    """
    from quadtank.core import cache

    if args.action == "clear":
        removed = cache.clear(args.kind)
        if args.json:
            print(json.dumps({"folder": str(cache.cache_dir()), "removed": removed}))
        else:
            for kind, n in removed.items():
                print(f"removed {kind}: {n['files']} files, {n['bytes'] / 1e6:.1f} MB")
        return 0
    if args.kind:
        raise ValueError("--kind: only with clear")
    info = cache.summary()
    if args.json:
        print(json.dumps(info))
    else:
        print(f"cache folder {info['folder']} (QUADTANK_CACHE); entries are keyed by their data, settings and code")
        for kind, n in info["kinds"].items():
            print(f"  {kind:9s} {n['files']:6d} files {n['bytes'] / 1e6:10.1f} MB")
    return 0
