"""Fixed point, multiplier and period of a stride-map orbit ``x_0, x_1, ...`` from the data.

Pure (numpy; the period test also uses :func:`biped_sim.theory.bifurcation.detect_period`). Used
by :mod:`biped_sim.app.analysis` on the ``x_k`` rebuilt from a bag, and usable on any orbit, e.g.
iterates of :func:`biped_sim.theory.closed_form.stride_map` (13).

Fixed point and multiplier from the data (:func:`estimate_fixed_point`)
-----------------------------------------------------------------------
A least-squares fit of the return map ``x_{k+1} = b0 + b1 e_k + b2 e_k^2``, ``e_k = x_k - xc``,
over the pairs of the last half of the walk (at least 8 pairs when there are that many;
``xc`` = the window's mean x_k), then ``x*`` = the root of ``b0 + b1 e + b2 e^2 = xc + e``
nearest the window and the multiplier ``b1 + 2 b2 e*``: the slope of ``x_{k+1} - x*`` against
``x_k - x*`` at ``x*``, with the curvature taken into account (a straight line through points at
distance ``d`` biases ``x*`` by about ``f'' d^2 / (2 (1 - lambda))``, 1e-9 after 200 steps at
a = 117). The stride map (13) is quadratic, so on a walk that follows it the fit is exact up to
the data's round-off. With fewer than 4 distinct pairs (or a rank-deficient window, e.g. a walk
sitting on its fixed point) the fit is linear or impossible and says so (``fit.method``).
Standard errors come from the residuals (``fit.stderr_*``).

Period detection: :func:`biped_sim.theory.bifurcation.detect_period` on the last ``PERIOD_TAIL``
values of ``x``: the smallest ``p`` whose residuals ``|x_{k+p} - x_k|`` are all
``<= PERIOD_TOL max(1, max|x|)`` ("settled"), or shrink geometrically in every phase
(log-linear fit, correlation < -0.999: "converging", e.g. the slow alternating approach at
``lambda01 = -0.977`` that would otherwise read as period 2); a tail whose distance to the
fitted fixed point shrinks geometrically (correlation of log|x_k - x*| with k < -0.99) with a
fitted ``|multiplier| < 1`` is period 1 "converging" first; else ``aperiodic``.
"""
from __future__ import annotations

import math
from typing import Any, Optional

import numpy as np

__all__ = ["estimate_fixed_point", "period_of", "PERIOD_TOL", "PERIOD_TAIL"]

PERIOD_TOL = 1e-6      # relative to max(1, max|x|), as biped-walk bifurcation's default --tol
PERIOD_TAIL = 64       # x values examined for the period


def estimate_fixed_point(x, min_pairs: int = 8) -> dict[str, Any]:
    """Fixed point and multiplier of the return map ``x_k -> x_{k+1}`` from an orbit.

    See the module docstring. Returns ``dict(fixed_point, multiplier, method, pairs, window,
    residual_rms, stderr_fixed_point, stderr_multiplier)``; the estimates are None when the
    window cannot determine them.
    """
    x = np.asarray(x, dtype=float)
    out: dict[str, Any] = dict(fixed_point=None, multiplier=None, method="none", pairs=0,
                               window=None, residual_rms=None, stderr_fixed_point=None,
                               stderr_multiplier=None)
    n = x.size - 1
    if n < 2 or not np.all(np.isfinite(x)):
        out["method"] = "none: fewer than 2 steps (or non-finite x)"
        return out
    m = min(n, max(n // 2, min_pairs))
    xs, xn = x[n - m:n], x[n - m + 1:]
    out["pairs"], out["window"] = int(m), [int(n - m), int(n)]
    xc = float(np.mean(xs))
    e = xs - xc
    h = float(np.max(np.abs(e)))
    if h <= 1e-14 * max(1.0, abs(xc)):
        out["method"] = "none: the window's x_k do not vary (the orbit sits on its fixed point)"
        if float(np.max(np.abs(xn - xs))) <= 1e-14 * max(1.0, abs(xc)):
            out.update(fixed_point=float(xn[-1]), method="none: x_k constant; fixed point = "
                       "last x_k, multiplier undetermined")
        return out
    for deg in ((2, 1) if m >= 4 else (1,)):
        z = e / h
        A = np.vander(z, deg + 1, increasing=True)
        coef, _res, rank, _sv = np.linalg.lstsq(A, xn, rcond=None)
        if rank < deg + 1:
            continue
        b = coef / h ** np.arange(deg + 1)            # in powers of e
        resid = xn - A @ coef
        dof = m - (deg + 1)
        s2 = float(resid @ resid) / dof if dof > 0 else math.nan
        cov = np.linalg.pinv(A.T @ A) * s2 / np.outer(h ** np.arange(deg + 1),
                                                      h ** np.arange(deg + 1))
        if deg == 2 and b[2] != 0.0:
            # b2 e^2 + (b1 - 1) e + (b0 - xc) = 0, root nearest e = 0 (stable form)
            qa, qb, qc = b[2], b[1] - 1.0, b[0] - xc
            disc = qb * qb - 4.0 * qa * qc
            if disc < 0.0:
                continue
            q = -0.5 * (qb + math.copysign(math.sqrt(disc), qb))
            roots = [r for r in (q / qa, qc / q if q != 0.0 else math.inf) if math.isfinite(r)]
            es = min(roots, key=abs)
            lam = b[1] + 2.0 * b[2] * es
            g_lam = np.array([0.0, 1.0, 2.0 * es])
        else:
            if deg == 2 or b[1] == 1.0:
                continue
            es = (b[0] - xc) / (1.0 - b[1])
            lam = b[1]
            g_lam = np.array([0.0, 1.0])
        # x* solves F(e*, b) = 0 with F = sum b_i e^i - xc - e: de*/db_i = -e*^i / (lam - 1)
        g_x = -(es ** np.arange(deg + 1)) / (lam - 1.0)
        se_x = math.sqrt(max(float(g_x @ cov @ g_x), 0.0)) if math.isfinite(s2) else None
        se_l = math.sqrt(max(float(g_lam @ cov @ g_lam), 0.0)) if math.isfinite(s2) else None
        out.update(fixed_point=float(xc + es), multiplier=float(lam),
                   method=("quadratic" if deg == 2 else "linear") + " least squares of x_{k+1} "
                   "on x_k over the last pairs",
                   residual_rms=float(math.sqrt(float(resid @ resid) / m)),
                   stderr_fixed_point=se_x, stderr_multiplier=se_l)
        return out
    out["method"] = "none: the window does not determine a fit"
    return out


def _converging_to(pts: np.ndarray, x_star: float) -> bool:
    """``|x_k - x*|`` shrinks geometrically over ``pts`` (log-linear fit, correlation < -0.99)."""
    e = np.abs(pts - x_star)
    if pts.size < 6 or not np.all(e > 0.0) or e[-1] >= e[0]:
        return False
    j = np.arange(e.size, dtype=float)
    le = np.log(e)
    if np.std(le) == 0.0:
        return False
    return float(np.corrcoef(j, le)[0, 1]) < -0.99


def period_of(x, tail: int = PERIOD_TAIL, tol: float = PERIOD_TOL,
              fit: Optional[dict] = None) -> dict[str, Any]:
    """Period of the tail of ``x``: see the module docstring.

    With ``fit`` (:func:`estimate_fixed_point`), a tail whose distance to the fitted fixed point
    shrinks geometrically with ``|multiplier| < 1`` is period 1 "converging" before
    :func:`~biped_sim.theory.bifurcation.detect_period` is asked (whose phase-wise test can read a
    short alternating approach as a converging 2-cycle).
    """
    from biped_sim.theory.bifurcation import detect_period   # scipy: imported when used
    pts = np.asarray(x, dtype=float)[-tail:]
    out: dict[str, Any] = dict(period="aperiodic", status="aperiodic", tail=int(pts.size),
                               tol=tol, points=None, max_residual=None)
    if pts.size < 4:
        out.update(period="unknown", status="too few steps")
        return out
    p = detect_period(pts, tol)
    if p != 1 and fit and fit.get("multiplier") is not None and abs(fit["multiplier"]) < 1.0 \
            and _converging_to(pts, fit["fixed_point"]):
        p = 1
    if p is None:
        return out
    r = np.abs(pts[p:] - pts[:-p])
    big = max(1.0, float(np.max(np.abs(pts))))
    out.update(period=int(p), status="settled" if float(np.max(r)) <= tol * big else "converging",
               points=sorted(float(v) for v in pts[-p:]), max_residual=float(np.max(r)))
    return out
