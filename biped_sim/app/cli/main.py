"""``biped-walk``: the command-line composition root.

Every command is a module of this package (``NAME``, ``add_parser(sub)``, ``main(args)``;
:mod:`biped_sim.app.cli.common`); this module builds the parser from the list of them, sets up
the ROS environment and dispatches. Every parameter flag is generated from the one parameter
table (:mod:`biped_sim.model.params`). A bad input gets one line naming the value and what is
accepted, and exit code 2.
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Optional, Sequence

import importlib

from biped_sim.app.cli.common import EXAMPLES, Parser
from biped_sim.ros.environment import setup_environment

#: the commands (modules of this package), in the order of ``biped-walk --help``
COMMAND_NAMES = ("theory", "simulate", "floquet", "run", "table", "info", "analyze", "report",
                 "bifurcation", "replay", "figures", "classics", "mfpt", "sweep", "basins")


def command_modules(names: Sequence[str] = COMMAND_NAMES) -> tuple:
    return tuple(importlib.import_module(f"biped_sim.app.cli.{n}") for n in names)


def __getattr__(name: str):
    """``COMMANDS``: every command module, imported on first use (PEP 562)."""
    if name == "COMMANDS":
        return command_modules()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def build_parser(only: Optional[str] = None) -> argparse.ArgumentParser:
    """The ``biped-walk`` parser: one subparser per command, or only the command ``only``
    (``main`` for ``biped-walk NAME ...``: the other commands' modules, numba among their
    imports, are not loaded; ``biped-walk run --processes`` starts its nodes 0.3 s sooner)."""
    modules = command_modules(COMMAND_NAMES if only is None else (only,))
    parser = Parser(prog="biped-walk", formatter_class=argparse.RawDescriptionHelpFormatter,
                    description="Semi-passive biped under a hip torque and a heel impulse "
                                "(Zhou, Jiang & Jiang, Control and Decision 2023).",
                    epilog="\n\n".join(EXAMPLES.values()))
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in modules:
        command.add_parser(sub)
    return parser


#: what a computation raises when in-range inputs meet a degenerate corner of the model
#: (e.g. ``theory --beta 1e-9``: a division by ~0; ``--leg-length 1e-200``: an overflow)
NUMERIC_FAILURES = (ZeroDivisionError, OverflowError, FloatingPointError)


def main(argv: Optional[Sequence[str]] = None, console: bool = False) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``) and run the command; its exit code. Inputs
    whose numbers degenerate (a step that cannot be walked, a division by zero, an overflow)
    get one line and exit 2, never a traceback. ``console`` (the console script, :func:`entry`):
    the process is the command's own, so a hung ROS 2 call may end it (``run``'s loop guard);
    called as a library (False) nothing ends the caller's process."""
    setup_environment()
    words = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(words[0] if words and words[0] in COMMAND_NAMES else None).parse_args(argv)
    args.console = console
    try:
        return command_modules((args.command,))[0].main(args)
    except Exception as exc:
        support = sys.modules.get("biped_sim.ros.node_support")
        if support is not None and isinstance(exc, support.SetupError):
            sys.stderr.write(f"biped-walk {args.command}: error: {exc}\n")
            return 1
        # StepInfeasible only if its module is loaded (a command that raised it had loaded it):
        # any other exception must not pay numba's import on its way out
        hybrid = sys.modules.get("biped_sim.model.hybrid")
        if not isinstance(exc, NUMERIC_FAILURES + ((hybrid.StepInfeasible,) if hybrid else ())):
            raise
        what = str(exc) or type(exc).__name__
        sys.stderr.write(f"biped-walk {args.command}: error: these inputs give no result "
                         f"({type(exc).__name__}: {what}); they are at a corner of the "
                         "parameter ranges where the model degenerates: move away from it "
                         f"(`biped-walk {args.command} --help` lists the ranges)\n")
        return 2


#: the exit code of a Unix tool whose reader closed the pipe (killed by SIGPIPE: 128 + 13)
BROKEN_PIPE_EXIT = 141


def entry() -> None:
    """Console-script entry point. A closed stdout (``biped-walk theory | head -1``) ends the
    command quietly with 141, as a Unix tool killed by SIGPIPE: no traceback."""
    try:
        try:
            code = main(console=True)
        except SystemExit as exc:            # argparse: --help, a usage error
            code = exc.code
        sys.stdout.flush()
    except KeyboardInterrupt:
        sys.stderr.write("biped-walk: interrupted\n")
        code = 130
    except BrokenPipeError:
        code = _quiet_broken_pipe()
    raise SystemExit(code)


def _quiet_broken_pipe() -> int:
    """stdout to /dev/null, so the interpreter's own flush at exit cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return BROKEN_PIPE_EXIT


if __name__ == "__main__":
    entry()
