"""Command line: ``python -m quadtank <command>``.

Commands of quadtank.cli
------------------------
data
    Generate the identification record of Section V-B and write it as CSV.
identify
    Fit the four surrogates and the oracle and print Table III (Section V-E).
tune
    Run (or resume) an Optuna study of the Koopman or PINN settings.
control
    Run one closed-loop scenario with one controller (Sections V-F, V-G).
batch
    Run (or resume) a multi-seed batch and print Table V (Section V-I).
cache
    Say what the cache folder holds (``info``), or remove it (``clear``).
rig
    Serve a simulated quadruple-tank rig over OPC UA (``rig serve``); ``control
    --rig`` runs a controller on it, or on a real rig.
assignments
    List the graded assignments, release student notebooks (per-student
    variants with a roster), grade a class's submissions into a CSV, or
    write Gradescope's autograder bundle of one.

Modules of quadtank.cli
-----------------------
- :mod:`quadtank.cli.main`: the parser, built from one module per command, and the entry point.
- :mod:`quadtank.cli.options`: the options the commands share (parent parsers) and the checks of
  the plant, the loop and the NMPC they share.
- ``quadtank.cli.<command>_command`` (``data``, ``identify``, ``tune``, ``control``, ``batch``,
  ``cache``, ``rig``, ``assignments``): each adds its parser (``add_parser``) and runs it (``run``).
"""

from quadtank.cli.main import main

__all__ = ["main"]
