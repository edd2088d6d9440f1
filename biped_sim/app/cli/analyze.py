"""``biped-walk analyze BAG``: the stride map of a recorded run, rebuilt from the bag (text, JSON, plots)."""
from __future__ import annotations

import argparse
import math
import sys
from typing import TYPE_CHECKING

from biped_sim.app.cliutil import json_text, output_dir
from biped_sim.app.cli.common import EXAMPLES
from biped_sim.bag.format import BagError
from biped_sim.model.units import S_PER_NS

if TYPE_CHECKING:     # the analysis (numpy, scipy) is imported when the command runs
    from biped_sim.app.analysis import Analysis

NAME = "analyze"


def add_parser(sub) -> argparse.ArgumentParser:
    """Register ``biped-walk analyze BAG [--json] [--plots DIR]`` on the subparsers ``sub``."""
    p = sub.add_parser(NAME, help="the stride map of a recorded run, rebuilt from the bag",
                       description="rebuild x_k, y_k, tau_k, u_k, p_k of every step from the raw "
                                   "topics of a bag, estimate the fixed point and multiplier, "
                                   "detect the period, compare with the theory (14), (18), (22)",
                       epilog=EXAMPLES[NAME],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", help="the .mcap file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--skip-corrupt", action="store_true",
                   help="read on past a chunk that fails its CRC (default: refuse the bag, exit "
                        "2); each skipped chunk is named in the notes")
    p.add_argument("--plots", metavar="DIR", default=None,
                   help="write x_series.png, return_map.png, cobweb.png into DIR")
    return p


def _g(v, fmt: str = ".10g") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "-"
    return format(v, fmt) if isinstance(v, (int, float)) else str(v)


def format_report(a: Analysis) -> str:
    p = a.params
    th = a.theory
    L = [f"bag: {a.path}" + ("  [RECOVERED: " + (a.recovery_note or "") + "]" if a.recovered
                             else ""),
         f"run: plant {p.plant}, law {p.torque_law}, a = {p.impulse_gain_a:g}, "
         f"c = {p.impulse_offset_c:g}, beta = {p.strike_angle:g} rad, x0 = {p.x0:g}; "
         f"T = sqrt(l/g) = {p.time_scale:.9g} s",
         f"messages read: {a.messages} ({', '.join(f'{k} {v}' for k, v in a.counts.items())})"]
    if a.final is None:
        L.append(f"end: unknown (no final simulator status); {a.steps} steps reconstructed")
    else:
        L.append(f"end: {a.final['state']} - {a.final['message']}; {a.steps} steps reconstructed")
    if a.fell:
        L.append(f"FELL at step {a.fall_step}: {a.fall_reason}")
    L.append("")
    L.append(f"{'k':>7}{'x_k':>17}{'y_k':>17}{'tau_k':>13}{'u_k':>14}{'p_k':>14}"
             f"{'theta0-beta/2':>15}")
    n = a.steps
    show = list(range(n)) if n <= 20 else list(range(8)) + [None] + list(range(n - 8, n))
    for k in show:
        if k is None:
            L.append(f"{'...':>7}")
            continue
        L.append(f"{k:>7}{a.x[k]:>17.12f}{a.y[k]:>17.12f}{a.tau[k]:>13.8f}{a.u[k]:>14.9f}"
                 f"{a.p[k]:>14.9f}{a.theta0[k] - 0.5 * p.strike_angle:>15.3e}")
    if a.x.size > n:
        L.append(f"{n:>7}{a.x[n]:>17.12f}{a.y[n]:>17.12f}   (start of step {n}"
                 + (", from the impact map)" if a.x_last_source.startswith("impact") else ")"))
    L.append(f"tau from integer-ns stamps: quantisation 1 ns = {S_PER_NS / p.time_scale:.3g} "
             "normalised")
    L.append("")
    per = a.period
    L.append(f"period (last {per['tail']} x_k, tol {per['tol']:g} x max(1,|x|)): {per['period']}"
             f" ({per['status']})" + (f", points {', '.join(f'{v:.10f}' for v in per['points'])}"
                                      if per.get("points") else ""))
    f = a.fit
    L.append(f"return map fit: {f['method']}" + (f", {f['pairs']} pairs (steps {f['window'][0]}"
                                                 f"..{f['window'][1]})" if f["pairs"] else ""))
    rows = [("fixed point x*", f["fixed_point"], th.get("x01"), "x01 (14)", f["stderr_fixed_point"]),
            ("multiplier", f["multiplier"], th.get("lambda01"), "lambda01 (18)",
             f["stderr_multiplier"])]
    L.append(f"  {'':<16}{'from the bag':>18}{'theory':>18}{'difference':>13}{'std. err.':>11}")
    for name, est, ref, label, se in rows:
        diff = None if est is None or ref is None else est - ref
        L.append(f"  {name:<16}{_g(est, '.12f'):>18}{_g(ref, '.12f'):>18}{_g(diff, '.2e'):>13}"
                 f"{_g(se, '.1e'):>11}  {label}")
    if th.get("x03") is not None:
        L.append(f"  period-2 points (22): x03 = {th['x03']:.10f}, x04 = {th['x04']:.10f}"
                 f" (a > a1 = {th['a1']:.6g}; walkable: {'yes' if th['period2_feasible'] else 'no'})")
    elif th.get("applies", True):
        L.append(f"  no period-2 orbit of (13) at this a (a1 = {th['a1']:.6g})")
    else:
        L.append(f"  theory: {th['reason']}")
    if len(a.segments) > 1:
        L.append("live updates: each stretch against the theory of its own parameters")
        for seg in a.segments:
            L.append("  " + _segment_line(seg))
    c = a.summary_crosscheck
    if c is None:
        L.append("step_summary: not in the bag (no cross-check)")
    else:
        L.append(f"step_summary cross-check ({c['matched']} of {c['records']} records matched), "
                 "max |difference|: " + ", ".join(f"{k} {_g(v, '.2e')}"
                                                   for k, v in c["max_abs_diff"].items()))
        if c.get("energy_max_abs_diff"):
            L.append("  energetics on the wire against the bag's walk (SI), max |difference|: "
                     + ", ".join(f"{k} {_g(v, '.2e')}" for k, v in c["energy_max_abs_diff"].items()))
    from biped_sim.app.cli.simulate import energetics_line
    L.append(energetics_line(a.energetics()))
    L.extend(noise_lines(a.noise))
    for note in a.notes:
        L.append(f"note: {note}")
    return "\n".join(L)


def noise_lines(noise: dict) -> list[str]:
    """The noise the walk ran with and what the bag shows of it
    (:func:`biped_sim.app.noise_report.noise_report`)."""
    if not noise.get("on"):
        return ["noise: none (every noise_* parameter is 0)"]
    on = {k: v for k, v in noise["parameters"].items() if v and k != "noise_seed"}
    L = [f"noise (seed {noise['seed']}): " + ", ".join(f"{k} {v:g}" for k, v in on.items())]
    for name, c in noise["sources"].items():
        extra = "".join(f", {k.replace('_', ' ')} {_g(c[k], '.2e')}" for k in
                        ("frame_turn_max_abs_diff", "max_abs_diff_without_draws",
                         "resimulated_strike_max_abs_diff", "push_time_max_abs_diff_s") if k in c)
        ratio = c.get("std_over_sigma")
        L.append(f"  {name}: bag against the draws, max |difference| "
                 f"{_g(c['max_abs_diff_from_draws'], '.2e')}{extra}"
                 + (f"; std of the bag's deviations / sigma = {ratio:.3f} over {c['steps']} steps"
                    if ratio is not None else "") + f" ({c['how']})")
    return L


def main(args: argparse.Namespace) -> int:
    """``biped-walk analyze``: a bad bag is one line on stderr and exit code 2."""
    path, as_json, plots = args.bag, args.json, args.plots
    try:
        if plots is not None:
            output_dir(plots, "--plots")
        from biped_sim.app.analysis import analyze
        from biped_sim.bag.reader import open_bag
        a = analyze(open_bag(path, skip_corrupt=args.skip_corrupt))
    except (BagError, ValueError) as exc:
        sys.stderr.write(f"biped-walk analyze: error: {exc}\n")
        return 2
    files = []
    if plots:
        import matplotlib
        matplotlib.use("Agg")
        try:
            from biped_sim.app.plots import plot_analysis
            files = plot_analysis(a, plots)
        except OSError as exc:
            sys.stderr.write(f"biped-walk analyze: error: --plots {plots}: {exc.strerror}\n")
            return 2
    if as_json:
        out = a.to_json()
        if plots:
            out["plots"] = files
        print(json_text(out))
    else:
        print(format_report(a))
        for f in files:
            print(f"plot: {f}")
    return 0


def _segment_line(seg: dict) -> str:
    """``steps 0..20 (a = 117, c = -5.5): x* 0.2083 (x01 ...), difference ...``."""
    prm, th, fit = seg["parameters"], seg["theory"], seg["fit"]
    est, ref = fit["fixed_point"], th.get("x01")
    diff = None if est is None or ref is None else est - ref
    return (f"steps {seg['from_step']}..{seg['to_step']} (a = {prm['impulse_gain_a']:g}, "
            f"c = {prm['impulse_offset_c']:g}, beta = {prm['strike_angle']:g}): fixed point "
            f"{_g(est, '.12f')}, x01 (14) {_g(ref, '.12f')}, difference {_g(diff, '.2e')}")
