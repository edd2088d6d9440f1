"""The compiled DOP853 swing-phase kernels of :mod:`biped_sim.model.integrator` (numba).

Imported only by :mod:`biped_sim.model.integrator` (on first use) and by code that runs the
kernels itself: importing numba and loading the first kernel cost a process about a second.
The plants (7), (25) and (1), the guards and the status codes are described there.
"""
from __future__ import annotations

import importlib.util
import math
import os

import numpy as np
from numba import njit

from biped_sim.model.swing_status import (FELL_BACK, HIP_DOWN, NOT_FINITE, START_PAST_GUARD, STRIKE,
                                          TIMEOUT)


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
