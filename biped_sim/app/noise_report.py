"""What noise a recorded walk ran with, checked against the bag (issue 13; ``biped-walk analyze``).

The bag's parameters record holds the noise fields (``noise_*``, :mod:`biped_sim.model.noise`);
their draws are counter-based, so the draw of every step is known from the record alone. Per
source, what the bag itself shows is set against those draws:

- **impulse**: the impulse the plant applied, solved from the bag's states by the impact map
  (3), ``p = (theta_dot+ - cos(beta_s) theta_dot-) l m_H / sin(beta_s)`` (step start after the
  heel strike), minus the ``heel_impulse_cmd``: it must be ``sigma_p xi_k``;
- **torque**: the torque on each ``heel_strike``'s effort (the plant's) minus ``hip_torque_cmd``:
  ``sigma_u xi_k``;
- **sensor**: the controller's ``hip_torque_cmd`` against its law evaluated on the bag's true
  step start plus the draws;
- **terrain**: the frame turn ``theta0_{k+1} - gamma-_k`` (the impact swaps the legs, (2)) is
  ``alpha_{k+1} - alpha_k``; and ``step_summary``'s ground slope against the draws;
- **push**: each step walked again from the bag's start with the plant's torque and the draws'
  push must strike at the bag's ``heel_strike`` (the push's instant is inside the swing: the
  states at it are not in the bag), at ``step_summary``'s push time.

Each gives the largest ``|bag - draw|`` and the sample standard deviation of the bag's
deviations over ``sigma`` (about 1 for a long walk).
"""
from __future__ import annotations

import math
from typing import Any, Optional

import numpy as np

from biped_sim.bag import contract
from biped_sim.model.impact import strike_angle_at
from biped_sim.model.noise import IMPULSE, PUSH, TERRAIN, TORQUE, Noise, xi, xi_pair

__all__ = ["noise_report", "summary_column", "walk_slopes", "push_work"]


def summary_column(w, field: str) -> Optional[np.ndarray]:
    """Column ``field`` of the bag's ``step_summary`` per completed step k (NaN where no record),
    or None when the records have no such field."""
    if w.summary is None:
        return None
    labels = w.summary_labels[0].split(",") if w.summary_labels else list(contract.SUMMARY_FIELDS)
    if field not in labels or "k" not in labels:
        return None
    out = np.full(w.steps, np.nan)
    ik, ic = labels.index("k"), labels.index(field)
    for rec in w.summary:
        k = int(rec[ik])
        if 0 <= k < w.steps:
            out[k] = rec[ic]
    return out


def walk_slopes(w) -> Optional[np.ndarray]:
    """The ground slope of every step start row (the frame it is measured in: step k's, and
    for a last row made by the impact map, which no step entered, the last step's), None
    without rough terrain."""
    n = Noise.of(w.params)
    if not n.terrain:
        return None
    alpha = np.array([w.params.slope + n.terrain * xi(n.seed, 0, k, TERRAIN)
                      for k in range(w.steps + 1)])
    if w.steps and w.x_last_source.startswith("impact"):
        alpha[w.steps] = alpha[w.steps - 1]
    return alpha


def push_work(w) -> Optional[np.ndarray]:
    """The work of each step's push on the hip (m_H g l units) from ``step_summary``, None
    without pushes (0 where a record is missing)."""
    if not Noise.of(w.params).push:
        return None
    col = summary_column(w, "W_hip_push")
    e = w.params.hip_mass * w.params.gravity * w.params.leg_length
    return np.zeros(w.steps) if col is None else np.nan_to_num(col / e)


def _compare(sigma: float, got: np.ndarray, draw: np.ndarray, how: str) -> dict[str, Any]:
    ok = np.isfinite(got)
    dev = got[ok]
    return dict(sigma=sigma, steps=int(ok.sum()), how=how,
                max_abs_diff_from_draws=float(np.max(np.abs(dev - draw[ok]))) if ok.any() else None,
                std_over_sigma=(float(np.std(dev, ddof=1) / sigma) if dev.size > 1 else None))


def _draws(w, comp: int) -> np.ndarray:
    n = Noise.of(w.params)
    return np.array([xi(n.seed, 0, k, comp) for k in range(w.steps)])


def _impulse(w) -> dict[str, Any]:
    prm, n = w.params, Noise.of(w.params)
    steps = min(w.steps, w.x.size - 1)
    got = np.full(w.steps, np.nan)
    if w.x_last_source.startswith("impact"):
        steps -= 1                                  # the last start is made from the draw
    for k in range(max(steps, 0)):
        b = strike_angle_at(w.strike[k], prm)
        p_applied = (w.x[k + 1] - math.cos(b) * w.strike[k][1]) * prm.leg_length * \
            prm.hip_mass / math.sin(b)
        got[k] = p_applied - w.p_cmd[k]
    return _compare(n.impulse, got, n.impulse * _draws(w, IMPULSE),
                    "the impact map (3) solved for p on the bag's states, minus heel_impulse_cmd")


def _torque(w) -> dict[str, Any]:
    n = Noise.of(w.params)
    got = np.full(w.steps, np.nan)
    S = np.unique(w.start_ns)
    for k in range(w.steps):
        i = int(np.searchsorted(w.strike_ns, S[k], side="right"))
        if i < w.strike_ns.size:
            got[k] = w.strike_u[i] - w.u_cmd[k]
    return _compare(n.torque, got, n.torque * _draws(w, TORQUE),
                    "the torque on heel_strike's effort (the plant's) minus hip_torque_cmd")


def _sensor(w) -> dict[str, Any]:
    from biped_controller.laws import exact_torque, torque_law
    from biped_sim.model import integrator
    from biped_sim.model.hybrid import StepInfeasible
    from biped_sim.model.noise import stream
    prm = w.params
    h = float(w.other.get("integrator_step", integrator.DEFAULT_STEP))  # the controller's model
    law = ((lambda s, p: exact_torque(s, p, step=h)) if prm.torque_law == "exact"
           else torque_law(prm.torque_law))
    st = stream(prm, 0)
    worst, worst_clean = 0.0, 0.0
    for k in range(w.steps):
        s = np.array([w.theta0[k], w.x[k], w.gamma0[k], w.y[k]])
        try:
            worst = max(worst, abs(law(st.sensed(s, k), prm) - w.u_cmd[k]))
            worst_clean = max(worst_clean, abs(law(s, prm) - w.u_cmd[k]))
        except StepInfeasible:
            pass
    return dict(sigma=list(Noise.of(prm).sensor), steps=w.steps,
                how="hip_torque_cmd against the law on the bag's step start plus the draws",
                max_abs_diff_from_draws=worst, max_abs_diff_without_draws=worst_clean)


def _terrain(w) -> dict[str, Any]:
    n, slope = Noise.of(w.params), w.params.slope
    alpha = walk_slopes(w)
    col = summary_column(w, "ground_slope")
    got = np.full(w.steps, np.nan) if col is None else col - slope
    out = _compare(n.terrain, got, alpha[:w.steps] - slope,
                   "theta0_{k+1} - gamma-_k on the bag's published starts (the legs swap at the "
                   "impact, (2)) against alpha_{k+1} - alpha_k; step_summary's ground_slope "
                   "(the simulator's record of its draws) against them")
    steps = min(w.steps, w.theta0.size - 1)       # the rows the bag published, turned
    if steps and w.x_last_source.startswith("impact"):
        steps -= 1
    turn = np.array([w.theta0[k + 1] - w.strike[k][2] for k in range(steps)])
    out["frame_turn_max_abs_diff"] = (float(np.max(np.abs(turn - np.diff(alpha)[:steps])))
                                      if steps else None)
    return out


def _push(w) -> dict[str, Any]:
    """The pushes: each step walked again from the bag's start with the plant's torque and the
    draws' push (:func:`biped_sim.model.hybrid.noisy_swing`) must strike where the bag's
    ``heel_strike`` says, at its push time; ``step_summary``'s push_dv (the simulator's record
    of its draw) against the draws."""
    from biped_sim.model import integrator
    from biped_sim.model.hybrid import noisy_swing
    from biped_sim.model.noise import stream
    n, prm = Noise.of(w.params), w.params
    st = stream(prm, 0)
    h = float(w.other.get("integrator_step", integrator.DEFAULT_STEP))
    alpha = walk_slopes(w)
    col = summary_column(w, "push_dv")
    t_col = summary_column(w, "push_t")
    worst = worst_t = 0.0
    for k in range(w.steps):
        start = np.array([w.theta0[k], w.x[k], w.gamma0[k], w.y[k]])
        _, _, y, push = noisy_swing(prm, start, float(w.u[k]), st.push(k), step=h,
                                    slope=prm.slope if alpha is None else float(alpha[k]))
        worst = max(worst, float(np.max(np.abs(y - w.strike[k]))))
        if t_col is not None and push is not None:
            worst_t = max(worst_t, abs(t_col[k] - push.t * prm.time_scale))
    draws = np.array([xi_pair(n.seed, 0, k, PUSH)[0] for k in range(w.steps)])
    got = (np.full(w.steps, np.nan) if col is None
           else col / math.sqrt(prm.gravity * prm.leg_length))
    out = _compare(n.push, got, n.push * draws, "each step walked again from the bag's start "
                   "with the draws' push against the bag's heel_strike and push_t; "
                   "step_summary's push_dv (the simulator's record of its draws) against them")
    out.update(resimulated_strike_max_abs_diff=worst, push_time_max_abs_diff_s=worst_t)
    return out


def noise_report(w) -> dict[str, Any]:
    """The walk's noise parameters and, per source that is on, the checks of the module."""
    n = Noise.of(w.params)
    out: dict[str, Any] = dict(on=n.any, seed=n.seed, parameters=n.as_dict(), sources={})
    checks = (("impulse", n.impulse, _impulse), ("torque", n.torque, _torque),
              ("sensor", any(n.sensor), _sensor), ("terrain", n.terrain, _terrain),
              ("push", n.push, _push))
    for name, on, fn in checks:
        if on and w.steps:
            out["sources"][name] = fn(w)
    return out
