"""Basins of attraction of the paper's gait (issue 13): of the stride map (13), and of the full
hybrid walker on grids of start states.

**The stride map.** ``f1(x) = cos(beta) x + S (a x^2 + c)``, ``S = sin(beta)/(l m_H)`` (13), is a
parabola opening upwards; its fixed points (14) are ``x01 < 0 < x02``. A step from
``(beta/2, x, -beta/2, .)`` is walkable iff ``x < -x_crit`` (the plant's midstance speed,
:func:`biped_sim.model.plants.midstance_speed`; (16) ``2x + beta < 0`` on the linear plant), and
under the ``exact`` law every plant walks (13) with its own ``x_crit``. So the set of step
starts whose walk goes on for ever and converges is

    B = (x_L, -x_crit),   f1(x_L) = -x_crit,  x_L < x01 on the decreasing branch of f1,

whenever the attractor (x01 when ``|lambda01| < 1`` (18), else the period-2 orbit (22) when it is
stable and walkable) lies in B and B is invariant, ``f1(B) ⊂ B``: a start above ``-x_crit``
cannot take its first step; one below ``x_L`` takes it and lands above ``-x_crit``; inside, a
map of an interval into itself without period-2 points (``a < a1`` (19)) sends every orbit to
its fixed point. Ignoring the midstance boundary, the basin of the map alone is
``(x02', x02)``: the unstable fixed point x02 and its other preimage ``f1(x02') = x02``.
The lower ends ``x_L`` and ``x02'`` are roots found by :func:`scipy.optimize.brentq` to 1e-14
(:func:`left_preimage`); the interval is checked against a dense grid of starts iterated with
numpy (:func:`stride_map_grid`).

**The full walker.** :func:`walk_cells` walks every start of a grid with the hybrid walker
(:func:`biped_sim.model.hybrid.walk`; the torque and impulse laws are arguments, as in
:mod:`biped_sim.theory.floquet`) and labels it ``CONVERGED`` (within ``tol`` of the stable
fixed point of the return map, max-norm over the four components, within ``steps`` steps),
``FELL`` (a step that cannot be walked, ``WalkResult.fell``) or ``OTHER`` (still walking after
``steps`` steps, elsewhere: another attractor). Two planes of starts (:func:`plane_starts`):

- ``rates``: ``(theta_dot0, gamma_dot0)`` about the fixed point's, with ``theta0 = beta/2``,
  ``gamma0 = -beta/2`` (the nominal angles of ``A_k``);
- ``offsets``: ``theta0 = beta/2 + d`` against ``theta_dot0``, with ``gamma0 = -beta/2`` and
  ``gamma_dot0 = cos(beta) theta_dot0``. That is the set every strike of the fixed guard maps
  into: (2) gives ``gamma0+ = theta- = -beta/2`` and (4) ``gamma_dot0+ = cos(beta) theta_dot0+``,
  while ``theta0+ = gamma-`` is where a law that misses ``+beta/2`` shows (the paper's law's
  multiplier -17.17 lies in that direction).

**Tolerance and steps.** Near x01, ``f1(x01 + e) - x01 = lambda01 e + a S e^2``, so every
``|e| <= r_c = (1 - |lambda01|)/(a S)`` is mapped closer (by ``|lambda01| + a S |e| < 1``): a
walk inside ``r_c`` of a stable fixed point converges. ``TOL`` (1e-3) is a fifth of ``r_c`` at
the paper's a = 117 (``r_c = 0.00499``), so a walk of a stable gait is counted as converged at
the first step it comes within ``TOL`` (and stops there). The default step cap is
:func:`default_steps`: twice the ``N`` with ``rho^N d0 = TOL`` (``rho`` the largest |multiplier|,
``d0`` the farthest start of the grid), 262 steps at a = 117 for ``d0 = 0.02``.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Callable, Optional

import numpy as np

from biped_sim.model.hybrid import ImpulseLaw, TorqueLaw, initial_state, walk
from biped_sim.model.params import WalkerParams
from biped_sim.model.plants import midstance_speed, stance_potential
from biped_sim.theory.closed_form import (a1, fixed_points, period2_points, stride_map,
                                          stride_map_slope)

#: cell labels
CONVERGED, FELL, OTHER = 0, 1, 2
LABELS = ("converged", "fell", "other")
#: capture radius (max-norm over theta, theta_dot, gamma, gamma_dot; rad, rad/t_n)
TOL = 1e-3
#: default cells per axis of a plane, by plant (under the exact law a step of the nonlinear
#: plant costs ~0.6 ms, of the linear one ~50 us, measured on this 2-core machine)
GRID = {"linear": 31, "cubic": 11, "nonlinear": 11}
#: half-widths of the planes: theta_dot0 and gamma_dot0 (rad/t_n), the theta0 offset d (rad)
SPAN_RATE = 0.02
SPAN_OFFSET = 0.02
#: bounds of the default step cap; the cap where the fixed point is unstable (nothing converges:
#: the paper's law falls by step 20 from every start of the default planes)
MIN_STEPS, MAX_STEPS, UNSTABLE_STEPS = 50, 5000, 200
#: the cap is this many times the linearised steps from the farthest start to TOL
STEPS_MARGIN = 2
#: steps walked between two looks at the distance to the fixed point
CHUNK = 25
#: the stride map's cross-check grid: points, and the margin beyond each end of the interval
#: in units of its width
STRIDE_POINTS = 4001
STRIDE_WINDOW = 1.0
#: tolerance of the roots of the interval's ends
XTOL = 1e-14


# -- the stride map (13) ----------------------------------------------------------------------

def left_preimage(target: float, params: WalkerParams) -> float:
    """The x left of the vertex ``x_v = -cos(beta)/(2 a S)`` of (13) with ``f1(x) = target``
    (brentq to 1e-14); NaN if ``target`` is below the vertex value ``f1(x_v)``."""
    from scipy.optimize import brentq
    a, S = params.impulse_gain_a, params.impulse_scale
    xv = -math.cos(params.strike_angle) / (2.0 * a * S)

    def g(x: float) -> float:
        return stride_map(x, params) - target

    if g(xv) > 0.0:
        return math.nan
    width = 1.0
    while g(xv - width) <= 0.0:
        width *= 2.0
    return brentq(g, xv - width, xv, xtol=XTOL, rtol=4 * np.finfo(float).eps)


@dataclass
class StrideBasin:
    """The basin of the stride map (13) in x0 (module docstring); NaN ends where it is empty."""

    lo: float                  # x_L: f1(x_L) = -x_crit (open end)
    hi: float                  # -x_crit (open end)
    lo_bound: str
    hi_bound: str
    attractor: str             # "period-1", "period-2" or "none"
    attractor_points: list
    multiplier: float          # of the attractor: f1'(x01), or f1'(x03) f1'(x04) (20)
    x01: float
    x02: float
    x_crit: float
    free_lo: float             # x02': f1(x02') = x02, the map's own basin without midstance
    free_hi: float             # x02
    capture_radius: float      # r_c = (1 - |lambda01|)/(a S) (module docstring); NaN off period 1
    invariant: bool
    note: str

    @property
    def empty(self) -> bool:
        return not self.lo < self.hi

    def to_json(self) -> dict:
        return dict(asdict(self), empty=self.empty)


def _attractor(params: WalkerParams, xc: float) -> tuple[str, list, float]:
    """The attracting walkable orbit of (13): period 1 (18), else period 2 (20)-(22)."""
    x01 = fixed_points(params)[0]
    lam = stride_map_slope(x01, params)
    if abs(lam) < 1.0:
        return ("period-1", [x01], lam) if x01 < -xc else ("none", [], lam)
    x03, x04 = period2_points(params)
    if math.isfinite(x03):
        lam2 = stride_map_slope(x03, params) * stride_map_slope(x04, params)
        if abs(lam2) < 1.0 and max(x03, x04) < -xc:
            return "period-2", [x03, x04], lam2
        return "none", [], lam2
    return "none", [], lam


def stride_map_basin(params: WalkerParams) -> StrideBasin:
    """The interval of step starts x0 that walk for ever under (13) and converge to its
    attractor, with what bounds each end (module docstring). ``params.plant`` sets ``x_crit``."""
    beta, a, S = params.strike_angle, params.impulse_gain_a, params.impulse_scale
    xc = midstance_speed(params.plant, beta)
    x01, x02 = fixed_points(params)
    lam01 = stride_map_slope(x01, params)
    kind, points, lam = _attractor(params, xc)
    free_lo = left_preimage(x02, params)
    lo = left_preimage(-xc, params)
    xv = -math.cos(beta) / (2.0 * a * S)
    f_min = stride_map(xv if lo < xv < -xc else -xc, params)
    invariant = bool(math.isfinite(lo) and f_min > lo and stride_map(-xc, params) < -xc)
    hi_bound = "the midstance boundary -x_crit (a start at or above it falls back, (16))"
    lo_bound = ("the preimage of -x_crit: f1(x_L) = -x_crit (a start below it lands above "
                "-x_crit)")
    note = (f"attractor {kind}" + (f" (a > a1 = {a1(params):.6g}: x01 is unstable)"
                                   if abs(lam01) >= 1.0 else ""))
    r_c = (1.0 - abs(lam01)) / (a * S) if kind == "period-1" else math.nan
    if kind == "period-2":
        note += "; x01 and its preimages (a countable set) stay out"
    if kind == "none" or not invariant:
        why = ("no attracting orbit of (13) passes midstance at every step" if kind == "none"
               else "(x_L, -x_crit) is not mapped into itself: the basin is no interval")
        return StrideBasin(math.nan, math.nan, "-", "-", kind, points, lam, x01, x02, xc, free_lo,
                           x02, r_c, invariant, f"{note}; {why}")
    return StrideBasin(lo, -xc, lo_bound, hi_bound, kind, points, lam, x01, x02, xc, free_lo, x02,
                       r_c, invariant, note)


def default_steps(rho: float, d0: float, tol: float = TOL) -> int:
    """The step cap: ``STEPS_MARGIN`` times the N with ``rho^N d0 = tol`` (the linearised approach
    at the largest |multiplier| ``rho``), in [MIN_STEPS, MAX_STEPS]; UNSTABLE_STEPS if rho >= 1."""
    if not rho < 1.0:
        return UNSTABLE_STEPS
    if d0 <= tol:
        return MIN_STEPS
    n = math.log(tol / d0) / math.log(max(rho, 1e-300))
    return int(min(max(STEPS_MARGIN * math.ceil(n), MIN_STEPS), MAX_STEPS))


def stride_map_grid(params: WalkerParams, basin: StrideBasin, *, points: int = STRIDE_POINTS,
                    tol: float = TOL, steps: Optional[int] = None) -> dict:
    """Cross-check of :func:`stride_map_basin`: ``points`` starts on a window around the interval
    (``STRIDE_WINDOW`` of its width on each side) iterated with numpy; a start converges when it
    walks every step (``x < -x_crit``) and ends within ``tol`` of the attractor."""
    lo, hi = (basin.lo, basin.hi) if not basin.empty else (basin.x01 - 0.02, -basin.x_crit)
    w = STRIDE_WINDOW * (hi - lo)
    xs = np.linspace(lo - w, hi + w, points)
    rho = abs(basin.multiplier) ** (0.5 if basin.attractor == "period-2" else 1.0)
    n = steps if steps is not None else default_steps(rho, float(np.max(np.abs(xs - basin.x01))),
                                                      tol)
    v = xs.copy()
    alive = v < -basin.x_crit
    for _ in range(n):                                   # (13) on every start at once
        v = np.where(alive, stride_map(v, params), v)
        alive &= v < -basin.x_crit
    target = np.array(basin.attractor_points or [math.nan])
    dist = np.min(np.abs(v[:, None] - target[None, :]), axis=1)
    conv = alive & (dist < tol)
    spacing = float(xs[1] - xs[0])
    idx = np.flatnonzero(conv)
    runs = int(np.count_nonzero(np.diff(np.concatenate(([0], conv.astype(int), [0]))) == 1))
    g_lo = float(xs[idx[0]]) if idx.size else None
    g_hi = float(xs[idx[-1]]) if idx.size else None
    # one run of converged starts; period 2: x01's preimages leave slowly, gaps inside allowed
    one_run = runs == 1 or basin.attractor == "period-2"
    agrees = (bool(idx.size and one_run and abs(g_lo - basin.lo) <= spacing
                   and abs(g_hi - basin.hi) <= spacing) if not basin.empty else not idx.size)
    return dict(points=points, window=[float(xs[0]), float(xs[-1])], spacing=spacing, steps=n,
                converged_lo=g_lo, converged_hi=g_hi, runs=runs, agrees=agrees,
                fraction=float(conv.mean()))


# -- the full walker on a grid of starts ------------------------------------------------------

def walk_cell(params: WalkerParams, torque_law: TorqueLaw, impulse_law: ImpulseLaw,
              start: np.ndarray, target: Optional[np.ndarray], steps: int, tol: float,
              stable: bool) -> tuple[int, int]:
    """(label, step) of one start: the step it came within ``tol`` of a stable fixed point
    ``target`` (CONVERGED: the walk stops there), the step it fell at (FELL), or ``steps``
    (OTHER: still walking elsewhere; also a walk that stays near an unstable fixed point, which
    it leaves with the round-off: its converging starts are a set of measure zero)."""
    s = np.asarray(start, dtype=float)
    k = 0
    while k < steps:
        r = walk(params, torque_law, impulse_law, min(CHUNK, steps - k), start=s)
        if stable and target is not None:
            hit = np.flatnonzero(np.max(np.abs(r.start - target), axis=1) < tol)
            if hit.size:
                return CONVERGED, k + int(hit[0])
        if r.fell:
            return FELL, k + int(r.fall_step)
        k += r.steps_walked
        s = r.start[-1]
    return OTHER, steps


def walk_cells(params: WalkerParams, torque_law: TorqueLaw, impulse_law: ImpulseLaw,
               starts: np.ndarray, target: Optional[np.ndarray], steps: int, *,
               tol: float = TOL, stable: bool = True,
               progress: Optional[Callable[[int], None]] = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`walk_cell` on every row of ``starts`` (shape (M, 4)): labels (M,) and steps (M,)."""
    starts = np.asarray(starts, dtype=float).reshape(-1, 4)
    labels = np.empty(len(starts), dtype=np.int8)
    when = np.empty(len(starts), dtype=np.int64)
    for i, s in enumerate(starts):
        labels[i], when[i] = walk_cell(params, torque_law, impulse_law, s, target, steps, tol,
                                       stable)
        if progress is not None:
            progress(i + 1)
    return labels, when


#: the planes of starts: (x axis, y axis) names
PLANES = {"rates": ("theta_dot0", "gamma_dot0"), "offsets": ("d", "theta_dot0")}


def plane_starts(params: WalkerParams, fixed_point: np.ndarray, plane: str, n: int, *,
                 span_rate: float = SPAN_RATE, span_offset: float = SPAN_OFFSET
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x values (n,), y values (n,), starts (n, n, 4) indexed [y, x]) of a plane (module
    docstring): ``rates`` about the fixed point's (theta_dot0, gamma_dot0) at theta0 = beta/2,
    gamma0 = -beta/2; ``offsets`` theta0 = beta/2 + d against theta_dot0, on the strike's set
    gamma0 = -beta/2, gamma_dot0 = cos(beta) theta_dot0 ((2), (4))."""
    beta = params.strike_angle
    rates = np.linspace(fixed_point[1] - span_rate, fixed_point[1] + span_rate, n)
    if plane == "rates":
        xs, ys = rates, np.linspace(fixed_point[3] - span_rate, fixed_point[3] + span_rate, n)
        X, Y = np.meshgrid(xs, ys)
        starts = np.stack([np.full_like(X, 0.5 * beta), X, np.full_like(X, -0.5 * beta), Y], -1)
    elif plane == "offsets":
        xs, ys = np.linspace(-span_offset, span_offset, n), rates
        X, Y = np.meshgrid(xs, ys)
        starts = np.stack([0.5 * beta + X, Y, np.full_like(X, -0.5 * beta),
                           math.cos(beta) * Y], -1)
    else:
        raise ValueError(f"plane={plane!r} is not accepted: one of {', '.join(PLANES)}")
    return xs, ys, starts


def line_starts(params: WalkerParams, x0s: np.ndarray) -> np.ndarray:
    """The paper's start states ``(beta/2, x0, -beta/2, cos(beta) x0)`` (:func:`initial_state`)
    for every x0: the line the stride map (13) lives on, shape (len(x0s), 4)."""
    return np.array([initial_state(params, float(x)) for x in x0s]).reshape(-1, 4)


def energy_x0(params: WalkerParams, theta0: np.ndarray, theta_dot0: np.ndarray) -> np.ndarray:
    """The paper's start ``(beta/2, x, ...)`` with the stance energy of ``(theta0, theta_dot0)``:
    ``x^2/2 + V(beta/2) = theta_dot0^2/2 + V(theta0)``, ``x < 0`` (V of
    :func:`biped_sim.model.plants.stance_potential`); NaN where the leg cannot reach beta/2.

    The stance leg does not feel the swing leg, and its energy is symmetric about midstance, so
    such a step strikes with ``theta_dot- = x``; under the ``exact`` law (swing leg at
    ``+beta/2``) the next start is ``f1(x)`` of (13) whatever the rest of the start state, and a
    start converges iff ``x`` lies in the stride map's interval."""
    beta = params.strike_angle
    v_half = stance_potential(params.plant, 0.5 * beta)
    th = np.asarray(theta0, dtype=float)
    v = np.array([stance_potential(params.plant, float(t)) for t in th.ravel()]).reshape(th.shape)
    sq = np.asarray(theta_dot0, dtype=float) ** 2 + 2.0 * (v - v_half)
    return -np.sqrt(np.where(sq >= 0.0, sq, np.nan))


def extent(labels: np.ndarray, axes: dict[str, np.ndarray]) -> Optional[dict[str, list]]:
    """[min, max] of each axis over the converged cells (``axes``: name -> values broadcast to
    the shape of ``labels``); None if none converged."""
    conv = labels == CONVERGED
    if not conv.any():
        return None
    return {name: [float(np.min(v[conv])), float(np.max(v[conv]))] for name, v in axes.items()}


def fractions(labels: np.ndarray) -> dict[str, float]:
    """Share of the cells with each label (``LABELS``)."""
    return {name: float(np.mean(labels == i)) for i, name in enumerate(LABELS)}
