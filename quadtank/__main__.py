"""Command line: ``python -m quadtank <command>``.

Commands
--------
data
    Generate the identification record of Section V-B and write it as CSV.
"""

from __future__ import annotations

import argparse
import json
import sys

from . import dataset


def _data(args) -> int:
    config = dataset.ExcitationConfig(seed=args.seed)
    data = dataset.generate(config)
    data.to_csv(args.out)
    print(json.dumps({"out": args.out, "samples": int(data.t.size), "seed": config.seed,
                      "duration_s": config.duration, "dt_s": config.dt}))
    return 0


def main(argv=None) -> int:
    """Entry point of ``python -m quadtank``."""
    parser = argparse.ArgumentParser(prog="python -m quadtank", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("data", help="write the identification dataset (Section V-B) as CSV")
    p.add_argument("--out", required=True, help="CSV file to write")
    p.add_argument("--seed", type=int, default=dataset.ExcitationConfig.seed, help="MT19937 seed (default 100)")
    p.set_defaults(func=_data)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
