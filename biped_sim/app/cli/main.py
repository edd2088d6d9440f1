"""``biped-walk``: the command-line composition root.

Every command is a module of this package (``NAME``, ``add_parser(sub)``, ``main(args)``;
:mod:`biped_sim.app.cli.common`); this module builds the parser from the list of them, sets up
the ROS environment and dispatches. Every parameter flag is generated from the one parameter
table (:mod:`biped_sim.model.params`). A bad input gets one line naming the value and what is
accepted, and exit code 2.
"""
from __future__ import annotations

import argparse
import sys
from typing import Optional, Sequence

from biped_sim.app.cli import (analyze, bifurcation, figures, floquet, info, replay, run,
                               simulate, table, theory)
from biped_sim.app.cli.common import EXAMPLES, Parser
from biped_sim.ros.environment import setup_environment

#: the commands, in the order of ``biped-walk --help``
COMMANDS = (theory, simulate, floquet, run, table, info, analyze, bifurcation, replay, figures)


def build_parser() -> argparse.ArgumentParser:
    """The ``biped-walk`` parser: one subparser per module of :data:`COMMANDS`."""
    parser = Parser(prog="biped-walk", formatter_class=argparse.RawDescriptionHelpFormatter,
                    description="Semi-passive biped under a hip torque and a heel impulse "
                                "(Zhou, Jiang & Jiang, Control and Decision 2023).",
                    epilog="\n\n".join(EXAMPLES.values()))
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``) and run the command; its exit code."""
    setup_environment()
    args = build_parser().parse_args(argv)
    return {command.NAME: command for command in COMMANDS}[args.command].main(args)


def entry() -> None:
    """Console-script entry point."""
    try:
        code = main()
    except KeyboardInterrupt:
        sys.stderr.write("biped-walk: interrupted\n")
        code = 130
    raise SystemExit(code)


if __name__ == "__main__":
    entry()
