"""What every ``biped-walk`` command shares: the parser class with one-line errors, the flags
generated from the parameter table, ranged number types, and each command's examples.

Every command is a module ``biped_sim.app.cli.<command>`` with ``NAME``, ``add_parser(sub)``
(registers the subparser, its flags and epilog) and ``main(args) -> int`` (runs it, returns the
exit code); :mod:`biped_sim.app.cli.main` builds the parser from the list of those modules.
As building the parser imports every command module, a command module imports the maths
(scipy, numba: about a second), rclpy and matplotlib inside its ``main``, not at its top.
"""
from __future__ import annotations

import argparse
import re
import sys
from typing import Any, Optional

from biped_sim.app.cliutil import number
from biped_sim.model.params import (NOISE_FIELDS, SENSOR_NOISE_FIELDS, WalkerParams, range_text,
                                    spec, specs)

EXAMPLES = {
    "theory": """examples:
  biped-walk theory                      # the paper's section 4 numbers beside ours
  biped-walk theory --a 120 --json       # period-2 points x03, x04 at a = 120
  biped-walk theory --beta 0.3 --c -4""",
    "simulate": """examples:
  biped-walk simulate --plant nonlinear --law exact --steps 1000
  biped-walk simulate --plant linear --law paper --steps 50 --json
  biped-walk simulate --a 120 --law exact --steps 200   # period 2 (Fig 9), then it falls at step 161
  biped-walk simulate --plant nonlinear --guard foot-contact --slope 0.009 --law passive --a 0 --c 0 --x0 -0.2 --steps 1000   # Garcia's passive walker
  biped-walk simulate --plant nonlinear --guard foot-contact --law passive --a 0 --c=-0.42 --beta 0.3987 --x0 -0.2079 --steps 1000 --json   # Kuo's push-off walker""",
    "floquet": """examples:
  biped-walk floquet --plant linear --law paper     # the unstable direction (12) ignores
  biped-walk floquet --plant nonlinear --law exact --json
  biped-walk floquet --plant nonlinear --guard foot-contact --slope 0.009 --law passive --a 0 --c 0 --x0 -0.2   # Garcia 1998's gait""",
    "run": """examples:
  biped-walk run --steps 50 --law exact --bag /tmp/walk.mcap   # the paper's period-1 gait, recorded
  biped-walk run --steps 50 --bag /tmp/paper.mcap    # the paper's own law: falls at step 13 (README)
  biped-walk run --params-file msg_configs/paper_period1.yaml --bag /tmp/p1.mcap
  biped-walk run --plant nonlinear --law exact --steps 200 --processes --bag /tmp/nl.mcap
  biped-walk run --a 120 --law exact --steps 300 --real-time 1   # watch it at wall-clock speed""",
    "table": """examples:
  biped-walk table                       # plant x law: steps walked from x0 = -0.21, multipliers
  biped-walk table --markdown --steps 1000""",
    "analyze": """examples:
  biped-walk analyze bags/period1_a117.mcap          # x_k, tau_k, u_k, p_k, period, fixed point vs (14)
  biped-walk analyze bags/period1_a117.mcap --json   # the same as JSON
  biped-walk analyze bags/period1_a117.mcap --plots figs/   # x_k series, return map, cobweb (PNG)""",
    "info": """examples:
  biped-walk info bags/period1_a117.mcap          # duration, start/end, per-topic type, count and QoS
  biped-walk info bags/period1_a117.mcap --json   # the same as JSON
  biped-walk info killed.mcap                     # a bag without summary: read up to its last chunk""",
    "report": """examples:
  biped-walk report bags/period1_a117.mcap -o /tmp/walk.html   # open it in a browser (offline)
  biped-walk report bags/a120_falls.mcap -o /tmp/fall.html     # the player shows the fall""",
    "mfpt": """examples:
  biped-walk mfpt --law exact --noise-impulse 0.03 --walks 4000 --seed 1   # the paper's gait: about 100 steps
  biped-walk mfpt --plant linear --law exact --noise-impulse 0.05 --walks 4000 --seed 1 --json
  biped-walk mfpt --plant nonlinear --noise-push 0.0001 --walks 100 --max-steps 2000   # hybrid walker: a 0.05 % push falls in ~200 steps
  biped-walk mfpt --noise-sensor 0.0001 --walks 400 --seed 1    # 1e-4 on all four sensed components: about 6 steps""",
    "sweep": """examples:
  biped-walk sweep --a 110:119:4 --sigma 0.03,0.05 --walks 1000 --out /tmp/sweep.jsonl   # 8 points, 2 workers
  biped-walk sweep --a 117 --sigma 0.02:0.06:5 --out /tmp/sigma.jsonl --workers 1 --json
  biped-walk sweep --kind bifurcation --a 100:125:6 --c=-5.5,-5 --out /tmp/bif.jsonl --workers 1   # attractors of (13)""",
    "classics": """examples:
  biped-walk classics            # Garcia 1998's gaits and slopes, Kuo 2002's push-off energetics
  biped-walk classics --json""",
    "basins": """examples:
  biped-walk basins                                      # exact law: (13)'s interval, both grids (~5 s)
  biped-walk basins --law paper --plane offsets --json   # the paper's (11)-(12): every start falls""",
    "bifurcation": """examples:
  biped-walk bifurcation --param a --min 0.5 --max 300 --n 600 --out fig8.png   # the paper's Fig 8
  biped-walk bifurcation --param a --min 110 --max 200 --n 400 --plant nonlinear --law exact --json
  biped-walk bifurcation --param c --min -12 --max -1 --n 300 --a 117 --no-hybrid""",
}


FIGURES_EXAMPLES = """examples:
  biped-walk figures --out docs                     # Figs 6-12, cobweb, stick figures (300 steps)
  biped-walk figures --out /tmp/f --steps 40 --only fig6,fig7
  biped-walk figures --out docs --keep-bags /tmp/bags --domain-id 42"""


#: what argparse takes for a negative number rather than a flag: its own pattern (``-5``,
#: ``-.5``) misses exponents, so ``--c -1e-300`` was "expected one argument" (issue 10)
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$",
                             re.IGNORECASE)


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 2; ``-1e-300`` is a value, not a flag."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # a private hook of argparse (3.8-3.13), the only way to widen its number pattern
        self._negative_number_matcher = NEGATIVE_NUMBER

    def error(self, message: str) -> None:  # pragma: no cover - exercised via subprocess tests
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def usage_error(error: object, prog: str = "biped-walk") -> int:
    """Write ``prog: error: <error>`` (one line) on stderr; return the exit code 2."""
    sys.stderr.write(f"{prog}: error: {error}\n")
    return 2


def add_command(sub: Any, name: str, help_: str, json_help: Optional[str] = None,
                noise: bool = False) -> argparse.ArgumentParser:
    """The subparser ``name`` with ``help_`` as help and description, the command's
    :data:`EXAMPLES` as epilog, the walker parameter flags (:func:`add_param_flags`; the noise
    fields only for a command that walks with ``noise``) and, with ``json_help``, a ``--json``
    switch after them."""
    parser = sub.add_parser(name, help=help_, description=help_, epilog=EXAMPLES[name],
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    add_param_flags(parser, noise=noise)
    if json_help is not None:
        parser.add_argument("--json", action="store_true", help=json_help)
    return parser


def add_param_flags(parser: argparse.ArgumentParser, table: type = WalkerParams,
                    title: str = "walker parameters (defaults: the paper's section 4)",
                    noise: bool = False) -> None:
    """One flag per field of a parameter table (default WalkerParams), with unit and range;
    WalkerParams' noise fields only with ``noise`` (in a group of their own)."""
    g = parser.add_argument_group(title)
    if noise and table is WalkerParams:
        n = parser.add_argument_group("noise (biped_sim/model/noise.py; 0 is off; seeded, "
                                      "counter-based draws)")
    for s in specs(table):
        if table is WalkerParams and s["name"] in NOISE_FIELDS:
            if not noise:
                continue
            _add_flag(n, s)
            continue
        _add_flag(g, s)
    if noise and table is WalkerParams:
        n.add_argument("--noise-sensor", dest="noise_sensor", default=None, metavar="S[,S,S,S]",
                       help="the four --noise-sensor-* at once: one std. dev. for all four "
                            f"components or theta, theta_dot, gamma, gamma_dot (rad, rad/t_n); "
                            f"{range_text('noise_sensor_theta')} each; default 0")


def _add_flag(g, s: dict) -> None:
    """The flag of one table field (``--name`` and its short ``flag``), unit, range, default."""
    names = ["--" + s["name"].replace("_", "-")]
    if s["flag"]:
        names.insert(0, "--" + s["flag"])
    unit = f" [{s['unit']}]" if s["unit"] else ""
    help_ = f"{s['description']}{unit}; {range_text(s['name'])}; default {s['default']}"
    kw: dict[str, Any] = dict(dest=s["name"], default=None, help=help_.replace("%", "%%"))
    if s["choices"]:
        kw["choices"] = s["choices"]
    else:
        kw["metavar"] = (s["flag"] or s["name"]).upper().replace("-", "_")
    g.add_argument(*names, **kw)


def table_args(args: argparse.Namespace, table: type = WalkerParams) -> dict[str, Any]:
    """The flags of ``table`` the user gave (unset ones are left out); ``--noise-sensor``
    gives the four sensor fields (a ValueError with one of them as well)."""
    out = {s["name"]: getattr(args, s["name"]) for s in specs(table)
           if getattr(args, s["name"], None) is not None}
    both = getattr(args, "noise_sensor", None)
    if table is WalkerParams and both is not None:
        from biped_sim.model.noise import parse_sensor
        given = [n for n in SENSOR_NOISE_FIELDS if n in out]
        if given:
            raise ValueError(f"--noise-sensor and --{given[0].replace('_', '-')} are not "
                             "accepted together: give the four at once or one by one")
        out.update(zip(SENSOR_NOISE_FIELDS, parse_sensor(both)))
    return out


def params_from_args(args: argparse.Namespace) -> WalkerParams:
    """The walker parameters of the flags given (the paper's values for the others); a
    ValueError naming the field, its value and the accepted range for a bad one."""
    return WalkerParams.from_mapping(table_args(args))


steps_type = number(int, 0, 10_000_000)           # steps, transients, kept iterates
# the integrator step, normalised time: the range of the table's integrator_step
step_size_type = number(float, spec("integrator_step")["low"], spec("integrator_step")["high"])
domain_id_type = number(int, 0, 232)              # valid ROS 2 domain ids
