"""``biped-walk``: the command-line composition root (theory, simulate, floquet, table).

Every parameter flag is generated from the one parameter table (:mod:`biped_sim.params`).
A bad input gets one line naming the value and what is accepted, and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any, Optional, Sequence

from . import params as P

EXAMPLES = {
    "theory": """examples:
  biped-walk theory                      # the paper's section 4 numbers beside ours
  biped-walk theory --a 120 --json       # period-2 points x03, x04 at a = 120
  biped-walk theory --beta 0.3 --c -4""",
    "simulate": """examples:
  biped-walk simulate --plant nonlinear --law exact --steps 1000
  biped-walk simulate --plant linear --law paper --steps 50 --json
  biped-walk simulate --a 120 --x0 -0.2 --steps 200""",
    "floquet": """examples:
  biped-walk floquet --plant linear --law paper     # the unstable direction (12) ignores
  biped-walk floquet --plant nonlinear --law exact --json""",
    "table": """examples:
  biped-walk table                       # plant x law: steps walked from x0 = -0.21, multipliers
  biped-walk table --markdown --steps 1000""",
    "info": """examples:
  biped-walk info bags/run.mcap          # duration, start/end, per-topic type, count and QoS
  biped-walk info bags/run.mcap --json   # the same as JSON
  biped-walk info killed.mcap            # a bag without summary: read up to its last chunk""",
}


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 2."""

    def error(self, message: str) -> None:  # pragma: no cover - exercised via subprocess tests
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def setup_environment() -> None:
    """Defaults the stack relies on: DDS on loopback, the wheels' share/ on the ament index."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)


def add_param_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per field of :class:`~biped_sim.params.WalkerParams`, with unit and range."""
    g = parser.add_argument_group("walker parameters (defaults: the paper's section 4)")
    for s in P.specs():
        names = ["--" + s["name"].replace("_", "-")]
        if s["flag"]:
            names.insert(0, "--" + s["flag"])
        unit = f" [{s['unit']}]" if s["unit"] else ""
        help_ = f"{s['description']}{unit}; {P.range_text(s['name'])}; default {s['default']}"
        kw: dict[str, Any] = dict(dest=s["name"], default=None, help=help_.replace("%", "%%"))
        if s["choices"]:
            kw["choices"] = s["choices"]
        else:
            kw["metavar"] = s["name"].upper() if not s["flag"] else s["flag"].upper()
        g.add_argument(*names, **kw)


def params_from_args(args: argparse.Namespace) -> P.WalkerParams:
    values = {s["name"]: getattr(args, s["name"]) for s in P.specs()
              if getattr(args, s["name"], None) is not None}
    return P.WalkerParams.from_mapping(values)


def _steps(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number (0 to 10000000)") from None
    if not 0 <= n <= 10_000_000:
        raise argparse.ArgumentTypeError(f"{n} is outside 0 to 10000000")
    return n


def _step_size(text: str) -> float:
    try:
        h = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number in (0, 0.5]") from None
    if not (math.isfinite(h) and 0.0 < h <= 0.5):
        raise argparse.ArgumentTypeError(f"{text!r} is outside (0, 0.5]")
    return h


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="biped-walk", formatter_class=argparse.RawDescriptionHelpFormatter,
                     description="Semi-passive biped under a hip torque and a heel impulse "
                                 "(Zhou, Jiang & Jiang, Control and Decision 2023).",
                     epilog="\n\n".join(EXAMPLES.values()))
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def add(name: str, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_, epilog=EXAMPLES[name],
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        add_param_flags(p)
        return p

    p = add("theory", "closed forms of sections 2-3 beside the paper's printed values")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p = add("simulate", "walk N steps of a plant under a torque law (reference walker)")
    p.add_argument("--steps", type=_steps, default=100, help="steps to walk (default 100)")
    p.add_argument("--step-size", type=_step_size, default=None,
                   help="integrator step, normalised time (default 0.05)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p = add("floquet", "fixed point and Floquet multipliers of the simulated return map")
    p.add_argument("--json", action="store_true", help="print JSON")
    p = add("table", "every plant x torque law: steps walked, final x_k or the fall, multipliers")
    p.add_argument("--steps", type=_steps, default=1000, help="steps per walk (default 1000)")
    p.add_argument("--markdown", action="store_true", help="a Markdown table (for the README)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p = sub.add_parser("info", help="what is in a bag (like ros2 bag info)",
                       description="what is in an MCAP bag: size, duration, start and end, "
                                   "per-topic type, count and QoS, the run's parameters",
                       epilog=EXAMPLES["info"], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", help="the .mcap file")
    p.add_argument("--json", action="store_true", help="print JSON")
    return parser


# -- subcommands -----------------------------------------------------------------------------

def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.8g}" if math.isfinite(v) else "-"
    return str(v)


def cmd_theory(params: P.WalkerParams, as_json: bool) -> int:
    from .paper import PAPER_VALUES
    from .theory import theory
    th = theory(params).to_json()
    printed = {p.quantity: p for p in PAPER_VALUES}
    at_paper = params == P.WalkerParams(plant=params.plant, torque_law=params.torque_law,
                                        x0=params.x0)
    if as_json:
        out = dict(th, parameters=params.as_dict())
        if at_paper:
            out["paper"] = {q: dict(printed=p.printed, ours=th[q], misprint=p.misprint)
                            for q, p in printed.items()}
        print(json.dumps(out, indent=2))
        return 0
    print(f"{'quantity':<24}{'ours':>16}{'paper':>12}{'rel. diff':>12}  note")
    for key, val in th.items():
        paper = printed.get(key) if at_paper else None
        if paper is not None and isinstance(val, float):
            rel = abs(val - paper.printed) / abs(paper.printed)
            note = "reproduced" if abs(val - paper.printed) <= paper.tolerance else (
                paper.misprint or "DIFFERS (no explanation on record)")
            print(f"{key:<24}{val:>16.8g}{paper.printed!r:>12}{rel:>12.2e}  {note}")
        else:
            print(f"{key:<24}{_fmt(val):>16}")
    return 0


def cmd_simulate(params: P.WalkerParams, steps: int, step_size: Optional[float],
                 as_json: bool) -> int:
    from biped_controller.laws import impulse, torque_law

    from . import integrator
    from .hybrid import walk
    r = walk(params, torque_law(params.torque_law), impulse, steps,
             step=step_size or integrator.DEFAULT_STEP)
    if as_json:
        print(json.dumps(dict(r.to_json(), parameters=params.as_dict())))
        return 0
    print(f"plant={params.plant} law={params.torque_law} x0={params.x0:g}: "
          f"walked {r.steps_walked} of {steps} steps")
    show = range(r.steps_walked) if r.steps_walked <= 20 else list(range(10)) + list(
        range(r.steps_walked - 10, r.steps_walked))
    print(f"{'k':>7}{'x_k':>16}{'tau_k':>12}{'u_k':>14}{'p_k':>14}{'theta0_k - beta/2':>20}")
    for k in show:
        print(f"{k:>7}{r.x[k]:>16.10f}{r.tau[k]:>12.6f}{r.u[k]:>14.8f}{r.p[k]:>14.8f}"
              f"{r.start[k, 0] - 0.5 * params.strike_angle:>20.3e}")
    if r.fell:
        print(f"FELL: {r.fall_reason}")
    else:
        print(f"final x_{r.steps_walked} = {r.x[-1]:.12f}")
    return 0


def _floquet(params: P.WalkerParams):
    from biped_controller.laws import impulse, torque_law

    from .floquet import find_fixed_point
    return find_fixed_point(params, torque_law(params.torque_law), impulse)


def cmd_floquet(params: P.WalkerParams, as_json: bool) -> int:
    res = _floquet(params).to_json()
    if as_json:
        print(json.dumps(dict(res, parameters=params.as_dict())))
        return 0
    print(f"plant={params.plant} law={params.torque_law}: {res['message']}")
    if res["fixed_point"] is not None:
        print("fixed point (theta0, theta_dot0, gamma0, gamma_dot0) = "
              + ", ".join(f"{v:.12g}" for v in res["fixed_point"]))
    if res["multipliers"] is not None:
        print("multipliers: " + ", ".join(
            (f"{m:.10g}" if not isinstance(m, list) else f"{m[0]:.8g}{m[1]:+.8g}i")
            for m in res["multipliers"]))
        print(f"spectral radius {res['spectral_radius']:.10g}: "
              f"{'stable' if res['stable'] else 'UNSTABLE'}")
    return 0


def plant_law_table(params: P.WalkerParams, steps: int) -> list[dict]:
    """One row per plant x torque law: the walk from params.x0 and the Floquet analysis."""
    from biped_controller.laws import impulse, torque_law

    from .hybrid import walk
    rows = []
    for plant in P.PLANTS:
        for law in P.TORQUE_LAWS:
            q = params.replace(plant=plant, torque_law=law)
            r = walk(q, torque_law(law), impulse, steps)
            fq = _floquet(q).to_json()
            rows.append(dict(plant=plant, law=law, steps_walked=r.steps_walked, steps=steps,
                             fell=r.fell, fall_reason=r.fall_reason, final_x=float(r.x[-1]),
                             floquet=fq))
    return rows


def cmd_table(params: P.WalkerParams, steps: int, markdown: bool, as_json: bool) -> int:
    rows = plant_law_table(params, steps)
    if as_json:
        print(json.dumps(rows))
        return 0

    def mults(fq: dict) -> str:
        if fq["multipliers"] is None:
            return f"none found ({fq['message']})"
        return ", ".join(f"{m:.4g}" if not isinstance(m, list) else f"{m[0]:.4g}{m[1]:+.4g}i"
                         for m in fq["multipliers"][:2])

    if markdown:
        print(f"| plant | law | steps walked (x0 = {params.x0:g}) | final x_k or fall | "
              "two largest multipliers |")
        print("|---|---|---|---|---|")
    for row in rows:
        end = (row["fall_reason"] if row["fell"] else f"x = {row['final_x']:.10f}")
        if markdown:
            print(f"| {row['plant']} | {row['law']} | {row['steps_walked']} / {row['steps']} | "
                  f"{end} | {mults(row['floquet'])} |")
        else:
            print(f"{row['plant']:<10} {row['law']:<9} {row['steps_walked']:>6}/{row['steps']:<6} "
                  f"{end}  [multipliers: {mults(row['floquet'])}]")
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    setup_environment()
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "info":
        from .bag_info import cmd_info
        return cmd_info(args.bag, args.json)
    try:
        params = params_from_args(args)
    except ValueError as exc:
        sys.stderr.write(f"biped-walk: error: {exc}\n")
        return 2
    if args.command == "theory":
        return cmd_theory(params, args.json)
    if args.command == "simulate":
        return cmd_simulate(params, args.steps, args.step_size, args.json)
    if args.command == "floquet":
        return cmd_floquet(params, args.json)
    if args.command == "table":
        return cmd_table(params, args.steps, args.markdown, args.json)
    parser.error(f"unknown command {args.command!r}")  # pragma: no cover
    return 2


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
