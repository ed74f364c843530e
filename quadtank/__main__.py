"""``python -m quadtank``: the command line of :mod:`quadtank.cli`."""

import sys

from quadtank.cli import main

if __name__ == "__main__":  # pragma: no cover - the console script and python -m both land in main()
    sys.exit(main())
