"""``quadtank rig serve``: a simulated quadruple-tank rig over OPC UA, to practise on before the real one."""

from __future__ import annotations

import argparse

from quadtank.cli.options import add_login_options, password_of, plant_params

__all__ = ["add_parser", "run"]


def add_parser(sub, shared: dict) -> argparse.ArgumentParser:
    """Add ``rig`` (``rig serve``) to the command line.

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
    p = sub.add_parser("rig", help="a simulated rig over OPC UA (rig serve)")
    rig_sub = p.add_subparsers(dest="rig_command", required=True, metavar="ACTION")
    s = rig_sub.add_parser("serve", help="serve a simulated quadruple tank over OPC UA until SIGINT or SIGTERM",
                           description="The book's plant in real time behind an OPC UA server: levels h1..h4 [cm] "
                                       "with sensor noise, pumps v1, v2 [V] writable in [0, 6], the rig's clock, "
                                       "and a watchdog that stops the pumps when the controller goes quiet.")
    s.add_argument("--plant", choices=("minimum", "nonminimum"), default="minimum",
                   help="the setting: Table I's minimum-phase plant from P- (default) or the non-minimum-phase one")
    s.add_argument("--plant-params", default=None, metavar="JSON",
                   help="overrides of QuadTankParams fields, e.g. '{\"a1\": 0.0781}'")
    s.add_argument("--seed", type=int, default=0, help="seed of the rig's noise (default 0)")
    s.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second (default 1)")
    s.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; another needs --user and --password-file)")
    s.add_argument("--port", type=int, default=4840, help="TCP port (default 4840)")
    s.add_argument("--watchdog", type=float, default=2.0, metavar="S",
                   help="wall seconds without a pump write before the pumps stop (default 2)")
    add_login_options(s)
    s.add_argument("--latency", type=float, default=0.0, metavar="MS",
                   help="delay every answer by this many milliseconds, to practise on a slow network")
    s.add_argument("--fault", action="append", default=[], metavar="TANK:KIND:START:END",
                   help="a sensor fault to practise on: e.g. h3:nan:20:22 reads NaN from rig time 20 s to 22 s; "
                        "KIND bad gives a Bad status instead (repeatable)")
    s.set_defaults(func=run, fast=False)
    return p


def run(args) -> int:
    """Run ``quadtank rig serve`` with its parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments.

    Returns
    -------
    int
        The exit status: 130 after SIGINT, 143 after SIGTERM, with the
        server closed and its pumps at 0 V.
    """
    from quadtank.rig import server

    user, password = password_of(args)
    faults = tuple(server.parse_fault(f) for f in args.fault)
    settings = server.RigSettings(params=plant_params(args), seed=args.seed, speed=args.speed, host=args.host,
                                  port=args.port, watchdog=args.watchdog, user=user, password=password,
                                  latency=args.latency, faults=faults)
    return server.run(settings)
