"""Hip-torque laws and the heel-impulse law (6).

Torque laws map the measured step-start state ``s = (theta0, theta_dot0, gamma0, gamma_dot0)``
to the constant hip torque of the step:

- ``paper``: (11)-(12) exactly as printed, from ``x_k = theta_dot0`` and ``y_k = gamma_dot0``
  alone (they assume ``theta0 = beta/2, gamma0 = -beta/2`` and the linear plant).
- ``measured``: the derivation of (11)-(12) redone from the linear solution (10) for the
  measured start state; equal to ``paper`` when the state is exactly nominal.
- ``exact``: the constant u that puts the swing leg at ``gamma = +beta/2`` at the instant
  of heel strike on the plant being simulated: the closed form on the linear plant (where it
  is ``measured``), Newton's method on the plant's own integrator otherwise. The controller
  holding this law holds its own copy of the plant model (on the walker's slope). It aims at
  the paper's fixed guard whatever guard the plant runs with.
- ``passive``: ``u = 0``, the passive swing of Garcia et al. 1998 and Kuo 2002.

No ROS here: the controller node is a thin adapter around these functions.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from biped_sim.model import integrator, noise
from biped_sim.model.hybrid import StepInfeasible
from biped_sim.model.params import SENSOR_NOISE_FIELDS, TORQUE_LAWS, WalkerParams
from biped_sim.model.plants import linear_strike_time, plant_id
from biped_sim.theory.closed_form import step_time


def impulse(theta_dot_minus: float, params: WalkerParams) -> float:
    """Heel impulse (6): ``p = a (theta_dot^-)^2 + c`` (a = 0: Kuo's constant push-off c;
    c = 0 as well: none)."""
    return params.impulse_gain_a * theta_dot_minus ** 2 + params.impulse_offset_c


def _torque_for_time(tau: float, beta: float, theta0: float, theta_dot0: float,
                     gamma0: float, gamma_dot0: float) -> float:
    """u with gamma(tau) = +beta/2 on the linear swing leg (10), given theta(tau) = -beta/2.

    From (10) generalised: ``gamma(t) = (gamma0 - theta0/2 - u) cos t
    + (gamma_dot0 - theta_dot0/2) sin t + theta(t)/2 + u``.
    """
    one_minus_cos = 1.0 - math.cos(tau)
    if not one_minus_cos > 1e-300:
        raise StepInfeasible(f"1 - cos(tau) = {one_minus_cos:.3g}: tau = {tau:.6g} is a multiple "
                             "of 2 pi and (12) has no finite torque")
    return (0.75 * beta - (gamma0 - 0.5 * theta0) * math.cos(tau)
            - (gamma_dot0 - 0.5 * theta_dot0) * math.sin(tau)) / one_minus_cos


def paper_torque(start: np.ndarray, params: WalkerParams) -> float:
    """(11)-(12) as printed, from ``x_k = start[1]`` and ``y_k = start[3]`` alone.

    ``u = [(3 beta/4)(cos tau + 1) - (y_k - x_k/2) sin tau] / (1 - cos tau)``.
    """
    beta = params.strike_angle
    x, y = float(start[1]), float(start[3])
    tau = step_time(x, beta)                       # (11)
    if not math.isfinite(tau):
        raise StepInfeasible(f"(11) has no step time: (2 x_k - beta)/(2 x_k + beta) with "
                             f"x_k={x:.6g} is not > 0 (the linear stance leg never reaches "
                             f"theta = -beta/2)")
    return _torque_for_time(tau, beta, 0.5 * beta, x, -0.5 * beta, y)


def linear_step_time(theta0: float, theta_dot0: float, beta: float) -> float:
    """(11) generalised to any start state (:func:`biped_sim.model.plants.linear_strike_time`)."""
    if 2.0 * theta0 + beta <= 0.0:
        raise StepInfeasible(f"theta0={theta0:.6g} starts on or past the strike surface")
    tau = linear_strike_time(theta0, theta_dot0, beta)
    if not math.isfinite(tau):
        raise StepInfeasible(f"the linear stance leg from (theta0, theta_dot0)=({theta0:.6g}, "
                             f"{theta_dot0:.6g}) never reaches theta = -beta/2")
    return tau


def measured_torque(start: np.ndarray, params: WalkerParams) -> float:
    """(11)-(12) redone from (10) for the measured start state (all four components)."""
    beta = params.strike_angle
    th0, thd0, ga0, gad0 = (float(v) for v in start)
    tau = linear_step_time(th0, thd0, beta)
    return _torque_for_time(tau, beta, th0, thd0, ga0, gad0)


def uses_sensitivity(params: WalkerParams) -> bool:
    """The law integrates the swing with its sensitivity to u (:func:`exact_torque`'s Newton
    step on the cubic and nonlinear plants; on the linear plant the exact torque is the
    closed form (12) of the measured state)."""
    return params.torque_law == "exact" and params.plant != "linear"


def warm_up(params: WalkerParams) -> None:
    """Load the compiled code this law uses on ``params.plant`` now (the controller's start,
    and a live update, whose callback then takes 0.4-0.7 s once): only the exact law's Newton
    step on the cubic and nonlinear plants integrates; every other case is a closed form and
    loads no kernel (:func:`biped_sim.model.integrator.warm_up`). With sensor noise the law
    sees noisy states: the noise generator too (:func:`biped_sim.model.noise.warm_up`; it
    draws nothing else here)."""
    if uses_sensitivity(params):
        integrator.warm_up(plant_id(params.plant), sensitivity=True, sampling=False)
    if any(getattr(params, n) for n in SENSOR_NOISE_FIELDS):
        noise.warm_up(params)


def exact_torque(start: np.ndarray, params: WalkerParams, *,
                 step: float = integrator.DEFAULT_STEP, t_max: float = integrator.DEFAULT_T_MAX,
                 tol: float = 1e-13, max_iter: int = 30) -> float:
    """The constant u with ``gamma = +beta/2`` at heel strike on ``params.plant``.

    Linear plant: the closed form (:func:`measured_torque`). Other plants: Newton's method on
    ``gamma^-(u) - beta/2`` with the derivative from the variational equation; the strike time
    does not depend on u (the stance equation does not involve it). Where Newton's method does
    not converge, a bracket nearest the linear guess and Brent's method
    (:func:`_bracketed_torque`).
    """
    if params.plant == "linear":        # uses_sensitivity: the closed form, no Newton step
        return measured_torque(start, params)
    beta = params.strike_angle
    pid = plant_id(params.plant)
    try:
        u = measured_torque(start, params)
    except StepInfeasible:
        u = 0.0
    s = np.asarray(start, dtype=float)
    guess = u
    for _ in range(max_iter):
        status, tau, y = integrator.integrate_to_guard(pid, s, u, beta, step=step, t_max=t_max,
                                                       sensitivity=True, slope=params.slope)
        if status == integrator.NOT_FINITE:
            break                       # the swing leg ran away at this u: bracket instead
        if status != integrator.STRIKE:
            raise StepInfeasible(f"no heel strike to aim at: {integrator.STATUS_TEXT[status]} "
                                 f"(t={tau:.6g})")
        r = y[2] - 0.5 * beta
        if abs(r) <= tol:
            return u
        if y[4] == 0.0 or not math.isfinite(y[4]):
            break
        u -= r / y[4]
        if not math.isfinite(u):
            break
    return _bracketed_torque(pid, s, beta, guess, params.slope, step, t_max, u)


#: the bracket search of :func:`_bracketed_torque`: steps of ``SCAN_STEP`` out to ``SCAN_SPAN``
#: on each side of the linear guess (at x0 = -0.2001 on the nonlinear plant gamma-(u) - beta/2
#: rises from -0.6 to +1 between u = 0.4 and 0.6 and to +17 at u = 1: Newton left it)
SCAN_STEP, SCAN_SPAN = 0.05, 3.0


def _bracketed_torque(pid: int, s: np.ndarray, beta: float, guess: float, slope: float,
                      step: float, t_max: float, last: float) -> float:
    """The exact torque where Newton's method does not converge (slow steps near midstance: the
    swing is long and ``gamma-(u)`` far from affine): the sign change of ``gamma-(u) - beta/2``
    nearest the linear guess, then Brent's method to 1e-15 in u."""
    from scipy.optimize import brentq
    seen: dict[float, float] = {}

    def miss(u: float) -> float:
        if u not in seen:
            status, _, y = integrator.integrate_to_guard(pid, s, u, beta, step=step, t_max=t_max,
                                                         slope=slope)
            seen[u] = float(y[2] - 0.5 * beta) if status == integrator.STRIKE else math.nan
        return seen[u]

    guess = min(max(guess, -SCAN_SPAN), SCAN_SPAN)   # near tau = 2 pi the linear guess is huge
    for i in range(1, int(round(SCAN_SPAN / SCAN_STEP)) + 1):
        for lo, hi in ((guess + (i - 1) * SCAN_STEP, guess + i * SCAN_STEP),
                       (guess - i * SCAN_STEP, guess - (i - 1) * SCAN_STEP)):
            glo, ghi = miss(lo), miss(hi)
            if not (math.isfinite(glo) and math.isfinite(ghi) and glo * ghi <= 0.0):
                continue
            u = float(brentq(miss, lo, hi, xtol=1e-15, rtol=8.9e-16, maxiter=200))
            if abs(miss(u)) <= 1e-12:       # a NaN inside the bracket can fool Brent's method
                return u
    raise StepInfeasible(f"no torque in [{guess - SCAN_SPAN:.4g}, {guess + SCAN_SPAN:.4g}] puts "
                         f"the swing leg at +beta/2 at the strike (Newton's method ended at "
                         f"u={last!r})")


def passive_torque(start: np.ndarray, params: WalkerParams) -> float:
    """No hip torque: the swing leg is a free pendulum (Garcia et al. 1998's passive walker)."""
    return 0.0


TORQUE_LAW_FUNCTIONS: dict[str, Callable[..., float]] = {
    "paper": paper_torque, "measured": measured_torque, "exact": exact_torque,
    "passive": passive_torque}
assert tuple(TORQUE_LAW_FUNCTIONS) == TORQUE_LAWS


def torque_law(name: str) -> Callable[..., float]:
    """The torque law called ``name`` (``paper``, ``measured`` or ``exact``)."""
    try:
        return TORQUE_LAW_FUNCTIONS[name]
    except KeyError:
        raise ValueError(f"torque_law={name!r} is not accepted: one of {', '.join(TORQUE_LAWS)}") from None
