"""Figures of the command-line tools, drawn with matplotlib's object API (no pyplot; the CLI
selects the Agg backend): the analysis of a bag (x_k series, return map, cobweb) and the
bifurcation diagram of the stride map (13). Figures of the paper (Figs 6-12) are in
:mod:`biped_sim.app.figures`.
"""
from __future__ import annotations

import os

import numpy as np

from biped_sim.app.analysis import Analysis
from biped_sim.theory.bifurcation import Bifurcation


def plot_analysis(a: Analysis, out_dir: str) -> list[str]:
    """x_k time series, return map (diagonal, theory's x01), cobweb: PNGs in ``out_dir``.

    Uses matplotlib's object API (no pyplot, no backend choice here: the CLI selects Agg).
    """
    from matplotlib.figure import Figure
    os.makedirs(out_dir, exist_ok=True)
    x = a.x
    x01 = a.theory.get("x01")
    files = []

    fig = Figure(figsize=(7, 4), layout="tight")
    ax = fig.add_subplot()
    ax.plot(np.arange(x.size), x, ".-", ms=3, lw=0.6, label="x_k from the bag")
    if x01 is not None:
        ax.axhline(x01, color="C3", lw=0.8, ls="--", label=f"x01 (14) = {x01:.6f}")
    ax.set_xlabel("step k")
    ax.set_ylabel("x_k = theta_dot at step start (normalised)")
    ax.set_title(f"{a.params.plant}/{a.params.torque_law}, a = {a.params.impulse_gain_a:g}"
                 + (f": fell at step {a.fall_step}" if a.fell else ""))
    ax.legend(fontsize=8)
    files.append(os.path.join(out_dir, "x_series.png"))
    fig.savefig(files[-1], dpi=110)

    from biped_sim.theory.closed_form import stride_map
    lo = float(np.min(x)) if x.size else -0.25
    hi = float(np.max(x)) if x.size else -0.15
    pad = max(0.1 * (hi - lo), 1e-4)
    grid = np.linspace(lo - pad, hi + pad, 200)
    for name in ("return_map.png", "cobweb.png"):
        fig = Figure(figsize=(5.5, 5.5), layout="tight")
        ax = fig.add_subplot()
        ax.plot(grid, grid, color="0.5", lw=0.8, label="diagonal")
        ax.plot(grid, [stride_map(v, a.params) for v in grid], color="C2", lw=0.8,
                label="stride map (13)")
        if name == "return_map.png":
            ax.plot(x[:-1], x[1:], ".", ms=4, label="(x_k, x_{k+1}) from the bag")
        else:
            r = np.repeat(x, 2)          # (x0,x0) (x0,x1) (x1,x1) (x1,x2) ...
            cx, cy = r[:-1], r[1:]
            ax.plot(cx, cy, lw=0.6, label="cobweb of the bag's x_k")
        if x01 is not None:
            ax.plot([x01], [x01], "o", mfc="none", color="C3", label=f"x01 (14) = {x01:.6f}")
        ax.set_xlabel("x_k")
        ax.set_ylabel("x_{k+1}")
        ax.set_xlim(grid[0], grid[-1])
        ax.set_ylim(grid[0], grid[-1])
        ax.legend(fontsize=8)
        files.append(os.path.join(out_dir, name))
        fig.savefig(files[-1], dpi=110)
    return files


def plot_bifurcation(result: Bifurcation, path: str) -> None:
    """Bifurcation diagram (x_k against the parameter) and Lyapunov exponent, written to ``path``.

    Uses :class:`matplotlib.figure.Figure` directly (no pyplot, no backend switch here; the CLI
    selects Agg).
    """
    from matplotlib.figure import Figure

    r, p = result, result.param
    vals = r.values
    half = 0.5 * (vals[1] - vals[0]) if vals.size > 1 else 0.0
    fig = Figure(figsize=(10, 7.5), constrained_layout=True)
    ax, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw=dict(height_ratios=[3, 1.3]))
    for k, (lo, hi) in enumerate(r.infeasible_ranges()):
        for a_ in (ax, ax2):
            a_.axvspan(lo - half, hi + half, color="tab:red", alpha=0.12, lw=0,
                       label=("map orbit infeasible: some x_k >= -x_crit (walker falls)"
                              if k == 0 and a_ is ax else None))
    for k, (lo, hi) in enumerate(r.escape_ranges()):
        for a_ in (ax, ax2):
            a_.axvspan(lo - half, hi + half, color="0.5", alpha=0.25, lw=0,
                       label="map orbit escapes" if k == 0 and a_ is ax else None)
    xs = np.repeat(vals, r.points.shape[1])
    ys = r.points.ravel()
    ok = np.isfinite(ys)
    ax.plot(xs[ok], ys[ok], ".", color="k", ms=0.8, alpha=0.8, mew=0)
    ax.plot([], [], ".", color="k", ms=3, label=f"stride map (13), last {r.points.shape[1]} of "
            f"{r.settings.get('transient', 0) + r.points.shape[1]} iterates")
    if r.hybrid is not None:
        hx = [v for v, h in zip(vals, r.hybrid) if h["points"] is not None
              for _ in range(len(h["points"]))]
        hy = [y for h in r.hybrid if h["points"] is not None for y in h["points"]]
        ax.plot(hx, hy, "o", ms=2.5, mfc="none", color="tab:orange", alpha=0.8,
                label=f"simulated walker ({r.settings['plant']}, {r.settings['law']} law), "
                      f"last {r.settings['hybrid_keep']} steps")
        fall_v = [v for v, h in zip(vals, r.hybrid) if h["fell"]]
        if fall_v:
            ax.plot(fall_v, np.full(len(fall_v), 0.012), "|", color="tab:purple", ms=5,
                    transform=ax.get_xaxis_transform(),
                    label="simulated walker fell (rug at the bottom)")
    ax.axhline(-r.x_crit, color="tab:red", lw=0.8, ls="--",
               label=f"-x_crit = {-r.x_crit:.4g} (midstance, {r.settings['plant']} plant)")
    lo_v, hi_v = vals[0] - half, vals[-1] + half
    for o in r.onsets:
        if lo_v <= o.value <= hi_v:
            for a_ in (ax, ax2):
                a_.axvline(o.value, color="tab:blue", lw=0.7, ls=":")
            if o.index > 3:
                continue
            ax.annotate(f"{p}{o.index}={o.value:.4f}", (o.value, 1.0),
                        xycoords=("data", "axes fraction"), rotation=90, va="top", ha="right",
                        fontsize=7, color="tab:blue")
    finite = ys[ok]
    if finite.size:
        lo_y, hi_y = np.percentile(finite, [0.5, 100])
        pad = 0.08 * (hi_y - lo_y + 1e-9)
        ax.set_ylim(min(lo_y, -r.x_crit) - pad, max(hi_y, -r.x_crit) + pad)
    ax.set_ylabel("x_k = theta_dot at step start [rad/t_n]")
    dtxt = (f"Feigenbaum delta estimates {', '.join(f'{d:.4f}' for d in r.delta)} (-> 4.6692)"
            if r.delta else "Feigenbaum delta: fewer than 3 onsets found")
    other = (f"c = {r.params.impulse_offset_c:g}" if p == "a"
             else f"a = {r.params.impulse_gain_a:g}")
    ax.set_title(f"Bifurcation of the stride map (13) over {p}, {other}, "
                 f"beta = {r.params.strike_angle:g}\n{dtxt}", fontsize=10)
    ax.legend(fontsize=7, loc="lower left")
    _lyapunov_panel(ax2, r)
    ax2.set_xlim(lo_v, hi_v)
    fig.savefig(path, dpi=130)


def _lyapunov_panel(ax, result: Bifurcation) -> None:
    """The lower panel of :func:`plot_bifurcation`: the Lyapunov exponents of the map (mean
    ``log|f'(x_k)|``) and, if simulated, of the walker."""
    r, p = result, result.param
    ax.plot(r.values, r.lyapunov, "-", color="k", lw=0.8, label="map: mean log|f'(x_k)|")
    if r.hybrid is not None:
        hl = np.array([h["lyapunov"] for h in r.hybrid], dtype=float)
        ax.plot(r.values, hl, "o", ms=2.5, mfc="none", color="tab:orange",
                label="walker: mean log|dx_{k+1}/dx_k|")
    ax.axhline(0.0, color="0.4", lw=0.6)
    fin = r.lyapunov[np.isfinite(r.lyapunov)]
    if fin.size:
        ax.set_ylim(max(float(np.min(fin)), -3.0) - 0.1, float(np.max(fin)) + 0.1)
    ax.set_ylabel("Lyapunov exponent")
    ax.set_xlabel(f"{p} (impulse law (6) {'gain' if p == 'a' else 'offset'})")
    ax.legend(fontsize=7, loc="lower left")
