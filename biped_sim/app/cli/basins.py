"""``biped-walk basins``: the basins of attraction of the paper's gait: the stride map's interval
in x0 and the full walker's grids over (theta_dot0, gamma_dot0) and theta0 offsets
(:mod:`biped_sim.app.basins`, :mod:`biped_sim.theory.basins`)."""
from __future__ import annotations

import argparse
from typing import Any, Optional

from biped_sim.app.cli.common import add_command, params_from_args, usage_error
from biped_sim.app.cliutil import CountProgress, json_text, number, output_figure
from biped_sim.theory import basins as theory

NAME = "basins"
PLANE_CHOICES = {"rates": ("rates",), "offsets": ("offsets",), "both": ("rates", "offsets")}


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``basins``: walker flags, grid, steps, tolerance, planes, spans, figure, JSON."""
    parser = add_command(sub, NAME, "basins of attraction of the gait: the stride map's "
                         "interval in x0 and the full walker's grids of start states",
                         json_help="print JSON")
    g = parser.add_argument_group("grids (biped_sim/theory/basins.py; here --law defaults to "
                                  "exact, the law that walks the stride map (13))")
    grid = ", ".join(f"{n} {p}" for p, n in theory.GRID.items())
    g.add_argument("--grid", type=number(int, 3, 501), default=None, metavar="N",
                   help=f"cells per axis of each plane and points of the line (default by "
                        f"plant: {grid})")
    g.add_argument("--steps", type=number(int, 1, 100_000), default=None, metavar="N",
                   help="cap on the steps of a walk (default: twice the steps in which the "
                        "largest multiplier takes the farthest start to --tol; "
                        f"{theory.UNSTABLE_STEPS} for an unstable fixed point)")
    g.add_argument("--tol", type=number(float, 0.0, 0.1, low_open=True), default=theory.TOL,
                   help="capture radius about the fixed point, max-norm, rad and rad/t_n "
                        f"(default {theory.TOL:g}; a fifth of the stride map's r_c at a = 117)")
    g.add_argument("--plane", choices=tuple(PLANE_CHOICES), default="both",
                   help="rates: (theta_dot0, gamma_dot0) at theta0 = beta/2, gamma0 = -beta/2; "
                        "offsets: theta0 = beta/2 + d against theta_dot0 (default both)")
    g.add_argument("--span-rate", type=number(float, 0.0, 1.0, low_open=True),
                   default=theory.SPAN_RATE, metavar="W",
                   help=f"half-width of the rate axes, rad/t_n (default {theory.SPAN_RATE:g})")
    g.add_argument("--span-offset", type=number(float, 0.0, 1.0, low_open=True),
                   default=theory.SPAN_OFFSET, metavar="D",
                   help=f"half-width of the theta0 offset d, rad, below beta (default "
                        f"{theory.SPAN_OFFSET:g})")
    g.add_argument("--out", default=None, metavar="FILE.png", help="draw the figure to this file")
    return parser


class _Bars:
    """One progress line per grid (on a terminal only)."""

    def __init__(self) -> None:
        self.bars: dict[str, CountProgress] = {}

    def __call__(self, name: str, k: int, total: int) -> None:
        bar = self.bars.setdefault(name, CountProgress(f"basins {name}:", total, "cells"))
        bar.update(k, force=k == total)
        if k == total:
            bar.done()


def _fmt(v: Optional[float], digits: int = 10) -> str:
    return "-" if v is None else f"{v:.{digits}g}"


def print_stride(s: dict) -> None:
    if not s["applies"]:
        print(f"stride map (13): does not apply: {s['reason']}")
        return
    if s["empty"]:
        print(f"stride map (13): no basin: {s['note']}")
    else:
        print(f"stride map (13): basin of the {s['attractor']} gait "
              f"({', '.join(_fmt(x) for x in s['attractor_points'])}; multiplier "
              f"{s['multiplier']:.6g}): x0 in ({_fmt(s['lo'], 12)}, {_fmt(s['hi'], 12)}), "
              f"width {s['hi'] - s['lo']:.6g}")
        print(f"  lower end: {s['lo_bound']}; |f1(x_L) + x_crit| = {s['residual_lo']:.1e}")
        print(f"  upper end: {s['hi_bound']}")
    print(f"  without the midstance boundary: ({_fmt(s['free_lo'], 12)}, {_fmt(s['free_hi'], 12)})"
          f": x02 = {_fmt(s['x02'])} (unstable) and its preimage, |f1(x02') - x02| = "
          f"{s['residual_free_lo']:.1e}; capture radius r_c = {_fmt(s['capture_radius'], 4)}")
    g = s["grid"]
    print(f"  grid check: {g['points']} starts on [{g['window'][0]:.6g}, {g['window'][1]:.6g}], "
          f"{g['steps']} steps: converged on [{_fmt(g['converged_lo'])}, {_fmt(g['converged_hi'])}]"
          f" ({g['runs']} run(s)); agrees to the spacing {g['spacing']:.2g}: "
          f"{'yes' if g['agrees'] else 'NO'}")


def print_grids(out: dict) -> None:
    fp = out["fixed_point"]
    if fp["converged"]:
        state = ", ".join(f"{v:.10g}" for v in fp["state"])
        print(f"fixed point of the return map (Newton): ({state}), spectral radius "
              f"{fp['spectral_radius']:.6g} "
              f"({'stable' if fp['stable'] else 'UNSTABLE: nothing converges'})")
    else:
        print(f"fixed point of the return map: none ({fp['message']}): nothing converges")
    for name, p in out["planes"].items():
        f = p["fractions"]
        ext = "; ".join(f"{k} in [{lo:.6g}, {hi:.6g}]" for k, (lo, hi) in p["extent"].items()) \
            if p["extent"] else "none converged"
        falls = (f", fell at steps {p['fall_steps'][0]}-{p['fall_steps'][1]}"
                 if p["fall_steps"] else "")
        print(f"{name} plane ({', '.join(p['axes'])}): {p['cells']} cells, <= {p['steps']} steps: "
              f"converged {f['converged']:.4f}, fell {f['fell']:.4f}, other {f['other']:.4f}"
              f"{falls}; {p['steps_walked']} steps in {p['seconds']:.2f} s")
        print(f"  converged: {ext}")
    ln = out["line"]
    if ln is not None:
        ext = ln["extent"]
        got = f"[{ext['x0'][0]:.6g}, {ext['x0'][1]:.6g}]" if ext else "none"
        print(f"line theta0 = beta/2, gamma_dot0 = cos(beta) x0 ({ln['cells']} starts): converged "
              f"x0 {got} against (13)'s ({ln['interval'][0]:.6g}, {ln['interval'][1]:.6g}); "
              f"agrees to the spacing {ln['spacing']:.2g}: {'yes' if ln['agrees'] else 'no'}")


def _check(args: argparse.Namespace):
    params = params_from_args(args)
    if args.torque_law is None:              # the law that keeps the walker on the map (13)
        params = params.replace(torque_law="exact")
    if not args.span_offset < params.strike_angle:
        raise ValueError(f"--span-offset {args.span_offset:g} is not accepted: it must be below "
                         f"beta = {params.strike_angle:g} (theta0 = beta/2 + d must start "
                         "before the guard theta = -beta/2)")
    out = output_figure(args.out, "--out") if args.out is not None else None
    return params, out


def main(args: argparse.Namespace) -> int:
    """Compute, print (or JSON), draw with ``--out``; a bad input: one line, exit 2."""
    try:
        params, fig = _check(args)
    except ValueError as exc:
        return usage_error(exc)
    from biped_sim.app.basins import basins, draw
    out = basins(params, grid=args.grid, planes=PLANE_CHOICES[args.plane], steps=args.steps,
                 tol=args.tol, span_rate=args.span_rate, span_offset=args.span_offset,
                 progress=_Bars())
    if fig is not None:
        import matplotlib
        matplotlib.use("Agg")
        try:
            draw([out], fig)
        except OSError as exc:                       # a full disk, a folder gone meanwhile
            return usage_error(f"--out {fig}: {exc.strerror}")
        out["figure"] = fig
    if args.json:
        print(json_text(out))
        return 0
    print(f"plant={params.plant} law={params.torque_law} a={params.impulse_gain_a:g} "
          f"c={params.impulse_offset_c:g} beta={params.strike_angle:g}; tol {out['tol']:g}")
    print_stride(out["stride_map"])
    print_grids(out)
    print(f"total {out['seconds']:.2f} s" + (f"; figure: {fig}" if fig else ""))
    return 0
