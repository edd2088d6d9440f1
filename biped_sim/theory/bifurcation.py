"""Bifurcation analysis of the stride map (13) and of the simulated walker (the paper's Fig 8).

Pure maths on numpy and scipy; no matplotlib, no ROS (the figure is drawn by
:func:`biped_sim.app.plots.plot_bifurcation`). The torque and impulse laws of the simulated sweep
are passed in as arguments, as for :func:`biped_sim.model.hybrid.walk`.

Not to be confused with :func:`biped_sim.theory.closed_form.stride_map` ``(x, params)``, the map
(13) at the parameters' own ``a`` and ``c``: here :func:`stride_map_at` ``(x, params, param,
value)`` evaluates it with the swept coefficient set to ``value`` (an array over a sweep).

The swept parameter ``p`` is ``a`` (gain) or ``c`` (offset) of the impulse law (6)
``p = a (theta_dot^-)^2 + c``. Notation: ``S = sin(beta)/(l m_H)``, ``cb = cos(beta)``.

Stride map (13) and its conjugacy to ``z^2 + mu``
--------------------------------------------------
(13) is the quadratic ``f(x) = cb x + S (a x^2 + c)`` (``y = cb x`` plays no role). With
``w = S a x`` and ``z = w + cb/2``::

    z' = S a f(x) + cb/2 = cb w + w^2 + S^2 a c + cb/2
       = (w + cb/2)^2 - cb^2/4 + S^2 a c + cb/2 = z^2 + mu,
    mu(a, c) = S^2 a c + cb/2 - cb^2/4.

The conjugacy is affine (``S a != 0``), so multipliers of cycles are equal for ``f`` and
``z -> z^2 + mu``. The period-2^(n-1) cycle of ``z^2 + mu`` loses stability by a flip
(multiplier -1) at ``mu_1 = -3/4`` (fixed point ``z* = (1 - sqrt(1 - 4 mu))/2``, multiplier
``2 z* = -1``), ``mu_2 = -5/4`` (2-cycle: ``z^2 + z + mu + 1 = 0``, multiplier
``4 (mu + 1) = -1``), ``mu_3 = -1.3680989394...``, ``mu_4 = -1.3940461566...``, accumulating
at the Feigenbaum point ``mu_inf = -1.4011551890...`` with ratio ``delta = 4.6692016...``;
bounded orbits need ``mu >= -2`` (and ``mu <= 1/4`` for a fixed point at all). Hence::

    a_n = (mu_n - cb/2 + cb^2/4) / (S^2 c),     c_n = (mu_n - cb/2 + cb^2/4) / (S^2 a).

For ``n = 1``: ``a_1 = (cb^2 - 2 cb - 3) / (4 S^2 c) = (4 - (cb - 1)^2) / (-4 c S^2)``, the
paper's (19) (:func:`biped_sim.theory.closed_form.a1`). As ``c < 0``, ``mu`` falls as ``a`` grows; as
``a > 0``, ``mu`` falls as ``c`` becomes more negative: the cascade runs towards larger ``a``
and towards more negative ``c``.

:func:`period_doubling_points` finds the onsets numerically from the map itself (no use of
the conjugacy): the multiplier ``Lambda_N(p) = prod f'(x_i)`` of the ``N = 2^(n-1)``-cycle,
continued in ``p`` by Newton's method on ``f^N(x) - x``, is driven to ``-1`` by Brent's method;
the closed forms above are the test oracle.

Feasibility (MODEL.md "a step that cannot be walked")
-----------------------------------------------------
A step from ``(beta/2, x, -beta/2, .)`` passes midstance iff ``x < -x_crit``,
``x_crit = plants.midstance_speed(plant, beta)`` (``beta/2`` on the linear plant: the paper's
(16) ``2 x + beta < 0``). A map orbit whose kept points include ``x >= -x_crit`` is
*infeasible*: the walker it describes falls.

Lyapunov exponents
------------------
Map: ``L = (1/K) sum log|f'(x_k)|`` over the kept orbit, ``f'(x) = cb + 2 a S x`` (the slope
behind (18)); on a period-1 orbit it is ``log|lambda01|``.

Simulated walker: the mean of ``log|dx_{k+1}/dx_k|`` along the simulated orbit, with the
derivative of the return map in the ``x`` direction taken from the simulated strike states:
``x_{k+1} = cb v_k + S (a v_k^2 + c)`` by (3) and (6), ``v_k = theta_dot^-_k``, and stance energy
conservation (``v^2/2 + V(-beta/2) = x^2/2 + V(theta0)``, every plant) gives
``dv_k/dx_k = x_k / v_k``, so ``dx_{k+1}/dx_k = (cb + 2 a S v_k) x_k / v_k``. Under the
``exact`` law (and ``measured`` on the linear plant) the return map's multipliers are
``{lambda, 0, 0, 0}`` (README, item 6): the map is 1-D in ``x`` and this is the largest exponent.
Under the ``paper`` law the return map is genuinely 4-D and this is only the ``x``-direction
exponent (those walks fall within a few steps anyway).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np
from scipy.optimize import brentq

from biped_sim.model.params import WalkerParams
from biped_sim.model.plants import midstance_speed

PARAMS = {"a": "impulse_gain_a", "c": "impulse_offset_c"}

#: period-doubling values of z -> z^2 + mu (mu_1, mu_2 closed forms; mu_3, mu_4 and mu_inf the
#: standard values, e.g. Briggs 1991, Math. Comp. 57:435, and OEIS A006890 for delta)
MU_ONSETS = (-0.75, -1.25, -1.3680989394, -1.3940461566)
MU_INF = -1.4011551890
FEIGENBAUM_DELTA = 4.6692016091

TorqueLaw = Callable[[np.ndarray, WalkerParams], float]
ImpulseLaw = Callable[[float, WalkerParams], float]


def _field(param: str) -> str:
    try:
        return PARAMS[param]
    except KeyError:
        raise ValueError(f"param={param!r} is not accepted: one of a, c") from None


def _coeffs(params: WalkerParams, param: str, value):
    """(a, c) with the swept one replaced by ``value`` (scalar or array)."""
    _field(param)
    if param == "a":
        return value, params.impulse_offset_c
    return params.impulse_gain_a, value


# -- the map (13) and its closed forms -----------------------------------------------------------

def stride_map_at(x, params: WalkerParams, param: str, value):
    """The stride map (13) ``f(x) = cb x + S (a x^2 + c)`` with ``param`` set to ``value``.

    Parameters
    ----------
    x : float or ndarray
        ``x_k``, the stance-leg angular velocity at the start of step k [rad/t_n].
    params : WalkerParams
        ``beta``, ``S = impulse_scale`` and the coefficient that is not swept.
    param : {"a", "c"}
        The swept coefficient of the impulse law (6).
    value : float or ndarray
        Its value(s); arrays broadcast against ``x``.

    Returns
    -------
    float or ndarray
        ``x_{k+1}``.
    """
    a, c = _coeffs(params, param, value)
    return math.cos(params.strike_angle) * x + params.impulse_scale * (a * x * x + c)


def stride_map_slope_at(x, params: WalkerParams, param: str, value):
    """``f'(x) = cb + 2 a S x`` of :func:`stride_map_at` (the multiplier (18) at a fixed point)."""
    a, _ = _coeffs(params, param, value)
    return math.cos(params.strike_angle) + 2.0 * a * params.impulse_scale * x


def mu_of(params: WalkerParams, param: str, value):
    """``mu = S^2 a c + cb/2 - cb^2/4`` of the conjugate map ``z -> z^2 + mu`` (module docstring)."""
    a, c = _coeffs(params, param, value)
    cb = math.cos(params.strike_angle)
    return params.impulse_scale ** 2 * a * c + 0.5 * cb - 0.25 * cb * cb


def value_of_mu(mu: float, params: WalkerParams, param: str) -> float:
    """Inverse of :func:`mu_of` in the swept parameter: ``(mu - cb/2 + cb^2/4) / (S^2 c or S^2 a)``."""
    cb = math.cos(params.strike_angle)
    other = params.impulse_offset_c if param == "a" else params.impulse_gain_a
    _field(param)
    return (mu - 0.5 * cb + 0.25 * cb * cb) / (params.impulse_scale ** 2 * other)


def closed_form_onsets(params: WalkerParams, param: str) -> dict:
    """``{p1, p2, p3, p4, p_inf}`` (p = a or c) from the conjugacy; ``p1`` is (19) for p = a."""
    out = {f"{param}{n}": value_of_mu(mu, params, param) for n, mu in enumerate(MU_ONSETS, 1)}
    out[f"{param}_inf"] = value_of_mu(MU_INF, params, param)
    out[f"{param}_escape"] = value_of_mu(-2.0, params, param)
    return out


# -- iterating the map over a sweep --------------------------------------------------------------

def iterate_map(params: WalkerParams, param: str, values: np.ndarray, transient: int, keep: int,
                *, x0: Optional[float] = None, bound: float = 1e8) -> tuple[np.ndarray, np.ndarray]:
    """Iterate (13) from ``x0`` for every swept value at once; keep the last ``keep`` points.

    Returns ``(points, escape_step)``: ``points`` shape ``(n, keep)`` (NaN rows where the orbit
    escaped), ``escape_step[i]`` the first iterate with ``|x| > bound`` or non-finite (-1 if none).
    """
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    x = np.full(n, params.x0 if x0 is None else float(x0))
    esc = np.full(n, -1, dtype=int)
    pts = np.full((n, keep), np.nan)
    alive = np.ones(n, dtype=bool)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(1, transient + keep + 1):
            x = np.where(alive, stride_map_at(x, params, param, values), np.nan)
            bad = alive & ~(np.abs(x) <= bound)
            esc[bad] = k
            alive &= ~bad
            if k > transient:
                pts[:, k - transient - 1] = np.where(alive, x, np.nan)
    pts[~alive] = np.nan
    return pts, esc


def _converging(r: np.ndarray, scale: float) -> bool:
    """True if the residuals ``r_j`` shrink geometrically (log-linear fit, |corr| > 0.999)."""
    if r.size < 6 or not np.all(r > 0.0) or r[-1] > 1e-3 * scale:
        return False
    j = np.arange(r.size, dtype=float)
    lr = np.log(r)
    sj, sl = np.std(j), np.std(lr)
    if sl == 0.0:
        return False
    corr = float(np.mean((j - j.mean()) * (lr - lr.mean())) / (sj * sl))
    return corr < -0.999


def detect_period(points: np.ndarray, tol: float = 1e-6, max_period: Optional[int] = None
                  ) -> Optional[int]:
    """Smallest ``p`` whose residuals ``r_k = |x_{k+p} - x_k|`` over the kept points are all
    ``<= tol max(1, max|x|)``, or shrink geometrically in every phase ``k mod p`` (an orbit still
    converging to a p-cycle: near the cycle ``r_{k+p} = |Lambda_p| r_k``; e.g. a walk near
    ``lambda01 = -0.977`` after few transient steps, whose alternating approach would otherwise
    read as period 2, or the map at a = 120 where ``Lambda_2 = 0.99``); else None.

    Any ``p`` up to ``max_period`` (default ``len(points)//2``) is tried, so periodic windows
    (e.g. period 3) are found too; None means aperiodic at this tolerance (or converging too
    slowly to tell: near a flip the 2^n-cycle attracts slowly, hence the separate onset finder).
    """
    pts = np.asarray(points, dtype=float)
    if pts.size < 2 or not np.all(np.isfinite(pts)):
        return None
    m = pts.size // 2 if max_period is None else min(int(max_period), pts.size // 2)
    big = max(1.0, float(np.max(np.abs(pts))))
    for p in range(1, m + 1):
        r = np.abs(pts[p:] - pts[:-p])
        if float(np.max(r)) <= tol * big or all(_converging(r[i::p], big) for i in range(p)):
            return p
    return None


def map_lyapunov(points: np.ndarray, params: WalkerParams, param: str, value: float) -> float:
    """``(1/K) sum log|f'(x_k)|`` over the kept orbit (NaN if it escaped)."""
    pts = np.asarray(points, dtype=float)
    if pts.size == 0 or not np.all(np.isfinite(pts)):
        return math.nan
    d = np.abs(stride_map_slope_at(pts, params, param, value))
    return float(np.mean(np.log(np.maximum(d, 1e-300))))


def ranges_of(mask: Sequence[bool], values: np.ndarray) -> list[list[float]]:
    """Contiguous runs of True in ``mask`` as ``[first value, last value]`` pairs."""
    out, start = [], None
    for i, m in enumerate(list(mask) + [False]):
        if m and start is None:
            start = i
        elif not m and start is not None:
            out.append([float(values[start]), float(values[i - 1])])
            start = None
    return out


# -- period-doubling onsets, numerically ---------------------------------------------------------

def _cycle_multiplier(x: float, N: int, params: WalkerParams, param: str, p: float
                      ) -> tuple[float, float]:
    """``(f^N(x), (f^N)'(x))`` by the chain rule."""
    d = 1.0
    for _ in range(N):
        d *= stride_map_slope_at(x, params, param, p)
        x = stride_map_at(x, params, param, p)
    return x, d


def _polish_cycle(x: float, N: int, params: WalkerParams, param: str, p: float,
                  max_iter: int = 60) -> Optional[tuple[float, float]]:
    """Newton on ``f^N(x) - x = 0`` from ``x``; ``(x, Lambda_N)`` of a genuine N-cycle or None.

    Accepted only if it converges, ``Lambda_N < 1`` (the flip branch, not the ``Lambda > 1``
    branches such as the unstable N/2-cycle counted twice) and the minimal period is N.
    """
    for _ in range(max_iter):
        fx, d = _cycle_multiplier(x, N, params, param, p)
        g, dg = fx - x, d - 1.0
        if not (math.isfinite(g) and math.isfinite(dg)) or dg == 0.0:
            return None
        step = g / dg
        x -= step
        if not math.isfinite(x):
            return None
        if abs(step) <= 1e-15 * (1.0 + abs(x)):
            break
    fx, lam = _cycle_multiplier(x, N, params, param, p)
    if not (abs(fx - x) <= 1e-11 * (1.0 + abs(x)) and lam < 1.0):
        return None
    if N > 1:
        half, _ = _cycle_multiplier(x, N // 2, params, param, p)
        orbit = [x]
        for _ in range(N - 1):
            orbit.append(stride_map_at(orbit[-1], params, param, p))
        spread = max(orbit) - min(orbit)
        if not abs(half - x) > 1e-9 * (1.0 + spread):
            return None
    return x, lam


@dataclass
class Onset:
    """Flip of the ``period``-cycle (birth of the ``2 period``-cycle) at ``value``; ``x`` on the cycle."""

    index: int
    value: float
    period: int
    x: float


def period_doubling_points(params: WalkerParams, param: str, n_max: int = 6, *,
                           start: Optional[float] = None) -> list[Onset]:
    """Onsets ``p_1 < p_2 < ...`` (in cascade order) of period 2, 4, 8, ... of the map (13).

    Level ``n`` (``N = 2^(n-1)``): starting inside the window where the N-cycle attracts, the
    cycle is continued in ``p`` (Newton on ``f^N(x) - x``, step doubled while accepted, halved
    when Newton fails or lands on another branch) until its multiplier ``Lambda_N`` passes -1;
    then Brent's method on ``Lambda_N(p) + 1`` (xtol 1e-13 relative). The 2N-cycle's window is
    entered a little beyond the onset (a fraction 0.05 of the previous window: a guess only,
    checked by Newton and ``|Lambda_2N| < 1``, halved until it holds), by iterating the map from
    the unstable N-cycle point. Level 1 starts at ``start`` (default: the passive end ``a -> 0``
    or ``c -> 0``, where the fixed point attracts with multiplier close to ``cos beta``).
    Stops early (fewer onsets) if a level cannot be bracketed within the parameter table's range.
    """
    _field(param)
    direction = 1.0 if param == "a" else -1.0          # the cascade's direction (docstring)
    p0 = (1e-6 if param == "a" else -1e-6) if start is None else float(start)
    limit = 1.0e5 if param == "a" else -1.0e5
    x = _attracting_fixed_point(params, param, p0)
    if x is None:
        return []
    onsets: list[Onset] = []
    p, previous = p0, p0
    h, h_max = 1e-3 * max(1.0, abs(p0)), math.inf
    for n in range(1, n_max + 1):
        N = 2 ** (n - 1)
        flip = _continue_to_flip(x, N, params, param, p, h, h_max, direction, limit)
        if flip is None:
            return onsets
        known, p, q = flip
        onset = _flip_value(known, N, params, param, p, q)
        if onset is None:
            return onsets
        root, x_cycle = onset
        onsets.append(Onset(n, root, N, x_cycle))
        width = abs(root - previous)
        previous = root
        entered = _enter_doubled_window(root, x_cycle, N, width, direction, params, param)
        if entered is None:
            return onsets
        p, x, step = entered
        h, h_max = 0.25 * step, width
    return onsets


def _attracting_fixed_point(params: WalkerParams, param: str, p: float) -> Optional[float]:
    """``x`` on the fixed point of (13) at ``p`` (5000 iterates from ``params.x0``, then Newton),
    or None if the orbit escapes or the fixed point does not attract."""
    x = params.x0
    for _ in range(5000):
        x = stride_map_at(x, params, param, p)
        if not abs(x) < 1e8:
            return None
    r = _polish_cycle(x, 1, params, param, p)
    if r is None or not abs(r[1]) < 1.0:
        return None
    return r[0]


def _continue_to_flip(x: float, N: int, params: WalkerParams, param: str, p: float, h: float,
                      h_max: float, direction: float, limit: float
                      ) -> Optional[tuple[list[tuple[float, float]], float, float]]:
    """Continue the attracting N-cycle through ``(p, x)`` in ``direction`` (steps from ``h``,
    doubled up to ``h_max`` while accepted, halved on failure) until ``Lambda_N <= -1``.

    Returns ``(known, p, q)``: the ``(value, x)`` pairs met, the last value with
    ``Lambda_N > -1`` and the first with ``Lambda_N <= -1``; None past ``limit`` or when the
    step underflows.
    """
    known = [(p, x)]
    while True:
        q = p + direction * h
        if (q - limit) * direction > 0 or h < 1e-14 * max(1.0, abs(p)):
            return None
        r = _polish_cycle(x, N, params, param, q)
        if r is None:
            h *= 0.5
            continue
        if r[1] <= -1.0:
            known.append((q, r[0]))
            return known, p, q
        p, x = q, r[0]
        known.append((p, x))
        h = min(2.0 * h, h_max)


def _nearest(known: list[tuple[float, float]], t: float) -> float:
    """The ``x`` of the ``(value, x)`` pair whose value is nearest ``t``."""
    return min(known, key=lambda kv: abs(kv[0] - t))[1]


def _flip_value(known: list[tuple[float, float]], N: int, params: WalkerParams, param: str,
                p: float, q: float) -> Optional[tuple[float, float]]:
    """Brent's method on ``Lambda_N + 1`` between ``p`` and ``q``: ``(onset, x on the N-cycle
    there)``, or None if the cycle is lost (``known`` gains the points met)."""
    def lam_plus_one(t: float) -> float:
        rr = _polish_cycle(_nearest(known, t), N, params, param, t)
        if rr is None:
            raise ArithmeticError(f"lost the {N}-cycle at {param}={t!r}")
        known.append((t, rr[0]))
        return rr[1] + 1.0

    try:
        root = brentq(lam_plus_one, min(p, q), max(p, q), xtol=1e-13 * max(1.0, abs(p)),
                      rtol=4 * np.finfo(float).eps, maxiter=200)
    except (ArithmeticError, ValueError):
        return None
    rr = _polish_cycle(_nearest(known, root), N, params, param, root)
    if rr is None:
        return None
    return float(root), float(rr[0])


def _enter_doubled_window(root: float, x_cycle: float, N: int, width: float, direction: float,
                          params: WalkerParams, param: str
                          ) -> Optional[tuple[float, float, float]]:
    """A value just beyond the onset ``root`` where the 2N-cycle attracts: ``(value, x on the
    2N-cycle, step beyond root)``, trying steps ``0.05 width`` halved up to 30 times, or None."""
    step = 0.05 * width
    for _ in range(30):
        pn = root + direction * step
        xi = x_cycle + 1e-6 * (1.0 + abs(x_cycle))
        for _ in range(4000 + 200 * N):
            xi = stride_map_at(xi, params, param, pn)
        if math.isfinite(xi):
            cand = _polish_cycle(xi, 2 * N, params, param, pn)
            if cand is not None and abs(cand[1]) < 1.0:
                return pn, cand[0], step
        step *= 0.5
    return None


def feigenbaum_estimates(onsets: Sequence[float]) -> list[float]:
    """``delta_n = (p_n - p_{n-1}) / (p_{n+1} - p_n)`` for n = 2, 3, ... (-> 4.6692...)."""
    v = list(onsets)
    return [(v[i] - v[i - 1]) / (v[i + 1] - v[i]) for i in range(1, len(v) - 1)]


# -- the simulated walker ------------------------------------------------------------------------

def hybrid_lyapunov(result, start: int, stop: int) -> float:
    """Mean of ``log|(cb + 2 a S v_k) x_k / v_k|`` over steps ``start <= k < stop`` of a walk.

    ``x_k = result.start[k, 1]``, ``v_k = result.strike[k, 1]`` (module docstring).
    """
    q = result.params
    x = result.start[start:stop, 1]
    v = result.strike[start:stop, 1]
    if x.size == 0:
        return math.nan
    d = (math.cos(q.strike_angle) + 2.0 * q.impulse_gain_a * q.impulse_scale * v) * x / v
    return float(np.mean(np.log(np.maximum(np.abs(d), 1e-300))))


def hybrid_sweep(params: WalkerParams, param: str, values: np.ndarray, torque_law: TorqueLaw,
                 impulse_law: ImpulseLaw, transient: int, keep: int, *, tol: float = 1e-6,
                 progress: Optional[Callable[[int], None]] = None) -> list[dict]:
    """Walk ``transient + keep`` steps (:func:`biped_sim.model.hybrid.walk`) at every swept value.

    Per value: ``period`` (of the kept ``x_k``, None if aperiodic or fell), ``fell``,
    ``fall_step``, ``fall_reason``, ``steps_walked``, ``lyapunov`` (NaN if it fell) and
    ``points`` (the kept ``x_k``, None if it fell).
    """
    from biped_sim.model.hybrid import walk     # numba: only when walks are asked for
    name = _field(param)
    out = []
    for i, v in enumerate(np.asarray(values, dtype=float)):
        q = params.replace(**{name: float(v)})
        r = walk(q, torque_law, impulse_law, transient + keep)
        if r.fell:
            out.append(dict(period=None, fell=True, fall_step=r.fall_step,
                            fall_reason=r.fall_reason, steps_walked=r.steps_walked,
                            lyapunov=math.nan, points=None))
        else:
            pts = r.x[transient:transient + keep]
            out.append(dict(period=detect_period(pts, tol), fell=False, fall_step=None,
                            fall_reason=None, steps_walked=r.steps_walked,
                            lyapunov=hybrid_lyapunov(r, transient, transient + keep),
                            points=pts.copy()))
        if progress is not None:
            progress(i + 1)
    return out


# -- the whole sweep -----------------------------------------------------------------------------

def _none(v):
    if v is None:
        return None
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


@dataclass
class Bifurcation:
    """Everything :func:`sweep` computed (see :meth:`to_json` for the keys)."""

    params: WalkerParams
    param: str
    values: np.ndarray
    points: np.ndarray
    escape_step: np.ndarray
    period: list
    classification: list
    feasible: np.ndarray
    lyapunov: np.ndarray
    x_crit: float
    onsets: list
    closed_form: dict
    delta: list
    hybrid: Optional[list] = None
    timing: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)

    @property
    def escaped(self) -> np.ndarray:
        return self.escape_step >= 0

    def infeasible_ranges(self) -> list:
        return ranges_of(~self.escaped & ~self.feasible, self.values)

    def escape_ranges(self) -> list:
        return ranges_of(self.escaped, self.values)

    def hybrid_fall_ranges(self) -> list:
        if self.hybrid is None:
            return []
        return ranges_of([h["fell"] for h in self.hybrid], self.values)

    def to_json(self, with_points: bool = True) -> dict:
        d = dict(param=self.param, values=self.values.tolist(), period=list(self.period),
                 classification=list(self.classification),
                 feasible=[bool(f) and not e for f, e in zip(self.feasible, self.escaped)],
                 escape_step=[int(s) if s >= 0 else None for s in self.escape_step],
                 lyapunov=[_none(float(v)) for v in self.lyapunov],
                 x_crit=self.x_crit)
        for o in self.onsets:
            d[f"{self.param}{o.index}"] = o.value
        d["onsets"] = [dict(index=o.index, value=o.value, period_before=o.period,
                            cycle_point=o.x) for o in self.onsets]
        d["closed_form"] = {k: float(v) for k, v in self.closed_form.items()}
        d["feigenbaum_delta"] = list(self.delta)
        d["infeasible_ranges"] = self.infeasible_ranges()
        d["escape_ranges"] = self.escape_ranges()
        if with_points:
            d["points"] = [None if not np.all(np.isfinite(row)) else row.tolist()
                           for row in self.points]
        if self.hybrid is not None:
            hy = dict(period=[h["period"] for h in self.hybrid],
                      fell=[h["fell"] for h in self.hybrid],
                      fall_step=[h["fall_step"] for h in self.hybrid],
                      fall_reason=[h["fall_reason"] for h in self.hybrid],
                      steps_walked=[h["steps_walked"] for h in self.hybrid],
                      lyapunov=[_none(h["lyapunov"]) for h in self.hybrid],
                      fall_ranges=self.hybrid_fall_ranges())
            if with_points:
                hy["points"] = [None if h["points"] is None else h["points"].tolist()
                                for h in self.hybrid]
            d["hybrid"] = hy
        else:
            d["hybrid"] = None
        d["parameters"] = self.params.as_dict()
        d["settings"] = dict(self.settings)
        d["timing_s"] = dict(self.timing)
        return d


def sweep(params: WalkerParams, param: str, values: Sequence[float], *,
          transient: int = 1000, keep: int = 64, tol: float = 1e-6, n_onsets: int = 6,
          torque_law: Optional[TorqueLaw] = None, impulse_law: Optional[ImpulseLaw] = None,
          hybrid_transient: int = 200, hybrid_keep: int = 32,
          progress: Optional[Callable[[int, int], None]] = None) -> Bifurcation:
    """Map (13) and (if both laws are given) the simulated walker over the swept values.

    Classification of each map orbit, in this order: ``escaped`` (|x| beyond the bound or
    non-finite), ``infeasible`` (a kept point has ``x >= -x_crit`` for ``params.plant``),
    ``period-N`` or ``aperiodic`` (:func:`detect_period`).
    """
    _field(param)
    vals = np.asarray(values, dtype=float)
    timing = {}
    t0 = time.perf_counter()
    pts, esc = iterate_map(params, param, vals, transient, keep)
    xc = midstance_speed(params.plant, params.strike_angle)
    period, cls, lyap = [], [], np.full(vals.shape[0], np.nan)
    feasible = np.zeros(vals.shape[0], dtype=bool)
    for i, v in enumerate(vals):
        if esc[i] >= 0:
            period.append(None)
            cls.append("escaped")
            continue
        per = detect_period(pts[i], tol)
        period.append(per)
        lyap[i] = map_lyapunov(pts[i], params, param, v)
        feasible[i] = bool(np.all(pts[i] < -xc))
        if not feasible[i]:
            cls.append("infeasible")
        else:
            cls.append(f"period-{per}" if per is not None else "aperiodic")
    timing["map"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    onsets = period_doubling_points(params, param, n_onsets)
    delta = feigenbaum_estimates([o.value for o in onsets])
    timing["onsets"] = time.perf_counter() - t0
    hyb = None
    if torque_law is not None and impulse_law is not None:
        t0 = time.perf_counter()
        n = vals.shape[0]
        hyb = hybrid_sweep(params, param, vals, torque_law, impulse_law, hybrid_transient,
                           hybrid_keep, tol=tol,
                           progress=(lambda i: progress(i, n)) if progress else None)
        timing["hybrid"] = time.perf_counter() - t0
    return Bifurcation(params=params, param=param, values=vals, points=pts, escape_step=esc,
                       period=period, classification=cls, feasible=feasible, lyapunov=lyap,
                       x_crit=xc, onsets=onsets, closed_form=closed_form_onsets(params, param),
                       delta=delta, hybrid=hyb, timing=timing,
                       settings=dict(transient=transient, keep=keep, tol=tol,
                                     hybrid_transient=hybrid_transient if hyb is not None else None,
                                     hybrid_keep=hybrid_keep if hyb is not None else None,
                                     plant=params.plant,
                                     law=params.torque_law if hyb is not None else None))


# -- summary -------------------------------------------------------------------------------------

def summary_lines(result: Bifurcation) -> list[str]:
    """A plain-text summary: onsets against the closed forms, delta, ranges, counts, timing."""
    r, p = result, result.param
    lines = [f"bifurcation over {p} in [{r.values[0]:g}, {r.values[-1]:g}] ({r.values.size} values), "
             f"plant={r.params.plant}, x_crit={r.x_crit:.6g}"]
    lines.append(f"{'onset':<8}{'numerical':>20}{'closed form':>20}{'rel. diff':>12}")
    for o in r.onsets:
        cf = r.closed_form.get(f"{p}{o.index}")
        rel = f"{abs(o.value - cf) / abs(cf):.2e}" if cf is not None else "-"
        cft = f"{cf:.12g}" if cf is not None else "-"
        lines.append(f"{p}{o.index:<7}{o.value:>20.12g}{cft:>20}{rel:>12}   "
                     f"(period {o.period} -> {2 * o.period})")
    lines.append(f"{p}_inf (closed form, Feigenbaum point) = {r.closed_form[f'{p}_inf']:.10g}; "
                 f"escape beyond {r.closed_form[f'{p}_escape']:.10g}")
    lines.append("Feigenbaum delta estimates: " + (", ".join(f"{d:.6f}" for d in r.delta) or "-")
                 + f"  (limit {FEIGENBAUM_DELTA})")
    counts: dict[str, int] = {}
    for c in r.classification:
        counts[c] = counts.get(c, 0) + 1
    lines.append("map orbits: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    lines.append(f"map infeasible {p}-ranges: {r.infeasible_ranges()}; escape: {r.escape_ranges()}")
    if r.hybrid is not None:
        fell = sum(h["fell"] for h in r.hybrid)
        lines.append(f"walker ({r.params.plant}, {r.params.torque_law} law): fell at {fell} of "
                     f"{len(r.hybrid)} values; fall ranges {r.hybrid_fall_ranges()}")
    lines.append("time: " + ", ".join(f"{k} {v:.3g} s" for k, v in r.timing.items()))
    return lines
