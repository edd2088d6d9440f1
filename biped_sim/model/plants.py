"""Swing-phase plants: the right-hand sides of (7), (25) and (1), and the stance energy.

State layout, documented once for the whole package::

    s = (theta, theta_dot, gamma, gamma_dot)   # (x1, x2, x3, x4) of the paper

``theta`` is the stance leg's angle to the ground normal, ``gamma`` the swing
leg's; time is the paper's normalised time ``t / sqrt(l/g)``; ``u`` is the hip
torque, constant during a step.

Plants (the paper prints the first term of the gamma equation of (1) and (7)
as a first derivative; the solution (10) shows it is ``theta''``):

- ``linear`` (7):    theta'' = theta;  gamma'' = theta - gamma + u
- ``cubic`` (25):    theta'' = theta - theta^3/6;
                     gamma'' = theta'' - gamma - (theta - gamma)^2 theta'' / 2 + gamma^3/6 + u
- ``nonlinear`` (1): theta'' = sin(theta);
                     gamma'' = cos(theta - gamma) theta'' - theta'^2 sin(theta - gamma) - sin(gamma) + u

The stance equation never involves gamma or u: it is a conservative one-degree-of-
freedom system with energy ``E = theta'^2 / 2 + V(theta)``.

The compiled kernels in :mod:`biped_sim.model.integrator` implement the same formulas;
:func:`rhs` here is the plain-numpy reference they are tested against.
"""
from __future__ import annotations

import math

import numpy as np

from biped_sim.model.params import PLANTS

PLANT_ID = {name: i for i, name in enumerate(PLANTS)}


def plant_id(plant: str) -> int:
    """Integer code of a plant name, as the compiled kernels take it."""
    try:
        return PLANT_ID[plant]
    except KeyError:
        raise ValueError(f"plant={plant!r} is not accepted: one of {', '.join(PLANTS)}") from None


def stance_accel(plant: str, theta: float) -> float:
    """theta'' of the stance leg: first line of (7), (25) or (1)."""
    if plant == "linear":
        return theta
    if plant == "cubic":
        return theta - theta ** 3 / 6.0
    return math.sin(theta)


def rhs(plant: str, s: np.ndarray, u: float) -> np.ndarray:
    """Right-hand side ``ds/dt`` of the swing phase, shape (4,) -> (4,)."""
    th, thd, ga, gad = s
    thdd = stance_accel(plant, th)
    if plant == "linear":                                   # (7)
        gadd = th - ga + u
    elif plant == "cubic":                                  # (25), scaling parameter 1
        gadd = thdd - ga - 0.5 * (th - ga) ** 2 * thdd + ga ** 3 / 6.0 + u
    else:                                                   # (1)
        gadd = math.cos(th - ga) * thdd - thd ** 2 * math.sin(th - ga) - math.sin(ga) + u
    return np.array([thd, thdd, gad, gadd])


def stance_potential(plant: str, theta: float) -> float:
    """V(theta) with ``theta'' = -dV/dtheta``: -theta^2/2, -theta^2/2 + theta^4/24, cos(theta)."""
    if plant == "linear":
        return -0.5 * theta ** 2
    if plant == "cubic":
        return -0.5 * theta ** 2 + theta ** 4 / 24.0
    return math.cos(theta)


def stance_energy(plant: str, theta: float, theta_dot: float) -> float:
    """Energy of the stance leg, conserved during the swing phase for every plant."""
    return 0.5 * theta_dot ** 2 + stance_potential(plant, theta)


def midstance_speed(plant: str, beta: float) -> float:
    """Smallest |theta_dot| at theta = beta/2 that carries the stance leg over midstance.

    By conservation of the stance energy: ``x^2 / 2 > V(0) - V(beta/2)``.
    For the linear plant this is ``beta/2``, the paper's condition (16) ``2 x + beta < 0``.
    """
    return math.sqrt(2.0 * (stance_potential(plant, 0.0) - stance_potential(plant, 0.5 * beta)))


def linear_strike_time(theta0: float, theta_dot0: float, beta: float) -> float:
    """Smallest t > 0 with theta(t) = -beta/2 on the linear stance leg (10); NaN if none.

    ``theta(t) = A e^t + B e^-t``, ``A = (theta0 + theta_dot0)/2``, ``B = (theta0 - theta_dot0)/2``;
    with ``z = e^t``: ``A z^2 + (beta/2) z + B = 0``. Reduces to (11) at ``theta0 = beta/2``.
    """
    A = 0.5 * (theta0 + theta_dot0)
    B = 0.5 * (theta0 - theta_dot0)
    h = 0.5 * beta
    if not 2.0 * theta0 + beta > 0.0:
        return math.nan
    roots = []
    if A == 0.0:
        if B != 0.0:
            roots.append(-B / h)
    else:
        disc = h * h - 4.0 * A * B
        if disc < 0.0:
            return math.nan
        q = -0.5 * (h + math.copysign(math.sqrt(disc), h))    # stable pair of roots
        roots.append(q / A)
        if q != 0.0:
            roots.append(B / q)
    times = [math.log(z) for z in roots if 1.0 < z < math.inf]
    return min(times) if times else math.nan


def linear_state(state, u: float, t: float) -> tuple[float, float, float, float]:
    """The linear plant's swing phase (10), generalised to any start state: the state at t.

    ``gamma(t) = (gamma0 - theta0/2 - u) cos t + (gamma_dot0 - theta_dot0/2) sin t + theta(t)/2 + u``.
    """
    return linear_states(state, u, (t,))[0]


def linear_states(state, u: float, times) -> list[tuple[float, float, float, float]]:
    """:func:`linear_state` at each of ``times`` (floats), the start state's constants taken
    once: the simulator's samples of a step (40 samples: 34 us against 102 us one call a
    time)."""
    th0, thd0, ga0, gad0 = (float(v) for v in state[:4])
    a, b = 0.5 * (th0 + thd0), 0.5 * (th0 - thd0)
    C, D = ga0 - 0.5 * th0 - u, gad0 - 0.5 * thd0
    exp, cos, sin = math.exp, math.cos, math.sin
    out = []
    for t in times:
        ep, em = exp(t), exp(-t)
        th, thd = a * ep + b * em, a * ep - b * em
        ct, st = cos(t), sin(t)
        out.append((th, thd, C * ct + D * st + 0.5 * th + u, -C * st + D * ct + 0.5 * thd))
    return out
