"""The ``mintime`` command line: one entry point, one subcommand per job.

Each subcommand lives with the package that owns it (``planner/cli.py`` for
``plan``, ...; ``sim``'s through ``tools/live_sim.py``, which adds its ``--live``) and is
imported only when it runs (``mintime --help`` imports none), so ``mintime plan`` never
loads pymavlink and ``mintime sim`` never loads the planner.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand -> (module, one-line help). The module provides ``add_arguments(parser)``
#: and ``run(args) -> int``.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("planner.cli", "plan a minimum-time trajectory for a mission file"),
    "sim": ("tools.live_sim", "run the simulated vehicle as a MAVLink server on UDP "
                              "loopback (--live: served to Foxglove)"),
    "fly": ("bridge.cli", "fly a mission or stored trajectory on a MAVLink vehicle"),
    "demo": ("tools.demo", "plan the paper's 2D mission and fly it in the simulator"),
    "analyze": ("tools.analysis.cli", "analyse flight logs: tracking, estimation, limits, "
                                      "link; plots, CSV, HTML report"),
    "campaign": ("tools.campaign.cli", "run a Monte-Carlo campaign of lockstep flights on "
                                       "Dask"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s module is imported (every one for None)."""
    parser = argparse.ArgumentParser(
        prog="mintime",
        description="Minimum-time quadrotor trajectories, planned and flown over MAVLink.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        sp = sub.add_parser(name, help=help_text)
        if command is None or name == command:
            module = importlib.import_module(module_name)
            sp.description = module.__doc__
            module.add_arguments(sp)
            sp.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # The first word that is not an option names the subcommand: only its module loads.
    command = next((a for a in argv if not a.startswith("-")), "")
    parser = build_parser(command if command in SUBCOMMANDS else "")
    args = parser.parse_args(argv)
    try:
        return int(args._module.run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
