"""Energetics of a walk, per step: push-off work, collision loss, hip and gravity work, speed,
mechanical cost of transport (issue 12; Kuo 2002, "Energetics of actively powered locomotion
using the simplest walking model", J. Biomech. Eng. 124:113).

Units: energies in ``m_H g l``, lengths in ``l``, time in ``t_n`` (the paper's normalised
time, ``T = sqrt(l/g)``); :func:`to_si` converts. The hip moves as the tip of the stance leg,
so its kinetic energy is ``theta_dot^2 / 2`` and its potential ``V(theta)`` relative to the
stance foot: ``cos(theta - alpha)`` on the nonlinear plant (1) on the slope alpha, and the
level-ground stance potentials of the linear (7) and cubic (25) plants
(:func:`biped_sim.model.plants.stance_potential`). The swing conserves ``E = theta_dot^2/2 +
V(theta)`` on every plant (the stance equation does not involve gamma or u).

At heel strike, Kuo's split (push-off first, then the collision): the impulse ``p`` along the
trailing leg adds ``p_hat = p / (l m_H)`` to the hip's velocity, along that leg and at right
angles to the velocity ``theta_dot-`` it had, so

- push-off work ``W_p = p_hat^2 / 2``;
- collision loss ``L = (theta_dot- sin(beta_s) - p_hat cos(beta_s))^2 / 2``: the part of the
  hip's velocity along the new stance leg, at ``beta_s`` from the trailing one, which the
  plastic collision takes; what it keeps, ``theta_dot- cos(beta_s) + p_hat sin(beta_s)``, is (3).

The paper applies the impulse "at heel strike", simultaneous with the collision. The map (3)
is the same either way; only the split of the energy change ``W_p - L`` between the two is a
convention, and this is Kuo's (the sequence that makes push-off cheapest). ``L`` is computed
from the collision's geometry, not from (3), so the balance below checks (3) and the swing.

- Hip work ``W_hip = (m/m_H) u [(gamma- - theta-) - (gamma0 - theta0)]``: the hip torque
  ``u m g l`` (constant during the step) times the change of the inter-leg angle. It is of order
  ``m/m_H`` and goes into the swing leg, which has no energy at the hip's order (the model's
  swing leg is massless in the limit ``m/m_H -> 0``): it is reported, with ``foot_mass``, as the
  torque's cost, and it is not a term of the hip's balance (Kuo: a swing-leg torque "adds no
  propulsive energy").
- Gravity work ``W_g = V(gamma-) - V(theta-)``: the hip's height over the new stance foot minus
  its height over the old one, i.e. how far the new foot is below the old: ``2 l sin(beta_s/2)
  sin(alpha)`` down a slope with the foot-contact guard (the walk's potential is counted from
  the stance foot, so gravity's work along the slope enters here). With the paper's fixed guard the swing
  foot is on the ground at the strike only if ``gamma- = -theta-`` (the exact law); otherwise
  this is the height the paper's map lets the new foot start from.

Balance over step k (a test on every plant and law): ``E_{k+1} - E_k = W_p - L + W_g``, plus
the work of the step's random push on the hip under noise (:mod:`biped_sim.model.noise`; rough
terrain gives each step its ground slope, and the frame turn between steps keeps ``E``).
At a level-ground fixed point ``W_g = 0`` and the push-off work equals the collision loss.

Step length ``s = sin(gamma-) - sin(theta-)`` (foot to foot, along the ground), speed
``s / tau``, and the mechanical cost of transport ``(W_p + max(W_hip, 0)) / s``: positive
actuation work per weight ``m_H g`` (the model's moving mass; the feet vanish) and distance.
"""
from __future__ import annotations

import math
from typing import Any, Optional

import numpy as np

from biped_sim.model.impact import strike_angle_at
from biped_sim.model.params import WalkerParams
from biped_sim.model.plants import stance_potential

PER_STEP = ("energy_start", "pushoff_work", "collision_loss", "impact_energy_change",
            "gravity_work", "hip_work", "push_work", "energy_next", "balance_residual", "step_length",
            "step_time", "speed", "cost_of_transport")


def potential(params: WalkerParams, theta: float, slope: Optional[float] = None) -> float:
    """``V(theta)`` of the hip over its stance foot (units ``m_H g l``) on the ground slope
    ``slope`` (default ``params.slope``; rough terrain gives each step its own)."""
    if params.plant == "nonlinear":
        return math.cos(theta - (params.slope if slope is None else slope))
    return stance_potential(params.plant, theta)


def energy(params: WalkerParams, state, slope: Optional[float] = None) -> float:
    """``theta_dot^2 / 2 + V(theta)`` of a state ``(theta, theta_dot, gamma, gamma_dot)``."""
    return 0.5 * float(state[1]) ** 2 + potential(params, float(state[0]), slope)


def step_energetics(params: WalkerParams, start, strike, nxt, u: float, p: float,
                    tau: float, *, slope: Optional[float] = None,
                    next_slope: Optional[float] = None, push_work: float = 0.0) -> dict[str, float]:
    """The module's quantities of one step (normalised), keys :data:`PER_STEP`. Under noise
    (:mod:`biped_sim.model.noise`): the step's ground ``slope``, the next step's (``nxt`` is in
    its frame) and the work of the step's push on the hip, a term of the balance."""
    th_m, thd_m, ga_m = float(strike[0]), float(strike[1]), float(strike[2])
    beta_s = strike_angle_at(strike, params)
    p_hat = p / (params.leg_length * params.hip_mass)
    w_p = 0.5 * p_hat * p_hat
    loss = 0.5 * (thd_m * math.sin(beta_s) - p_hat * math.cos(beta_s)) ** 2
    w_g = potential(params, ga_m, slope) - potential(params, th_m, slope)
    w_hip = (params.foot_mass / params.hip_mass) * u * (
        (ga_m - th_m) - (float(start[2]) - float(start[0])))
    e0 = energy(params, start, slope)
    e1 = energy(params, nxt, slope if next_slope is None else next_slope)
    length = math.sin(ga_m) - math.sin(th_m)
    positive = w_p + max(w_hip, 0.0)
    return dict(energy_start=e0, pushoff_work=w_p, collision_loss=loss,
                impact_energy_change=w_p - loss, gravity_work=w_g, hip_work=w_hip,
                push_work=push_work, energy_next=e1,
                balance_residual=(e1 - e0) - (w_p - loss + w_g + push_work),
                step_length=length, step_time=tau, speed=length / tau if tau > 0 else math.nan,
                cost_of_transport=positive / length if length > 0 else math.nan)


def walk_energetics(params: WalkerParams, start: np.ndarray, strike: np.ndarray, u, p,
                    tau, *, slopes=None, push_work=None) -> dict[str, Any]:
    """Per step (lists over the completed steps, keys :data:`PER_STEP`) and the walk's totals:
    work, distance, time, mean speed and cost of transport (total positive actuation work /
    total distance). ``start`` has one row more than the steps (the next step's start). Under
    noise: the ground slope of every start row (one more than the steps) and each step's push's
    work (``WalkResult.extra``)."""
    n = len(tau)

    def noisy(k: int) -> dict[str, Any]:
        if slopes is None and push_work is None:
            return {}
        sl = None if slopes is None else float(slopes[k])
        return dict(slope=sl, next_slope=None if slopes is None else float(slopes[k + 1]),
                    push_work=0.0 if push_work is None else float(push_work[k]))

    rows = [step_energetics(params, start[k], strike[k], start[k + 1], float(u[k]), float(p[k]),
                            float(tau[k]), **noisy(k)) for k in range(n)]
    per_step = {key: [r[key] for r in rows] for key in PER_STEP}
    dist = float(sum(per_step["step_length"]))
    time = float(sum(per_step["step_time"]))
    pos = float(sum(r["pushoff_work"] + max(r["hip_work"], 0.0) for r in rows))
    totals = dict(steps=n, pushoff_work=float(sum(per_step["pushoff_work"])),
                  collision_loss=float(sum(per_step["collision_loss"])),
                  gravity_work=float(sum(per_step["gravity_work"])),
                  hip_work=float(sum(per_step["hip_work"])),
                  push_work=float(sum(per_step["push_work"])), positive_work=pos,
                  distance=dist, time=time,
                  speed=dist / time if time > 0 else None,
                  cost_of_transport=pos / dist if dist > 0 else None,
                  max_abs_balance_residual=float(max((abs(v) for v in
                                                      per_step["balance_residual"]), default=0.0)))
    return dict(units=dict(energy="m_H g l", length="l", time="t_n = t / sqrt(l/g)",
                           speed="sqrt(g l)", cost_of_transport="1"),
                convention="Kuo 2002: push-off along the trailing leg, then the collision",
                per_step=per_step, totals=totals, si=to_si(params, totals))


def to_si(params: WalkerParams, totals: dict[str, Any]) -> dict[str, Any]:
    """The totals in SI units: J, m, s, m/s (the cost of transport is dimensionless)."""
    e = params.hip_mass * params.gravity * params.leg_length
    out: dict[str, Any] = {}
    for key in ("pushoff_work", "collision_loss", "gravity_work", "hip_work", "push_work",
                "positive_work"):
        out[key + "_J"] = totals[key] * e
    out["distance_m"] = totals["distance"] * params.leg_length
    out["time_s"] = totals["time"] * params.time_scale
    out["speed_m_per_s"] = (None if totals["speed"] is None
                            else totals["speed"] * math.sqrt(params.gravity * params.leg_length))
    out["cost_of_transport"] = totals["cost_of_transport"]
    return out


def summary_row(params: WalkerParams, start, strike, nxt, u: float, p: float,
                tau: float, **noise: Any) -> list[float]:
    """The energetics of one step for ``step_summary`` (SI: J, J, J, J, m, m/s), in the order of
    :data:`biped_sim.bag.contract.ENERGY_FIELDS` (``noise``: :func:`step_energetics`'s)."""
    r = step_energetics(params, start, strike, nxt, u, p, tau, **noise)
    e = params.hip_mass * params.gravity * params.leg_length
    return [r["pushoff_work"] * e, r["collision_loss"] * e, r["hip_work"] * e,
            r["gravity_work"] * e, r["step_length"] * params.leg_length,
            r["speed"] * math.sqrt(params.gravity * params.leg_length)]
