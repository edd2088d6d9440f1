"""The MFPT figures of issue 13: how long the paper's gait walks when its push-off is noisy.

The mean first-passage time (MFPT, Byl & Tedrake, "Metastable walking machines", IJRR 28(8),
2009) is the expected number of steps walked from the period-1 fixed point x01 (14) before a
fall, under the stochastic stride map (13) ``x' = f1(x) + S sigma_p xi`` (exact law, impulse
noise only: every step is on (13)). Two figures (``biped-walk figures --only mfpt_sigma,mfpt_map``):

- ``fig_mfpt_sigma.png`` (:func:`mfpt_sigma_figure`): MFPT against sigma_p, log-log, for a few
  gains a at c = -5.5 (the paper's a = 117 highlighted), from the Markov chain of
  :func:`biped_sim.theory.mfpt.markov_mfpt`; at a = 117 the batched Monte Carlo walker
  (:func:`biped_sim.model.batch.first_passage`) with its 95 % intervals
  (:func:`biped_sim.theory.mfpt.monte_carlo_estimate`) as the cross-check. The x axis is
  logarithmic: ln MFPT grows like 1/sigma_p^2 (a large-deviation law: the margin to the fall
  over the stationary spread, squared), so over the two decades of sigma_p shown a linear axis
  would squeeze the eight decades of MFPT of a = 117 below sigma_p = 0.05 into its first tenth.
- ``fig_mfpt_map.png`` (:func:`mfpt_map_figure`): the chain's MFPT over (a, c) at a fixed
  sigma_p, log colour; the (a, c) without a stable walkable fixed point marked as such:
  ``|lambda01| >= 1`` (18) or ``x01 >= -x_crit`` (16, cannot pass midstance).

**The chain's grid** is the walkable basin of (13): from the left root ``x_L`` of
``f1(x) = -x_crit`` (a start below it lands beyond midstance on the mean) less ten one-step
standard deviations ``S sigma_p``, to ``-x_crit`` (``lo`` of :func:`markov_mfpt`; what lands
below is put in the lowest cell, which falls at its next step with probability 1 - 1e-23, as
the walker does). Largest error against 4000 cells over a in {85, 100, 110, 117, 119.6},
c in {-4, -5.5, -6}, sigma_p in {0.005, 0.01, 0.03, 0.2} (the resolved ones): 2.3 % at 300
cells (the map), 0.2 % at 1000 (the curves), 0.04 % at 2000 (the table), all at a = 117,
sigma_p = 0.01. The module's default grid (12 stationary standard deviations of the
linearised map below x01) is coarser near the flip, where that spread diverges.

**Parallel chains**: the chains of a figure run on ``workers`` spawned processes with
single-threaded BLAS (a process pool, not the Dask sweep: its point function also runs the
Monte Carlo and the default grid, and a cluster's start costs more than these figures). In one
process OpenBLAS threads its small solves, and while another process keeps a core busy each
300-cell chain took 0.1 s instead of 0.01 s (measured here).

**The chain's ceiling**: MFPTs above :data:`CEILING` = 1e10 steps are not resolved in double
precision (``1 - lambda_2 < 1e-10``, ``I - Q`` singular to working precision). Measured at
a = 117: sigma_p = 0.007 gives 2.7493e10 by the solve and 2.7494e10 by ``1/(1 - lambda_2)``;
0.006 gives 5.1e13 against 1.2e13, and 0.005 a negative number. Such points are reported as
``inf`` ("beyond the ceiling": the walker practically never falls).

Data and drawing are split: :func:`sigma_curves`, :func:`monte_carlo_points`, :func:`mfpt_map`
and :func:`survival_rows` compute (no matplotlib); :func:`draw_sigma` and :func:`draw_map` draw.
``python -m biped_sim.app.mfpt_figures`` prints the survival table of the README.
"""
from __future__ import annotations

import math
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Sequence

import numpy as np

from biped_sim.model.batch import first_passage
from biped_sim.model.noise import Noise
from biped_sim.model.params import WalkerParams
from biped_sim.model.plants import midstance_speed
from biped_sim.theory.closed_form import (a1 as a1_of, feasible_a_range, fixed_points,
                                          stride_map_slope)
from biped_sim.theory.mfpt import markov_mfpt, monte_carlo_estimate

#: MFPTs above this are beyond the chain in double precision (module docstring)
CEILING = 1e10
#: the gains of the sigma figure (all below the flip a1 = 119.709 at c = -5.5: stable)
SIGMA_GAINS = (100.0, 110.0, 117.0, 119.0)
#: sigma_p of the Monte Carlo points at a = 117 (MFPT from ~3000 down to ~4 steps)
MC_SIGMAS = (0.015, 0.02, 0.03, 0.05, 0.1, 0.2)
MC_WALKS, MC_SEED, MC_MAX_STEPS = 4000, 1, 200_000
#: sigma_p of the chain curves: log-spaced, and the Monte Carlo points' (a = 117 spans an MFPT
#: of ~2 to ~2e9 over them)
SIGMAS = tuple(sorted(set(float(v) for v in np.geomspace(0.006, 0.5, 21).round(5))
                      | set(MC_SIGMAS)))
#: cells of the chain: the curves, the map (error budgets in the module docstring)
CURVE_CELLS, MAP_CELLS = 1000, 300
#: the map: sigma_p and its (a, c) grid
MAP_SIGMA = 0.03
MAP_A = tuple(float(v) for v in np.linspace(80.0, 130.0, 81))
MAP_C = tuple(float(v) for v in np.linspace(-7.5, -3.5, 65))
#: processes for the chains of a figure
WORKERS = min(2, os.cpu_count() or 1)
#: codes of the map's ``status``
STABLE, UNSTABLE, CANNOT_WALK = 0, 1, 2


def params_at(a: float, c: float = -5.5, plant: str = "linear") -> WalkerParams:
    """The paper's walker (beta = 0.4 rad, m_H = 10 kg, l = 1 m) at (a, c), exact law."""
    return WalkerParams(impulse_gain_a=float(a), impulse_offset_c=float(c), torque_law="exact",
                        plant=plant)


def period1(params: WalkerParams) -> dict[str, Any]:
    """The period-1 fixed point x01 (14), its multiplier lambda01 = f1'(x01) (18), its margin to
    the midstance limit ``-x_crit - x01`` (16), its push-off p01 = a x01^2 + c (6), and its
    status: :data:`STABLE`, :data:`UNSTABLE` (|lambda01| >= 1, walkable) or
    :data:`CANNOT_WALK` (x01 >= -x_crit, stable or not)."""
    x01 = fixed_points(params)[0]
    lam = stride_map_slope(x01, params)
    xc = midstance_speed(params.plant, params.strike_angle)
    status = CANNOT_WALK if x01 >= -xc else (UNSTABLE if abs(lam) >= 1.0 else STABLE)
    return dict(x01=x01, lambda01=lam, margin=-xc - x01, x_crit=xc, status=status,
                p01=params.impulse_gain_a * x01 * x01 + params.impulse_offset_c)


def basin_low_end(params: WalkerParams) -> float:
    """``x_L``, the left root of ``f1(x) = -x_crit`` (13): the lowest start whose mean next
    start is still walkable (f1 is a parabola opening upwards, x01 lies between its roots)."""
    S, a, c = params.impulse_scale, params.impulse_gain_a, params.impulse_offset_c
    cb = math.cos(params.strike_angle)
    xc = midstance_speed(params.plant, params.strike_angle)
    return (-cb - math.sqrt(cb * cb - 4.0 * S * a * (S * c + xc))) / (2.0 * S * a)


def chain(params: WalkerParams, sigma_p: float, cells: int = CURVE_CELLS) -> dict[str, Any]:
    """:func:`markov_mfpt` from x01 on the basin grid (module docstring), with ``mfpt``: the
    MFPT in steps, ``inf`` beyond :data:`CEILING` (and ``resolved`` False there)."""
    x01 = fixed_points(params)[0]
    lo = basin_low_end(params) - 10.0 * params.impulse_scale * sigma_p
    out = markov_mfpt(params, sigma_p, x01, cells=cells, lo=lo)
    m = out["mfpt_markov"]
    ok = (math.isfinite(m) and 0.0 < m <= CEILING and 1.0 - out["lambda2"] >= 1.0 / CEILING
          and out["mass_below_grid"] < 1e-9)
    out.update(mfpt=m if ok else math.inf, resolved=ok)
    return out


def _chain_task(task: tuple[float, float, float, int]) -> dict[str, Any]:
    a, c, sigma_p, cells = task
    return chain(params_at(a, c), sigma_p, cells)


def chains(tasks: Sequence[tuple[float, float, float, int]], workers: int = WORKERS
           ) -> list[dict[str, Any]]:
    """:func:`chain` of each ``(a, c, sigma_p, cells)``, in order, on ``workers`` spawned
    processes with single-threaded BLAS (module docstring); in this process if ``workers``
    is 1 or the tasks are few."""
    if workers <= 1 or len(tasks) < 8 * workers:
        return [_chain_task(t) for t in tasks]
    one = dict(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    saved = {k: os.environ.get(k) for k in one}
    os.environ.update(one)                     # read by the workers as they start
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:
            return list(ex.map(_chain_task, tasks, chunksize=max(1, len(tasks) // (16 * workers))))
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def sigma_curves(gains: Sequence[float] = SIGMA_GAINS, sigmas: Sequence[float] = SIGMAS, *,
                 c: float = -5.5, cells: int = CURVE_CELLS, workers: int = WORKERS
                 ) -> dict[str, Any]:
    """MFPT (and ``1/(1 - lambda_2)``) against sigma_p for each gain: the chain curves."""
    t0 = time.monotonic()
    fps = [period1(params_at(a, c)) for a in gains]
    bad = [a for a, fp in zip(gains, fps) if fp["status"] != STABLE]
    if bad:
        raise ValueError(f"a = {bad}, c = {c:g}: no stable walkable period-1 fixed point")
    runs = chains([(a, c, s, cells) for a in gains for s in sigmas], workers)
    rows = []
    for i, (a, fp) in enumerate(zip(gains, fps)):
        mine = runs[i * len(sigmas):(i + 1) * len(sigmas)]
        rows.append(dict(fp, a=float(a), mfpt=np.array([r["mfpt"] for r in mine]),
                         lambda2=np.array([r["lambda2"] for r in mine]),
                         mfpt_lambda2=np.array([r["mfpt_lambda2"] if r["resolved"] else math.inf
                                                for r in mine])))
    return dict(c=c, cells=cells, sigmas=np.asarray(sigmas, dtype=float), rows=rows,
                seconds=time.monotonic() - t0)


def monte_carlo_points(a: float = 117.0, sigmas: Sequence[float] = MC_SIGMAS, *, c: float = -5.5,
                       walks: int = MC_WALKS, seed: int = MC_SEED,
                       max_steps: int = MC_MAX_STEPS) -> list[dict[str, Any]]:
    """Monte Carlo MFPTs from x01 with 95 % intervals: the batched walker (exactly the hybrid
    walker on the linear plant under the exact law with impulse noise), seed ``seed``."""
    p = params_at(a, c)
    x01 = fixed_points(p)[0]
    out = []
    for s in sigmas:
        t0 = time.monotonic()
        steps, fell = first_passage(p, Noise(impulse=float(s), seed=seed), walks, max_steps, x01)
        est = monte_carlo_estimate(steps, fell)
        out.append(dict(est, sigma=float(s), seconds=time.monotonic() - t0))
    return out


def map_status(a_vals: Sequence[float], c_vals: Sequence[float]) -> np.ndarray:
    """:func:`period1`'s status at ``(a_vals[j], c_vals[i])``, shape (len(c), len(a))."""
    return np.array([[period1(params_at(a, c))["status"] for a in a_vals] for c in c_vals])


def mfpt_map(a_vals: Sequence[float] = MAP_A, c_vals: Sequence[float] = MAP_C, *,
             sigma_p: float = MAP_SIGMA, cells: int = MAP_CELLS, workers: int = WORKERS
             ) -> dict[str, Any]:
    """The chain's MFPT over (a, c) at ``sigma_p``: ``mfpt[i, j]`` at ``(a_vals[j], c_vals[i])``
    (``inf`` beyond :data:`CEILING`, NaN without a stable walkable fixed point) and ``status``
    (:func:`map_status`); with the flip curve a1(c) (19) and the walkable limit a_p1(c) (16)."""
    t0 = time.monotonic()
    a_vals, c_vals = np.asarray(a_vals, dtype=float), np.asarray(c_vals, dtype=float)
    status = map_status(a_vals, c_vals)
    mfpt = np.full(status.shape, math.nan)
    where = np.argwhere(status == STABLE)
    runs = chains([(a_vals[j], c_vals[i], sigma_p, cells) for i, j in where], workers)
    for (i, j), r in zip(where, runs):
        mfpt[i, j] = r["mfpt"]
    edges = [params_at(a_vals[0], c) for c in c_vals]
    return dict(a=a_vals, c=c_vals, sigma_p=sigma_p, cells=cells, mfpt=mfpt, status=status,
                a1=np.array([a1_of(p) for p in edges]),
                a_walkable=np.array([feasible_a_range(p)[0] for p in edges]),
                paper=chain(params_at(117.0, -5.5), sigma_p, cells)["mfpt"],
                seconds=time.monotonic() - t0)


def sigma_at(params: WalkerParams, target: float, lo: float = 0.004, hi: float = 2.0, *,
             cells: int = CURVE_CELLS) -> float:
    """The sigma_p at which the chain's MFPT falls to ``target`` steps (brentq in log sigma;
    the MFPT decreases in sigma_p). ``lo``, ``hi`` must bracket it."""
    from scipy.optimize import brentq

    def g(log_s: float) -> float:
        m = chain(params, math.exp(log_s), cells)["mfpt"]
        return (math.log(m) if math.isfinite(m) else math.log(CEILING) + 50.0) - math.log(target)
    return math.exp(brentq(g, math.log(lo), math.log(hi), xtol=1e-5))


def survival_rows(gains: Sequence[float] = (100.0, 110.0, 117.0, 119.0),
                  sigmas: Sequence[float] = (0.01, 0.02, 0.03, 0.05, 0.1), *, c: float = -5.5,
                  cells: int = 2000) -> list[dict[str, Any]]:
    """What the gait survives, per gain: its fixed point, the MFPT at each sigma_p, the sigma_p
    at which the MFPT falls to 1000 and to 100 steps, and those as fractions of |p01|."""
    out = []
    for a in gains:
        p = params_at(a, c)
        fp = period1(p)
        row = dict(fp, a=float(a), mfpt={s: chain(p, s, cells)["mfpt"] for s in sigmas})
        for n in (1000, 100):
            row[f"sigma_{n}"] = s = sigma_at(p, float(n), cells=cells)
            row[f"fraction_{n}"] = s / abs(fp["p01"])
        out.append(row)
    return out


def _figure(w: float, h: float):
    from matplotlib.figure import Figure
    return Figure(figsize=(w, h), constrained_layout=True)


def draw_sigma(curves: dict[str, Any], mc: list[dict[str, Any]], out: str) -> None:
    """``fig_mfpt_sigma.png`` from :func:`sigma_curves` and :func:`monte_carlo_points`."""
    fig = _figure(9.0, 7.4)
    ax = fig.add_subplot(1, 1, 1)
    s = curves["sigmas"]
    colours = dict(zip(SIGMA_GAINS, ("tab:green", "tab:blue", "tab:red", "tab:purple")))
    paper = None
    for r in curves["rows"]:
        ok = np.isfinite(r["mfpt"])
        is_paper = r["a"] == 117.0
        paper = r if is_paper else paper
        ax.loglog(s[ok], r["mfpt"][ok], "-o", ms=3 if is_paper else 2, lw=2.8 if is_paper else 1.2,
                  color=colours.get(r["a"], "0.3"), zorder=3 if is_paper else 2,
                  label=(f"a = {r['a']:g}{' (the paper)' if is_paper else ''}: "
                         rf"$\lambda_{{01}}$ = {r['lambda01']:.3f}, margin $-\beta/2 - x_{{01}}$ = "
                         f"{r['margin']:.4f}, |p01| = {abs(r['p01']):.3f}"))
    if paper is not None:
        ok = np.isfinite(paper["mfpt_lambda2"])
        ax.loglog(s[ok], paper["mfpt_lambda2"][ok], "--", color="k", lw=0.9, zorder=3,
                  label=r"a = 117: $1/(1-\lambda_2)$ of the chain (quasi-stationary escape time)")
    sig = np.array([m["sigma"] for m in mc])
    est = np.array([m["mfpt_monte_carlo"] for m in mc])
    ci = np.array([m["mfpt_ci"] for m in mc])
    ax.errorbar(sig, est, yerr=[est - ci[:, 0], ci[:, 1] - est], fmt="ks", ms=6, mfc="none",
                capsize=3, zorder=4, label=f"a = 117: Monte Carlo, {mc[0]['walks']} walks "
                f"(batched walker, seed {MC_SEED}), 95 % interval")
    for n in (100, 1000):
        ax.axhline(n, color="0.5", lw=0.8, ls=":")
        ax.annotate(f"{n} steps", (s[-1], n), ha="right", va="bottom", fontsize=7, color="0.4")
    ax.axhspan(CEILING, CEILING * 30, color="0.85", lw=0)
    ax.annotate("above 1e10 steps: not resolved in double precision", (s[-1], CEILING * 2),
                ha="right", fontsize=7, color="0.3")
    ax.set_ylim(1.0, CEILING * 30)
    ax.set_xlim(s[0] * 0.95, s[-1] * 1.05)
    ax.set_xlabel(r"push-off noise $\sigma_p$: the plant applies $p_k + \sigma_p \xi_k$, "
                  r"$\xi_k \sim N(0, 1)$ (the paper's impulse units, $p = P\,\sqrt{l/g}$)")
    ax.set_ylabel("mean first-passage time: steps walked from x01 before a fall")
    if paper is not None:
        p01 = abs(paper["p01"])
        top = ax.secondary_xaxis("top", functions=(lambda v: 100.0 * v / p01,
                                                   lambda v: v * p01 / 100.0))
        top.set_xlabel(rf"$\sigma_p$ as % of the paper's nominal |p01| = {p01:.4f} (a = 117)",
                       fontsize=8)
    ax.grid(True, which="major", color="0.9", lw=0.6)
    fig.legend(loc="outside lower center", fontsize=7.5, ncol=1, frameon=False)
    ax.set_title("Metastable walking: mean first-passage time (Byl & Tedrake 2009) of the noisy "
                 f"stride map (13),\nexact law, linear plant, c = {curves['c']:g}, beta = 0.4 rad "
                 f"(flip at a1 = 119.71, (18)-(19)); lines: Markov chain, {curves['cells']} cells",
                 fontsize=9)
    fig.savefig(out, dpi=120)


def mfpt_sigma_figure(out: str) -> None:
    """Compute and draw ``fig_mfpt_sigma.png``."""
    draw_sigma(sigma_curves(), monte_carlo_points(), out)


def draw_map(m: dict[str, Any], out: str) -> None:
    """``fig_mfpt_map.png`` from :func:`mfpt_map`."""
    import matplotlib
    from matplotlib.colors import ListedColormap, LogNorm
    from matplotlib.patches import Patch
    fig = _figure(9.0, 6.4)
    ax = fig.add_subplot(1, 1, 1)
    a, c = m["a"], m["c"]
    v = np.where(np.isinf(m["mfpt"]), CEILING * 10.0, m["mfpt"])   # beyond: the "over" colour
    mesh = ax.pcolormesh(a, c, v, shading="nearest", norm=LogNorm(vmin=1.0, vmax=CEILING),
                         cmap=matplotlib.colormaps["viridis"].with_extremes(over="white"))
    fig.colorbar(mesh, ax=ax, extend="max", label="MFPT [steps], log colour (white: beyond 1e10)")
    grey = np.where(m["status"] == STABLE, np.nan, m["status"].astype(float))
    ax.pcolormesh(a, c, grey, shading="nearest", vmin=UNSTABLE, vmax=CANNOT_WALK,
                  cmap=ListedColormap(["0.72", "0.45"]))
    cs = ax.contour(a, c, np.log10(v), levels=[2, 3, 6], colors="k", linewidths=0.7)
    ax.clabel(cs, fmt={2: "100", 3: "1000", 6: "1e6"}, fontsize=7)
    ax.plot(m["a1"], c, "--", color="tab:red", lw=1.2,
            label=r"flip $a_1(c)$ (19): $\lambda_{01} = -1$")
    ax.plot(m["a_walkable"], c, ":", color="k", lw=1.5,
            label=r"$x_{01} = -\beta/2$ (16): walkable to its left")
    ax.plot([117.0], [-5.5], "r*", ms=14, mec="k",
            label=f"the paper, (117, -5.5): MFPT = {m['paper']:.4g} steps")
    handles, _ = ax.get_legend_handles_labels()
    handles += [Patch(color="0.72", label=r"no stable fixed point: $|\lambda_{01}| \geq 1$ (18)"),
                Patch(color="0.45", label=r"the fixed point cannot pass midstance, "
                      r"$x_{01} \geq -\beta/2$ (16)"),
                Patch(facecolor="white", edgecolor="k",
                      label="MFPT > 1e10 steps (beyond double precision)")]
    ax.legend(handles=handles, fontsize=7, loc="lower left", framealpha=0.9)
    da, dc = a[1] - a[0], c[1] - c[0]
    ax.set_xlim(a[0] - da / 2, a[-1] + da / 2)
    ax.set_ylim(c[0] - dc / 2, c[-1] + dc / 2)
    ax.set_xlabel("impulse gain a")
    ax.set_ylabel("impulse offset c")
    ax.set_title(rf"MFPT of the period-1 gait over (a, c) at $\sigma_p$ = {m['sigma_p']:g} "
                 f"(p units): Markov chain of (13), {m['cells']} cells,\nexact law, linear plant, "
                 f"beta = 0.4 rad, {a.size} x {c.size} grid; contours at 100, 1000 and 1e6 steps",
                 fontsize=9)
    fig.savefig(out, dpi=120)


def mfpt_map_figure(out: str) -> None:
    """Compute and draw ``fig_mfpt_map.png``."""
    draw_map(mfpt_map(), out)


def main() -> None:
    """Print the survival table (README, "What the paper's gait survives")."""
    t0 = time.monotonic()
    rows = survival_rows()
    sig = list(rows[0]["mfpt"])
    print("a | lambda01 | x01 | margin | p01 | " + " | ".join(f"MFPT@{s:g}" for s in sig)
          + " | sigma(1000) | /|p01| | sigma(100) | /|p01|")
    for r in rows:
        print(f"{r['a']:g} | {r['lambda01']:.4f} | {r['x01']:.4f} | {r['margin']:.4f} | "
              f"{r['p01']:.4f} | " + " | ".join(f"{r['mfpt'][s]:.4g}" for s in sig)
              + f" | {r['sigma_1000']:.4f} | {100 * r['fraction_1000']:.2f} % | "
              f"{r['sigma_100']:.4f} | {100 * r['fraction_100']:.2f} %")
    print(f"({time.monotonic() - t0:.1f} s)")


if __name__ == "__main__":
    main()
