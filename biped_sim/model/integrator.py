"""Compiled swing-phase integrator with exact heel-strike location.

The swing phase of every plant is integrated with the 8th-order Dormand-Prince
tableau (DOP853, the coefficients of ``scipy.integrate.DOP853``) at a fixed step
``h``; the step that crosses the guard is then shortened by a safeguarded Newton
iteration on its length, so that ``|g| <= 1e-14`` at the returned strike state. Guards:

- ``fixed`` (the paper): ``g = 2 theta + beta``, strike when it falls through 0. The stance
  equation does not involve gamma or u, so the strike time depends only on the stance leg.
- ``foot-contact`` (Garcia et al. 1998): ``g = theta + gamma``, the swing foot's height over
  the ground is ``l (cos theta - cos gamma)``, zero on ``gamma = -theta``; strike when g falls
  through 0 with ``theta < 0``. It is 0 at the start of a step and crosses 0 upwards near
  midstance, where the swing foot passes the stance foot (scuffing, ignored as Garcia does).

On a slope ``alpha`` (nonlinear plant) gravity is turned by alpha: ``sin(theta)`` and
``sin(gamma)`` of (1) become ``sin(theta - alpha)`` and ``sin(gamma - alpha)`` (Garcia's
``theta'' = sin(theta - gamma_slope)``).

Alongside the state the kernel optionally carries the sensitivities
``(d gamma / d u, d gamma_dot / d u)`` (variational equation), which the ``exact``
torque law uses for Newton's method on u. RK methods commute with linearisation,
so these are the exact derivatives of the discrete map, and Newton converges
quadratically on it.

Status codes returned by :func:`integrate_to_guard` (see ``STATUS_TEXT``).
"""
from __future__ import annotations

import importlib.util
import math
import os
from typing import Optional

import numpy as np
from numba import njit


def _dop853_coefficients():
    """scipy's ``scipy/integrate/_ivp/dop853_coefficients.py`` (numpy arrays only), loaded
    from its file: importing it by name first imports the whole ``scipy.integrate`` package
    (with scipy.optimize, scipy.special, scipy.linalg), about 0.3 s of every node process's
    start for a few arrays. Same file, same numbers."""
    scipy_dir = os.path.dirname(importlib.util.find_spec("scipy").origin)
    path = os.path.join(scipy_dir, "integrate", "_ivp", "dop853_coefficients.py")
    spec = importlib.util.spec_from_file_location("biped_sim_dop853_coefficients", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_dop = _dop853_coefficients()

#: default fixed step, normalised time; see tests/unit/test_integrator.py for the error it gives
DEFAULT_STEP = 0.05
#: default bound on one step's duration, normalised time (the paper's tau01 is 3.89)
DEFAULT_T_MAX = 60.0

STRIKE, FELL_BACK, TIMEOUT, NOT_FINITE, HIP_DOWN, START_PAST_GUARD = range(6)
#: guard codes of the kernel, in the order of :data:`biped_sim.model.params.GUARDS`
GUARD_FIXED, GUARD_FOOT = 0, 1
STATUS_TEXT = {
    STRIKE: "heel strike",
    FELL_BACK: "the stance leg stopped before midstance and fell back",
    TIMEOUT: "no heel strike within the time bound",
    NOT_FINITE: "the state became non-finite",
    HIP_DOWN: "the stance leg reached the ground (|theta| >= pi/2)",
    START_PAST_GUARD: "the step starts on or past the strike surface (2 theta + beta <= 0; "
                      "with the foot-contact guard: theta <= 0)",
}

_NS = _dop.N_STAGES                       # 12
_A = np.ascontiguousarray(_dop.A[:_NS, :_NS], dtype=np.float64)
_B = np.ascontiguousarray(_dop.B, dtype=np.float64)
_C = np.ascontiguousarray(_dop.C[:_NS], dtype=np.float64)


@njit(cache=True)
def _deriv(plant, y, u, out, nsens, alpha=0.0):
    """ds/dt of (7) [plant 0], (25) [1] or (1) [2] (on the slope alpha); with nsens=2 also the
    u-sensitivities."""
    th = y[0]
    thd = y[1]
    ga = y[2]
    gad = y[3]
    if plant == 0:
        thdd = th
        gadd = th - ga + u
        dfdg = -1.0
    elif plant == 1:
        thdd = th - th * th * th / 6.0
        d = th - ga
        gadd = thdd - ga - 0.5 * d * d * thdd + ga * ga * ga / 6.0 + u
        dfdg = -1.0 + d * thdd + 0.5 * ga * ga
    else:
        thdd = math.sin(th - alpha)
        d = th - ga
        sd = math.sin(d)
        cd = math.cos(d)
        gadd = cd * thdd - thd * thd * sd - math.sin(ga - alpha) + u
        dfdg = sd * thdd + thd * thd * cd - math.cos(ga - alpha)
    out[0] = thd
    out[1] = thdd
    out[2] = gad
    out[3] = gadd
    if nsens:
        out[4] = y[5]
        out[5] = dfdg * y[4] + 1.0


@njit(cache=True)
def _rk_step(plant, y, u, alpha, h, nsens, A, B, K, ytmp, out):
    """One DOP853 (8th-order) step of size h from y into out. K: (12, n) work array."""
    n = 4 + nsens
    ns = B.shape[0]
    _deriv(plant, y, u, K[0], nsens, alpha)
    for s in range(1, ns):
        for j in range(n):
            acc = 0.0
            for r in range(s):
                acc += A[s, r] * K[r, j]
            ytmp[j] = y[j] + h * acc
        _deriv(plant, ytmp, u, K[s], nsens, alpha)
    for j in range(n):
        acc = 0.0
        for r in range(ns):
            acc += B[r] * K[r, j]
        out[j] = y[j] + h * acc


@njit(cache=True)
def _finite(y, n):
    for j in range(n):
        if not math.isfinite(y[j]):
            return False
    return True


@njit(cache=True)
def _guard(guard, y, beta):
    """The guard function: ``2 theta + beta`` (fixed) or ``theta + gamma`` (foot contact)."""
    if guard == 0:
        return 2.0 * y[0] + beta
    return y[0] + y[2]


@njit(cache=True)
def _guard_rate(guard, y):
    if guard == 0:
        return 2.0 * y[1]
    return y[1] + y[3]


@njit(cache=True)
def _cos_of(plant, x):
    """``cos x`` as the plant expands it: 1 (linear (7)), ``1 - x^2/2`` (cubic (25)), ``cos x``."""
    if plant == 0:
        return 1.0
    if plant == 1:
        return 1.0 - 0.5 * x * x
    return math.cos(x)


@njit(cache=True)
def _push_jump(plant, y, dv):
    """A push on the hip at this instant (:func:`biped_sim.model.hybrid.push_jump`)."""
    dthd = -dv * _cos_of(plant, y[0])
    y[1] += dthd
    y[3] += dthd * _cos_of(plant, y[0] - y[2])


@njit(cache=True)
def _integrate_to_guard(plant, y0, u, beta, guard, alpha, h, t_max, nsens, A, B, t_push, dv):
    n = 4 + nsens
    K = np.empty((B.shape[0], n))
    ytmp = np.empty(n)
    y = y0.copy()
    ynew = np.empty(n)
    yroot = np.empty(n)
    t = 0.0
    g = _guard(guard, y, beta)
    if not (math.isfinite(u) and _finite(y, n)):
        return NOT_FINITE, 0.0, y
    if (guard == 0 and g <= 0.0) or (guard == 1 and y[0] <= 0.0):
        return START_PAST_GUARD, 0.0, y
    while t < t_max:
        hh = h
        jump = t_push >= 0.0 and t <= t_push < t + h
        if jump:
            hh = t_push - t                 # land on the push's instant (a push at t = 0 too)
        _rk_step(plant, y, u, alpha, hh, nsens, A, B, K, ytmp, ynew)
        if not _finite(ynew, n):
            return NOT_FINITE, t, y
        gnew = _guard(guard, ynew, beta)
        if hh > 0.0 and gnew <= 0.0 and (guard == 0 or (g > 0.0 and ynew[0] < 0.0)):
            # the guard lies inside this step: Newton on the step length, kept in (lo, hi)
            lo = 0.0
            hi = hh
            dt = hh * g / (g - gnew)
            for _ in range(60):
                _rk_step(plant, y, u, alpha, dt, nsens, A, B, K, ytmp, yroot)
                gt = _guard(guard, yroot, beta)
                if gt == 0.0 or abs(gt) <= 1e-15:
                    break
                if gt > 0.0:
                    lo = dt
                else:
                    hi = dt
                slope = _guard_rate(guard, yroot)
                cand = dt - gt / slope if slope != 0.0 else -1.0
                if not (lo < cand < hi):
                    cand = 0.5 * (lo + hi)
                if cand == dt or hi - lo <= 1e-17:
                    break
                dt = cand
            if guard == 0 or yroot[0] < 0.0:
                return STRIKE, t + dt, yroot.copy()
            # foot contact before midstance inside this step: scuffing, ignored
        if jump:
            _push_jump(plant, ynew, dv)
            t_push = -1.0
        if ynew[1] >= 0.0 and ynew[0] >= alpha:
            # moving backwards behind midstance (theta = alpha is upright on the slope):
            # theta'' has the sign of theta - alpha, no way back
            return FELL_BACK, t + hh, ynew.copy()
        if abs(ynew[0]) >= 0.5 * math.pi:
            return HIP_DOWN, t + hh, ynew.copy()
        for j in range(n):
            y[j] = ynew[j]
        g = gnew
        t += hh
    return TIMEOUT, t, y


@njit(cache=True)
def _sample(plant, y0, u, alpha, times, h, A, B, out):
    """States at the increasing sample times (times[0] >= 0) from y0 at t = 0; out: (len(times), 4)."""
    K = np.empty((B.shape[0], 4))
    ytmp = np.empty(4)
    y = y0[:4].copy()
    ynew = np.empty(4)
    t = 0.0
    for i in range(times.shape[0]):
        target = times[i]
        while t < target:
            dt = min(h, target - t)
            _rk_step(plant, y, u, alpha, dt, 0, A, B, K, ytmp, ynew)
            for j in range(4):
                y[j] = ynew[j]
            if dt == target - t:
                t = target
            else:
                t += dt
        for j in range(4):
            out[i, j] = y[j]


def integrate_to_guard(plant: int, state: np.ndarray, u: float, beta: float, *,
                       step: float = DEFAULT_STEP, t_max: float = DEFAULT_T_MAX,
                       sensitivity: bool = False, closed_form: bool = True,
                       guard: int = GUARD_FIXED, slope: float = 0.0,
                       push: Optional[tuple[float, float]] = None
                       ) -> tuple[int, float, np.ndarray]:
    """Integrate one swing phase from ``state`` until heel strike (the module's guards).

    The linear plant (7) with the fixed guard takes the closed form (10)-(11) unless
    ``closed_form`` is False or ``sensitivity`` is asked for; every other case runs the compiled
    DOP853 kernel (the two agree, see tests/unit/test_integrator.py).

    Parameters
    ----------
    plant : int
        0 linear (7), 1 cubic (25), 2 nonlinear (1) (see :func:`biped_sim.model.plants.plant_id`).
    state : ndarray, shape (4,)
        Step-start state ``(theta, theta_dot, gamma, gamma_dot)``.
    u : float
        Constant hip torque of the step.
    beta : float
        Strike angle; the fixed guard is ``2 theta + beta = 0`` (theta falling).
    guard : int
        :data:`GUARD_FIXED` or :data:`GUARD_FOOT` (``theta + gamma = 0`` with theta < 0).
    slope : float
        Ground slope alpha, rad (the nonlinear plant; 0 for the paper's level ground).
    step, t_max : float
        Fixed step of the kernel and bound on the step's duration, normalised time.
    sensitivity : bool
        Also return ``(d gamma/d u, d gamma_dot/d u)`` at the end, as entries 4 and 5
        (always the kernel).
    closed_form : bool
        Use the closed form on the linear plant (default); False forces the kernel.
    push : (t, dv), optional
        A push on the hip at ``t`` (normalised time from the start) of impulse ``m_H dv`` (:func:`biped_sim.model.hybrid.push_jump`; always the
        kernel, without ``sensitivity``).

    Returns
    -------
    status : int
        ``STRIKE`` or the reason the step failed (``STATUS_TEXT``).
    t : float
        Strike time (the step time tau) or the time the failure was seen.
    state : ndarray, shape (4,) or (6,)
        Pre-impact state at the strike (or the last state reached).
    """
    if push is not None and sensitivity:
        raise ValueError("a push and the sensitivity together are not supported")
    if plant == 0 and closed_form and not sensitivity and guard == GUARD_FIXED and slope == 0.0 \
            and push is None:
        return _linear_to_guard(state, float(u), float(beta), float(t_max))
    nsens = 2 if sensitivity else 0
    y0 = np.zeros(4 + nsens)
    y0[:4] = state
    t_push, dv = (-1.0, 0.0) if push is None else (float(push[0]), float(push[1]))
    return _integrate_to_guard(plant, y0, float(u), float(beta), int(guard), float(slope),
                               float(step), float(t_max), nsens, _A, _B, t_push, dv)


def _linear_to_guard(state: np.ndarray, u: float, beta: float, t_max: float):
    """Closed-form swing phase of the linear plant (10)-(11), general start state."""
    from biped_sim.model.plants import linear_state, linear_strike_time
    th0, thd0 = float(state[0]), float(state[1])
    if not (math.isfinite(u) and all(math.isfinite(float(v)) for v in state)):
        return NOT_FINITE, 0.0, np.array(state, dtype=float)
    if 2.0 * th0 + beta <= 0.0:
        return START_PAST_GUARD, 0.0, np.array(state, dtype=float)
    if abs(th0) >= 0.5 * math.pi:
        return HIP_DOWN, 0.0, np.array(state, dtype=float)
    tau = linear_strike_time(th0, thd0, beta)
    if not math.isfinite(tau):
        A, B = 0.5 * (th0 + thd0), 0.5 * (th0 - thd0)
        t_turn = 0.5 * math.log(B / A) if A * B > 0.0 and B / A > 1.0 else 0.0
        return FELL_BACK, t_turn, np.array(linear_state(state, u, t_turn))
    if tau > t_max:
        return TIMEOUT, t_max, np.array(linear_state(state, u, t_max))
    out = np.array(linear_state(state, u, tau))
    out[0] = -0.5 * beta            # on the guard by construction of tau
    return STRIKE, tau, out


def sample(plant: int, state: np.ndarray, u: float, times: np.ndarray, *,
           step: float = DEFAULT_STEP, slope: float = 0.0) -> np.ndarray:
    """States, shape (len(times), 4), of the swing phase at the increasing ``times`` (from t=0)."""
    times = np.ascontiguousarray(times, dtype=np.float64)
    out = np.empty((times.shape[0], 4))
    _sample(plant, np.asarray(state, dtype=np.float64), float(u), float(slope), times, float(step),
            _A, _B, out)
    return out


def warm_up(plant: int, *, guard: int = GUARD_FIXED, sensitivity: bool = False,
            kernel: bool = False, sampling: bool = True) -> None:
    """Compile (or load from numba's cache) the kernels a node will use, now: a node calls
    this before it tells the graph it is ready, so its first step does not pay the JIT (under
    a loaded machine the controller's first exact-law torque took longer than the 10 s
    command_timeout: seen in a stress run of the suite). Only what the run uses: ``plant``
    with ``guard``, the sensitivity kernel (Newton's method of the exact law on the cubic
    and nonlinear plants) with ``sensitivity``, and the DOP853 kernel even on the linear
    plant with ``kernel`` (a random push always takes it), and the swing sampler (every plant)
    with ``sampling``. The linear plant's fixed guard is its closed form and loads no
    kernel; the first kernel loaded costs a node's start 0.4-0.7 s (numba's target
    context)."""
    state = np.array([0.2, -0.21, -0.2, -0.19])
    integrate_to_guard(plant, state, 0.0, 0.4, step=0.05, t_max=0.1, guard=guard,
                       closed_form=not kernel)
    if sensitivity:
        integrate_to_guard(plant, state, 0.0, 0.4, step=0.05, t_max=0.1, guard=guard,
                           sensitivity=True)
    if sampling:
        sample(plant, state, 0.0, np.array([0.0, 0.05]), step=0.05)
