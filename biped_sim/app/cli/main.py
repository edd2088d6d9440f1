"""``biped-walk``: the command-line composition root (theory, simulate, floquet, table).

Every parameter flag is generated from the one parameter table (:mod:`biped_sim.model.params`).
A bad input gets one line naming the value and what is accepted, and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any, Optional, Sequence

from biped_sim.model.params import (PLANTS, RunSettings, TORQUE_LAWS, WalkerParams, check_value,
                                    range_text, specs)
from biped_sim.app.cliutil import domain_from_env, number
from biped_sim.app.cli.common import (EXAMPLES, FIGURES_EXAMPLES, Parser, add_param_flags,
                                      domain_id_type, params_from_args, step_size_type,
                                      steps_type, table_args)
from biped_sim.bag.contract import setup_environment

def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="biped-walk", formatter_class=argparse.RawDescriptionHelpFormatter,
                     description="Semi-passive biped under a hip torque and a heel impulse "
                                 "(Zhou, Jiang & Jiang, Control and Decision 2023).",
                     epilog="\n\n".join(EXAMPLES.values()))
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    def add(name: str, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_, epilog=EXAMPLES[name],
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        add_param_flags(p)
        return p

    p = add("theory", "closed forms of sections 2-3 beside the paper's printed values")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p = add("simulate", "walk N steps of a plant under a torque law (reference walker)")
    p.add_argument("--steps", type=steps_type, default=100, help="steps to walk (default 100)")
    p.add_argument("--step-size", type=step_size_type, default=None,
                   help="integrator step, normalised time (default 0.05)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p = add("floquet", "fixed point and Floquet multipliers of the simulated return map")
    p.add_argument("--json", action="store_true", help="print JSON")
    p = add("run", "walk through the ROS 2 nodes (simulator, controller, recorder) over pub/sub")
    add_param_flags(p, RunSettings, "run settings (the simulator node's parameters)")
    p.add_argument("--params-file", metavar="YAML", help="a ros__parameters file (msg_configs/); "
                   "flags given on the command line override it")
    p.add_argument("--bag", metavar="PATH.mcap", help="record every topic to this MCAP file")
    p.add_argument("--processes", action="store_true",
                   help="simulator and controller as separate OS processes over DDS")
    p.add_argument("--domain-id", type=domain_id_type, default=None,
                   help="ROS_DOMAIN_ID for the run (default: $ROS_DOMAIN_ID or 0)")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd",
                   help="MCAP chunk compression (default zstd, as rosbag2)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: when stderr is a terminal)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p = add("table", "every plant x torque law: steps walked, final x_k or the fall, multipliers")
    p.add_argument("--steps", type=steps_type, default=1000, help="steps per walk (default 1000)")
    p.add_argument("--markdown", action="store_true", help="a Markdown table (for the README)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p = sub.add_parser("info", help="what is in a bag (like ros2 bag info)",
                       description="what is in an MCAP bag: size, duration, start and end, "
                                   "per-topic type, count and QoS, the run's parameters",
                       epilog=EXAMPLES["info"], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", help="the .mcap file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p = sub.add_parser("analyze", help="the stride map of a recorded run, rebuilt from the bag",
                       description="rebuild x_k, y_k, tau_k, u_k, p_k of every step from the raw "
                                   "topics of a bag, estimate the fixed point and multiplier, "
                                   "detect the period, compare with the theory (14), (18), (22)",
                       epilog=EXAMPLES["analyze"],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", help="the .mcap file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plots", metavar="DIR", default=None,
                   help="write x_series.png, return_map.png, cobweb.png into DIR")
    _add_bifurcation_parser(add)
    from biped_sim.app.cli.replay import add_parser as _add_replay_parser
    _add_replay_parser(sub, add_param_flags, domain_id_type)
    p = sub.add_parser("figures", help="the paper's Figs 6-12 (and a cobweb, stick figures) "
                       "from bags recorded through the ROS nodes",
                       description="record each scenario through the ROS nodes (one process) to "
                       "an MCAP bag, decode the bags and draw fig6..fig12, cobweb, stick "
                       "(biped_sim/figures.py; docs/figures.md)", epilog=FIGURES_EXAMPLES,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="figures", help="output folder (default ./figures)")
    p.add_argument("--steps", type=steps_type, default=300, help="steps per recorded walk (default "
                   "300; the a = 120 walk falls at step 161: it needs >= 162 to show the fall)")
    p.add_argument("--keep-bags", metavar="DIR", default=None,
                   help="keep the recorded bags in DIR (default: a temporary folder, deleted)")
    p.add_argument("--domain-id", type=domain_id_type, default=None,
                   help="ROS_DOMAIN_ID for the runs (default: $ROS_DOMAIN_ID or 0)")
    p.add_argument("--publish-rate", type=float, default=100.0,
                   help="joint_states rate of the recorded walks, Hz sim time (default 100)")
    p.add_argument("--only", default=None, metavar="NAMES", help="comma-separated subset of "
                   "fig6,fig7,fig8,fig9,fig10,fig11,fig12,cobweb,stick (default all)")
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


def cmd_theory(params: WalkerParams, as_json: bool) -> int:
    from biped_sim.theory.paper import PAPER_VALUES
    from biped_sim.theory.closed_form import theory
    th = theory(params).to_json()
    printed = {p.quantity: p for p in PAPER_VALUES}
    at_paper = params == WalkerParams(plant=params.plant, torque_law=params.torque_law,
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


def cmd_simulate(params: WalkerParams, steps: int, step_size: Optional[float],
                 as_json: bool) -> int:
    from biped_controller.laws import impulse, torque_law

    from biped_sim.model import integrator
    from biped_sim.model.hybrid import walk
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


def _floquet(params: WalkerParams):
    from biped_controller.laws import impulse, torque_law

    from biped_sim.theory.floquet import find_fixed_point
    return find_fixed_point(params, torque_law(params.torque_law), impulse)


def cmd_floquet(params: WalkerParams, as_json: bool) -> int:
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


def plant_law_table(params: WalkerParams, steps: int) -> list[dict]:
    """One row per plant x torque law: the walk from params.x0 and the Floquet analysis."""
    from biped_controller.laws import impulse, torque_law

    from biped_sim.model.hybrid import walk
    rows = []
    for plant in PLANTS:
        for law in TORQUE_LAWS:
            q = params.replace(plant=plant, torque_law=law)
            r = walk(q, torque_law(law), impulse, steps)
            fq = _floquet(q).to_json()
            rows.append(dict(plant=plant, law=law, steps_walked=r.steps_walked, steps=steps,
                             fell=r.fell, fall_reason=r.fall_reason, final_x=float(r.x[-1]),
                             floquet=fq))
    return rows


def cmd_table(params: WalkerParams, steps: int, markdown: bool, as_json: bool) -> int:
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


def cmd_run(args: argparse.Namespace) -> int:
    from biped_sim.app.run import RunError, format_report, run
    from biped_sim.model.params_file import read_params_file, split_values
    try:
        values = read_params_file(args.params_file) if args.params_file else {}
        values.update(table_args(args))
        values.update(table_args(args, RunSettings))
        params, settings = split_values(values)
        domain = domain_from_env() if args.domain_id is None else args.domain_id
        report = run(params, settings, bag=args.bag, processes=args.processes, domain_id=domain,
                     progress=args.progress, compression=args.compression)
    except (RunError, ValueError) as exc:
        sys.stderr.write(f"biped-walk run: error: {exc}\n")
        return 2
    if args.json:
        print(json.dumps(report.to_json(), indent=2))
    else:
        print(format_report(report))
    return report.exit_code


def _add_bifurcation_parser(add) -> None:
    p = add("bifurcation", "bifurcation diagram of x_k over a or c (the paper's Fig 8): stride "
            "map (13) and simulated walker, period-doubling points, Feigenbaum delta, Lyapunov")
    p.add_argument("--param", choices=("a", "c"), default="a",
                   help="swept parameter of the impulse law (6): gain a or offset c (default a)")
    p.add_argument("--min", type=float, default=None, dest="sweep_min",
                   help="sweep start (default 0.5 for a, -13 for c)")
    p.add_argument("--max", type=float, default=None, dest="sweep_max",
                   help="sweep end (default 300 for a, -0.05 for c)")
    p.add_argument("--n", type=int, default=600, dest="sweep_n",
                   help="number of swept values, 2 to 100000 (default 600)")
    p.add_argument("--transient", type=steps_type, default=1000,
                   help="map iterates discarded (default 1000)")
    p.add_argument("--keep", type=steps_type, default=64, help="map iterates kept (default 64)")
    p.add_argument("--hybrid-transient", type=steps_type, default=200,
                   help="simulated steps discarded (default 200)")
    p.add_argument("--hybrid-keep", type=steps_type, default=32,
                   help="simulated steps kept (default 32)")
    p.add_argument("--no-hybrid", action="store_true", help="the stride map only, no walks "
                   "(the walks use --plant and --law; here --law defaults to exact)")
    p.add_argument("--tol", type=float, default=1e-6, help="period detection tolerance "
                   "(relative to max(1, max|x|), default 1e-6)")
    p.add_argument("--out", default=None, help="write the figure to this PNG")
    p.add_argument("--progress", action="store_true", help="progress bar on stderr even if "
                   "it is not a terminal")
    p.add_argument("--json", action="store_true", help="print JSON")


def cmd_bifurcation(params: WalkerParams, args: argparse.Namespace) -> int:
    from biped_sim.theory import bifurcation
    name = bifurcation.PARAMS[args.param]
    lo = args.sweep_min if args.sweep_min is not None else (0.5 if args.param == "a" else -13.0)
    hi = args.sweep_max if args.sweep_max is not None else (300.0 if args.param == "a" else -0.05)
    try:
        for flag, v in (("--min", lo), ("--max", hi)):
            try:
                check_value(name, v)
            except ValueError as exc:
                raise ValueError(f"{flag} {v!r}: {exc}") from None
        if not lo < hi:
            raise ValueError(f"--min {lo!r} must be below --max {hi!r}")
        if not 2 <= args.sweep_n <= 100_000:
            raise ValueError(f"--n {args.sweep_n} is not accepted: 2 to 100000 values")
        if args.keep < 2 or args.hybrid_keep < 2:
            raise ValueError("--keep and --hybrid-keep need at least 2 kept steps")
        if not (math.isfinite(args.tol) and args.tol > 0.0):
            raise ValueError(f"--tol {args.tol!r} is not accepted: a number > 0")
    except ValueError as exc:
        sys.stderr.write(f"biped-walk: error: {exc}\n")
        return 2
    import numpy as np
    if args.torque_law is None:              # the law that keeps the walker on the map (13)
        params = params.replace(torque_law="exact")
    laws: dict[str, Any] = {}
    if not args.no_hybrid:
        from biped_controller.laws import impulse, torque_law
        laws = dict(torque_law=torque_law(params.torque_law), impulse_law=impulse)
    show = args.progress or sys.stderr.isatty()

    def progress(i: int, n: int) -> None:
        if i != n and 100 * i // n == 100 * (i - 1) // n:
            return
        sys.stderr.write(f"\rbifurcation: walks {i}/{n} [{'#' * (30 * i // n):<30}]")
        if i == n:
            sys.stderr.write("\n")
        sys.stderr.flush()

    res = bifurcation.sweep(params, args.param, np.linspace(lo, hi, args.sweep_n),
                  transient=args.transient, keep=args.keep, tol=args.tol,
                  hybrid_transient=args.hybrid_transient, hybrid_keep=args.hybrid_keep,
                  progress=progress if show else None, **laws)
    if args.out:
        import matplotlib
        matplotlib.use("Agg")
        from biped_sim.app.plots import plot_bifurcation
        plot_bifurcation(res, args.out)
    if args.json:
        print(json.dumps(res.to_json()))
    else:
        print("\n".join(bifurcation.summary_lines(res)))
        if args.out:
            print(f"figure: {args.out}")
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    setup_environment()
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "run":
        return cmd_run(args)
    if args.command == "analyze":
        from biped_sim.app.cli.analyze import cmd_analyze
        return cmd_analyze(args.bag, args.json, args.plots)
    if args.command == "replay":
        from biped_sim.app.cli.replay import cmd_replay
        return cmd_replay(args, table_args)
    if args.command == "figures":
        from biped_sim.app.cli.figures import cmd_figures
        return cmd_figures(args)
    if args.command == "info":
        from biped_sim.app.cli.info import cmd_info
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
    if args.command == "bifurcation":
        return cmd_bifurcation(params, args)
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
