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

The compiled kernels are in :mod:`biped_sim.model.dop853`, imported on first use: the linear
plant's fixed-guard swing and its samples are closed forms (10)-(11), so a walk that needs
nothing else never imports numba (0.25-0.35 s of a node process's start) nor loads a kernel
(0.4-0.7 s: numba's target context).

Status codes returned by :func:`integrate_to_guard` (see ``STATUS_TEXT``).
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from biped_sim.model.swing_status import (  # noqa: F401  (part of this module's API)
    FELL_BACK, GUARD_FIXED, GUARD_FOOT, HIP_DOWN, NOT_FINITE, START_PAST_GUARD, STATUS_TEXT, STRIKE,
    TIMEOUT)

#: default fixed step, normalised time; see tests/unit/test_integrator.py for the error it gives
DEFAULT_STEP = 0.05
#: default bound on one step's duration, normalised time (the paper's tau01 is 3.89)
DEFAULT_T_MAX = 60.0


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
    from biped_sim.model import dop853
    return dop853._integrate_to_guard(plant, y0, float(u), float(beta), int(guard), float(slope),
                                      float(step), float(t_max), nsens, dop853._A, dop853._B,
                                      t_push, dv)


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
    """States, shape (len(times), 4), of the swing phase at the increasing ``times`` (from t=0):
    the linear plant's closed form (10) (:func:`~biped_sim.model.plants.linear_states`; its
    equation (7) has no slope term), the DOP853 kernel at the fixed ``step`` on the others
    (tests/unit/test_integrator.py checks the kernel against the closed form). The closed form
    is evaluated with ``math``'s functions, time by time, as the strike is: numpy's own ``exp``
    (with AVX-512) can differ in the last bit, and the samples are in the reference bags byte
    for byte. ``t = 0`` gives the start state itself, as the kernel does."""
    times = np.ascontiguousarray(times, dtype=np.float64)
    if plant == 0:
        from biped_sim.model.plants import linear_states
        start = np.asarray(state, dtype=np.float64)[:4]
        out = np.array(linear_states(start, float(u), times.tolist()), dtype=np.float64)
        out = out.reshape(times.shape[0], 4)
        out[times == 0.0] = start
        return out
    from biped_sim.model import dop853
    out = np.empty((times.shape[0], 4))
    dop853._sample(plant, np.asarray(state, dtype=np.float64), float(u), float(slope), times,
                   float(step), dop853._A, dop853._B, out)
    return out


def warm_up(plant: int, *, guard: int = GUARD_FIXED, sensitivity: bool = False,
            kernel: bool = False, sampling: bool = True) -> None:
    """Compile (or load from numba's cache) the kernels a node will use, now: a node calls
    this before it tells the graph it is ready, so its first step does not pay the JIT (under
    a loaded machine the controller's first exact-law torque took longer than the 10 s
    command_timeout: seen in a stress run of the suite). Only what the run uses: ``plant``
    with ``guard``, the sensitivity kernel (Newton's method of the exact law on the cubic
    and nonlinear plants) with ``sensitivity``, and the DOP853 kernel even on the linear
    plant with ``kernel`` (a random push always takes it), and the swing sampler of the cubic
    and nonlinear plants with ``sampling``. The linear plant's fixed guard and its samples are
    closed forms and load no kernel (nor numba); the first kernel loaded costs a node's start
    0.4-0.7 s (numba's target context), importing numba 0.25-0.35 s more."""
    state = np.array([0.2, -0.21, -0.2, -0.19])
    integrate_to_guard(plant, state, 0.0, 0.4, step=0.05, t_max=0.1, guard=guard,
                       closed_form=not kernel)
    if sensitivity:
        integrate_to_guard(plant, state, 0.0, 0.4, step=0.05, t_max=0.1, guard=guard,
                           sensitivity=True)
    if sampling:
        sample(plant, state, 0.0, np.array([0.0, 0.05]), step=0.05)
