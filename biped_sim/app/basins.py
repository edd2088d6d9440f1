"""Basins of attraction of the paper's gait (issue 13): the stride map's interval and the full
walker's grids under a plant and a torque law, as JSON and as a figure.

The maths is :mod:`biped_sim.theory.basins` (the interval (13), the cell walker); this module
composes it with the laws of :mod:`biped_controller.laws` and the fixed point of the return map
(:func:`biped_sim.theory.floquet.find_fixed_point`), times each grid, and draws. No pyplot and
no backend choice here (``matplotlib.figure.Figure``); the CLI selects Agg.
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable, Optional, Sequence

import numpy as np

from biped_controller.laws import impulse, torque_law
from biped_sim.model.params import WalkerParams
from biped_sim.model.plants import stance_potential
from biped_sim.theory import basins as theory
from biped_sim.theory.closed_form import not_applicable, stride_map
from biped_sim.theory.floquet import FloquetResult, find_fixed_point

#: the figure of ``biped-walk figures --only basins``: the paper's walker under the exact law
#: (its gait's basin) and under its own law (11)-(12) (falls by step 20 from every start)
FIGURE_CASES = (dict(plant="linear", torque_law="exact"), dict(plant="linear", torque_law="paper"))
#: colours of the labels converged, fell, other
COLOURS = ("tab:green", "tab:red", "tab:blue")


def stride_section(params: WalkerParams) -> dict[str, Any]:
    """The stride map's interval and its grid check (:mod:`biped_sim.theory.basins`), or
    ``{"applies": False, "reason": ...}`` off the paper's walker."""
    why = not_applicable(params)
    if why is not None:
        return dict(applies=False, reason=why)
    t0 = time.monotonic()
    b = theory.stride_map_basin(params)
    out = dict(applies=True, **b.to_json(), grid=theory.stride_map_grid(params, b))
    out["residual_lo"] = (abs(stride_map(b.lo, params) + b.x_crit) if not b.empty else None)
    out["residual_free_lo"] = abs(stride_map(b.free_lo, params) - b.x02)
    out["seconds"] = round(time.monotonic() - t0, 3)
    return out


def fixed_point_section(fp: FloquetResult) -> dict[str, Any]:
    return dict(converged=fp.converged, state=None if fp.fixed_point is None else
                fp.fixed_point.tolist(), multipliers=fp.to_json()["multipliers"],
                spectral_radius=fp.to_json()["spectral_radius"], stable=fp.stable,
                message=fp.message)


def _cap(steps: Optional[int], fp: FloquetResult, starts: np.ndarray, tol: float) -> int:
    """``steps`` if given, else :func:`theory.default_steps` from the multiplier and the
    farthest start of the grid."""
    if steps is not None:
        return steps
    if not fp.converged:
        return theory.UNSTABLE_STEPS
    d0 = float(np.max(np.abs(starts.reshape(-1, 4) - fp.fixed_point)))
    rho = float(np.max(np.abs(fp.multipliers)))
    return theory.default_steps(rho, d0, tol)


def grid_section(params: WalkerParams, fp: FloquetResult, starts: np.ndarray, axes: dict,
                 steps: Optional[int], tol: float,
                 progress: Optional[Callable[[int], None]] = None) -> dict[str, Any]:
    """Walk every start (shape (..., 4)) and summarise: labels and steps in the grid's shape,
    fractions, the converged extent over ``axes`` (name -> values in that shape), timing."""
    cap = _cap(steps, fp, starts, tol)
    t0 = time.monotonic()
    labels, when = theory.walk_cells(params, torque_law(params.torque_law), impulse,
                                     starts.reshape(-1, 4),
                                     fp.fixed_point if fp.converged else None, cap, tol=tol,
                                     stable=bool(fp.stable), progress=progress)
    seconds = time.monotonic() - t0
    shape = starts.shape[:-1]
    labels, when = labels.reshape(shape), when.reshape(shape)
    fell = when[labels == theory.FELL]
    return dict(cells=int(labels.size), steps=cap, seconds=round(seconds, 3),
                steps_walked=int(when.sum()), fractions=theory.fractions(labels),
                extent=theory.extent(labels, axes),
                fall_steps=[int(fell.min()), int(fell.max())] if fell.size else None,
                labels=labels.tolist(), at_step=when.tolist())


def plane_section(params: WalkerParams, fp: FloquetResult, plane: str, n: int,
                  steps: Optional[int], tol: float, span_rate: float, span_offset: float,
                  progress: Optional[Callable[[int], None]] = None) -> dict[str, Any]:
    """One plane of starts (:func:`theory.plane_starts`) about the fixed point (or x0's start
    state where Newton found none) walked by :func:`grid_section`."""
    centre = fp.fixed_point if fp.converged else theory.line_starts(params, [params.x0])[0]
    xs, ys, starts = theory.plane_starts(params, centre, plane, n, span_rate=span_rate,
                                         span_offset=span_offset)
    X, Y = np.meshgrid(xs, ys)
    names = theory.PLANES[plane]
    axes = {names[0]: X, names[1]: Y,
            "energy_x0": theory.energy_x0(params, starts[..., 0], starts[..., 1])}
    out = grid_section(params, fp, starts, axes, steps, tol, progress)
    return dict(plane=plane, axes=list(names), x=xs.tolist(), y=ys.tolist(), **out)


def line_section(params: WalkerParams, fp: FloquetResult, stride: dict, n: int,
                 steps: Optional[int], tol: float,
                 progress: Optional[Callable[[int], None]] = None) -> Optional[dict[str, Any]]:
    """The paper's start states (:func:`theory.line_starts`) on a window around the stride
    map's interval (half its width beyond each end), against it: ``agrees`` when the converged
    set's ends are within one spacing of the interval's. None where (13) does not apply."""
    if not stride.get("applies") or stride["empty"]:
        return None
    lo, hi = stride["lo"], stride["hi"]
    x0s = np.linspace(lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo), n)
    out = grid_section(params, fp, theory.line_starts(params, x0s), {"x0": x0s}, steps, tol,
                       progress)
    spacing = float(x0s[1] - x0s[0])
    ext = out["extent"]
    agrees = bool(ext is not None and abs(ext["x0"][0] - lo) <= spacing
                  and abs(ext["x0"][1] - hi) <= spacing)
    return dict(x0=x0s.tolist(), spacing=spacing, interval=[lo, hi], agrees=agrees, **out)


def basins(params: WalkerParams, *, grid: Optional[int] = None,
           planes: Sequence[str] = ("rates", "offsets"), steps: Optional[int] = None,
           tol: float = theory.TOL, span_rate: float = theory.SPAN_RATE,
           span_offset: float = theory.SPAN_OFFSET,
           progress: Optional[Callable[[str, int, int], None]] = None) -> dict[str, Any]:
    """Everything ``biped-walk basins`` prints (its JSON): the stride map's interval, the
    return map's fixed point, each plane, the line against the interval, timings.

    ``grid`` cells per axis (default :data:`theory.GRID` of the plant); ``steps`` the cap
    (default :func:`theory.default_steps`); ``progress(name, done, total)``."""
    if getattr(params, "noisy", False):
        raise ValueError("a basin is the noiseless walker's: the noise fields must be 0")
    t0 = time.monotonic()
    n = grid if grid is not None else theory.GRID[params.plant]
    stride = stride_section(params)
    fp = find_fixed_point(params, torque_law(params.torque_law), impulse)

    def bar(name: str, total: int) -> Optional[Callable[[int], None]]:
        return None if progress is None else (lambda k: progress(name, k, total))

    out: dict[str, Any] = dict(parameters=params.as_dict(), grid=n, tol=tol,
                               span_rate=span_rate, span_offset=span_offset,
                               stride_map=stride, fixed_point=fixed_point_section(fp))
    out["planes"] = {p: plane_section(params, fp, p, n, steps, tol, span_rate, span_offset,
                                      bar(p, n * n)) for p in planes}
    out["line"] = line_section(params, fp, stride, n, steps, tol, bar("line", n))
    out["seconds"] = round(time.monotonic() - t0, 3)
    return out


# -- the figure -------------------------------------------------------------------------------

def _figure(w: float, h: float):
    from matplotlib.figure import Figure
    return Figure(figsize=(w, h), layout="constrained")


def cobweb_panel(ax, params: WalkerParams, stride: dict) -> None:
    """The return map (13) near the gait, the interval on the x axis and two cobwebs: from just
    inside its lower end (converges) and from just below it (falls at step 1)."""
    if not stride.get("applies"):
        ax.text(0.5, 0.5, stride.get("reason", ""), ha="center", wrap=True, fontsize=8)
        return
    xc, x01 = stride["x_crit"], stride["x01"]
    lo, hi = (stride["lo"], stride["hi"]) if not stride["empty"] else (x01 - 0.01, -xc)
    w = hi - lo
    xs = np.linspace(lo - 0.6 * w, hi + 0.6 * w, 400)
    ax.plot(xs, stride_map(xs, params), "k-", lw=1.2, label="f1 (13)")
    ax.plot(xs, xs, color="0.5", lw=0.8, ls=":", label="x_{k+1} = x_k")
    ax.axhline(-xc, color="tab:red", lw=0.8, ls="--", label=f"-x_crit = {-xc:.4f} (16)")
    ax.axvline(-xc, color="tab:red", lw=0.8, ls="--")
    if not stride["empty"]:
        ax.axvspan(lo, hi, color="tab:green", alpha=0.15,
                   label=f"basin ({lo:.5f}, {hi:.4f})")
        ax.plot([lo, lo], [xs[0], -xc], color="tab:green", lw=0.8)
        ax.annotate("x_L: f1(x_L) = -x_crit", (lo, -xc), xytext=(lo - 0.2 * w, -xc - 0.45 * w),
                    fontsize=7, ha="right", arrowprops=dict(arrowstyle="->", lw=0.6))
    for x0, colour, text in ((lo + 0.05 * w, "tab:green", "converges"),
                             (lo - 0.25 * w, "tab:red", "falls at step 1")):
        seq = [x0]
        while len(seq) < 60 and seq[-1] < -xc:
            seq.append(stride_map(seq[-1], params))
        pts = [(seq[0], xs[0])] + [p for a, b in zip(seq, seq[1:]) for p in ((a, b), (b, b))]
        ax.plot(*zip(*pts), color=colour, lw=0.7, label=f"x0 = {x0:.4f}: {text}")
    ax.plot([x01], [x01], "k*", ms=9, label=f"x01 = {x01:.5f} (14)")
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(xs[0], xs[-1])
    ax.set_xlabel("x_k = theta_dot0 [rad/t_n]")
    ax.set_ylabel("x_{k+1}")
    ax.legend(fontsize=6, loc="upper right")
    ax.set_title(f"stride map (13): basin of the {stride['attractor']} gait, a = "
                 f"{params.impulse_gain_a:g}", fontsize=8.5)


def _cell_colours(labels: np.ndarray, at: np.ndarray, cap: int) -> np.ndarray:
    """RGB per cell: the label's colour, lighter the later it converged or fell."""
    from matplotlib.colors import to_rgb
    rgb = np.array([to_rgb(c) for c in COLOURS])[labels]
    shade = 0.55 * np.clip(np.log1p(at) / math.log1p(max(cap, 1)), 0.0, 1.0)[..., None]
    return rgb + (1.0 - rgb) * shade


def _interval_marks(ax, params: WalkerParams, plane: str, stride: dict, xs: np.ndarray) -> None:
    """The stride map's interval in a plane: at theta_dot0 = its ends on ``rates``; on
    ``offsets`` the starts whose stance energy is that of its ends
    (:func:`theory.energy_x0`), where the exact law's basin ends."""
    if not stride.get("applies") or stride["empty"]:
        return
    if plane == "rates":
        for v in (stride["lo"], stride["hi"]):
            ax.axvline(v, color="k", lw=0.8, ls="--")
        ax.plot([], [], "k--", lw=0.8, label="stride map's interval (13)")
        return
    d = np.linspace(xs[0], xs[-1], 200)
    v_half = stance_potential(params.plant, 0.5 * params.strike_angle)
    dv = np.array([stance_potential(params.plant, 0.5 * params.strike_angle + t) for t in d])
    for v in (stride["lo"], stride["hi"]):
        sq = v * v - 2.0 * (dv - v_half)
        ax.plot(d, -np.sqrt(np.where(sq >= 0.0, sq, np.nan)), "k--", lw=0.8)
    ax.plot([], [], "k--", lw=0.8, label="same stance energy as (13)'s ends")


def plane_panel(ax, res: dict, plane: str) -> None:
    """A plane's cells as a coloured map (lighter: later), the fixed point marked, the stride
    map's interval as dashed lines (:func:`_interval_marks`)."""
    p = res["planes"][plane]
    xs, ys = np.array(p["x"]), np.array(p["y"])
    img = _cell_colours(np.array(p["labels"]), np.array(p["at_step"]), p["steps"])
    dx, dy = (xs[1] - xs[0]) / 2, (ys[1] - ys[0]) / 2
    ax.imshow(img, origin="lower", aspect="auto", interpolation="nearest",
              extent=(xs[0] - dx, xs[-1] + dx, ys[0] - dy, ys[-1] + dy))
    params = WalkerParams.from_mapping(res["parameters"])
    _interval_marks(ax, params, plane, res["stride_map"], xs)
    ax.set_xlim(xs[0] - dx, xs[-1] + dx)
    ax.set_ylim(ys[0] - dy, ys[-1] + dy)
    fp = res["fixed_point"]["state"]
    if fp is not None:
        star = (fp[1], fp[3]) if plane == "rates" else (fp[0] - 0.5 * params.strike_angle, fp[1])
        ax.plot(*star, "k*", ms=10, mfc="yellow", label="fixed point (Newton)")
    from matplotlib.patches import Patch
    handles = [Patch(color=c, label=n) for c, n in zip(COLOURS, theory.LABELS)]
    ax.legend(handles=handles + ax.get_legend_handles_labels()[0], fontsize=6, loc="upper left")
    names = {"theta_dot0": "theta_dot0 [rad/t_n]", "gamma_dot0": "gamma_dot0 [rad/t_n]",
             "d": "d = theta0 - beta/2 [rad]\n"
                  "(gamma0 = -beta/2, gamma_dot0 = cos(beta) theta_dot0)"}
    ax.set_xlabel(names[p["axes"][0]], fontsize=7.5)
    ax.set_ylabel(names[p["axes"][1]], fontsize=7.5)
    f = p["fractions"]
    falls = f" (at steps {p['fall_steps'][0]}-{p['fall_steps'][1]})" if p["fall_steps"] else ""
    ax.set_title(f"{params.plant} plant, {params.torque_law} law, {plane} plane\n"
                 f"converged {f['converged']:.1%}, fell {f['fell']:.1%}{falls}, other "
                 f"{f['other']:.1%}\n{p['cells']} cells, <= {p['steps']} steps, tol "
                 f"{res['tol']:g} (lighter: later)", fontsize=7.5)


def line_panel(ax, results: Sequence[dict]) -> None:
    """Each case's walks from the paper's start states on the line: the step it converged at
    (capture within tol) or fell at, against x0, with the stride map's interval shaded."""
    stride = results[0]["stride_map"]
    if stride.get("applies") and not stride["empty"]:
        ax.axvspan(stride["lo"], stride["hi"], color="tab:green", alpha=0.12,
                   label="stride map's interval (13)")
    for i, res in enumerate(results):
        ln = res["line"]
        if ln is None:
            continue
        x, at, lab = np.array(ln["x0"]), np.array(ln["at_step"]), np.array(ln["labels"])
        law = res["parameters"]["torque_law"]
        for j, name in enumerate(theory.LABELS):
            m = lab == j
            if m.any():
                ax.plot(x[m], at[m], "os^"[i % 3], color=COLOURS[j], ms=4,
                        mfc="none" if i else None, ls="none", label=f"{law} law: {name}")
    ax.set_yscale("symlog", linthresh=10)
    ax.set_xlabel("x0 = theta_dot0 on the line theta0 = beta/2, gamma_dot0 = cos(beta) x0",
                  fontsize=7.5)
    ax.set_ylabel("step converged (within tol) / fell at")
    ax.legend(fontsize=6)
    ax.set_title("the full walker from the paper's start states against (13)", fontsize=8.5)


def draw(results: Sequence[dict], path: str) -> None:
    """One row per case: the stride map's cobweb (first row; the line panel below it), then its
    planes."""
    planes = [p for p in ("rates", "offsets") if p in results[0]["planes"]]
    rows, cols = len(results), 1 + len(planes) + (1 if len(results) == 1 else 0)
    fig = _figure(5.0 * cols, 4.3 * rows)
    axes = np.array(fig.subplots(rows, cols, squeeze=False))
    params0 = WalkerParams.from_mapping(results[0]["parameters"])
    cobweb_panel(axes[0, 0], params0, results[0]["stride_map"])
    line_panel(axes[1, 0] if rows > 1 else axes[0, 1], results)
    first = 1 if rows > 1 else 2
    for r, res in enumerate(results):
        for j, plane in enumerate(planes):
            plane_panel(axes[r, first + j], res, plane)
    for r in range(2, rows):
        axes[r, 0].set_axis_off()
    fig.suptitle(f"Basins of attraction of the gait (a = {params0.impulse_gain_a:g}, c = "
                 f"{params0.impulse_offset_c:g}, beta = {params0.strike_angle:g} rad): which "
                 "start states converge to it, fall, or go elsewhere", fontsize=10)
    fig.savefig(path, dpi=110)


def figure(out: str) -> None:
    """``docs/fig_basins.png``: :data:`FIGURE_CASES` at the paper's section-4 values."""
    draw([basins(WalkerParams().replace(**case)) for case in FIGURE_CASES], out)
