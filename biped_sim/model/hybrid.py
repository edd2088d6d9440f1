"""The hybrid walker: swing phase to the guard, impact map (2)-(5), and the walk loop.

One step ``k`` starts at ``A_k = (theta0, theta_dot0, gamma0, gamma_dot0)`` (on the paper's
nominal gait ``(beta/2, x_k, -beta/2, y_k)``), integrates the selected plant with the
constant torque ``u_k`` until heel strike ``2 theta + beta = 0``, then applies the impact
map (2)-(5) with the impulse ``p_k`` of (6):

- (2) ``theta+ = gamma-``, ``gamma+ = theta-``  (legs swap, angles unchanged)
- (3) ``theta_dot+ = cos(beta) theta_dot- + sin(beta) p / (l m_H)``
- (4) ``gamma_dot+ = cos(beta) theta_dot+``

With the ``foot-contact`` guard (Garcia et al. 1998) the inter-leg angle at the strike is a
result of the swing; :mod:`biped_sim.model.impact` has the map at that angle.

The loop takes the torque and impulse laws as arguments (callables), so this module
does not depend on :mod:`biped_controller`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from biped_sim.model import integrator
from biped_sim.model.impact import impact
from biped_sim.model.noise import NoiseStream, stream, warm_up as noise_warm_up
from biped_sim.model.params import WalkerParams
from biped_sim.model.plants import plant_id

TorqueLaw = Callable[[np.ndarray, WalkerParams], float]
ImpulseLaw = Callable[[float, WalkerParams], float]


class StepInfeasible(Exception):
    """Raised by a law (or the step) when a step cannot be walked; the message is the reason."""


def initial_state(params: WalkerParams, x0: Optional[float] = None) -> np.ndarray:
    """Start state of step 0: ``(beta/2, x0, -beta/2, cos(beta) x0)``.

    ``gamma_dot0 = cos(beta) x0`` is what the impact map (4) gives every later step, so the
    walk starts on the surface the stride map (13) lives on.
    """
    beta = params.strike_angle
    x = params.x0 if x0 is None else float(x0)
    return np.array([0.5 * beta, x, -0.5 * beta, math.cos(beta) * x])


def guard_code(params: WalkerParams) -> int:
    """The kernel's code of ``params.guard``."""
    return integrator.GUARD_FIXED if params.guard == "fixed" else integrator.GUARD_FOOT


def turn_frame(state: np.ndarray, d_alpha: float) -> np.ndarray:
    """The state with its angles measured from a ground normal turned by ``d_alpha`` (rough
    terrain, :mod:`biped_sim.model.noise`: the next step's ground is steeper by ``d_alpha``;
    the absolute angles ``theta - alpha``, ``gamma - alpha`` and the rates do not change)."""
    out = np.array(state, dtype=float)
    out[0] += d_alpha
    out[2] += d_alpha
    return out


def warm_up(params: WalkerParams) -> None:
    """Load now the compiled code a walk of ``params`` runs (a node's start, and a live update,
    whose callback then takes 0.4-0.7 s once if it needs a kernel not loaded yet): the
    integrator's kernels of the plant and guard (:func:`biped_sim.model.integrator.warm_up`;
    the DOP853 kernel even on the linear plant with random pushes), the push's jump and the
    noise generator when the walk draws noise. The paper's walk (linear plant, fixed guard,
    no noise) is closed forms and loads nothing: its process never imports numba."""
    pid = plant_id(params.plant)
    integrator.warm_up(pid, guard=guard_code(params), kernel=params.noise_push > 0.0)
    noise_warm_up(params)
    if params.noise_push > 0.0:
        push_jump(np.zeros(4), 0.0, params.plant)


def push_jump(state: np.ndarray, dv: float, plant: str = "nonlinear") -> np.ndarray:
    """The state just after a horizontal push on the hip of impulse ``m_H dv`` (``dv`` in
    sqrt(g l): the velocity it would give a free hip; forward positive), in the model's limit
    ``m / m_H -> 0``:

    - the stance foot is a pin (it holds whichever way the push loads the leg: a push that would
      lift it off is not modelled), so the hip keeps only the push's part along its path, at
      right angles to the stance leg: ``theta_dot += -dv cos(theta)`` (the hip's velocity is
      ``-l theta_dot (cos theta, sin theta)``, :mod:`biped_sim.model.kinematics`); the hip's
      horizontal speed changes by ``dv cos^2(theta)``;
    - the swing foot's velocity at right angles to its leg does not jump (no impulsive hip
      torque), so ``gamma_dot += d theta_dot cos(theta - gamma)``: the impulsive part of the
      ``cos(theta - gamma) theta''`` term of (1).

    Each plant takes its own expansion of both cosines (1 on the linear plant (7), whose swing
    equation has ``theta''`` with coefficient 1; ``1 - x^2/2`` on the cubic one (25)).
    """
    from biped_sim.model import dop853      # numba: only when a walk is pushed
    out = np.array(state, dtype=float)
    dop853._push_jump(plant_id(plant), out, float(dv))
    return out


@dataclass(frozen=True)
class Push:
    """The push of one step: when (from the step start, t_n), how much, the states around it."""

    t: float
    dv: float
    before: np.ndarray
    after: np.ndarray

    @property
    def work(self) -> float:
        """The push's work on the hip, ``m_H g l`` units (its kinetic energy change)."""
        return 0.5 * (float(self.after[1]) ** 2 - float(self.before[1]) ** 2)


def noisy_swing(params: WalkerParams, start: np.ndarray, u: float, push: Optional[tuple[float, float]],
                *, slope: float, step: float = integrator.DEFAULT_STEP,
                t_max: float = integrator.DEFAULT_T_MAX) -> tuple[int, float, np.ndarray, Optional[Push]]:
    """One swing phase on the ground slope ``slope`` with ``push`` = ``(U, dv)`` of
    :meth:`biped_sim.model.noise.NoiseStream.push` (None: none): the push comes at ``U tau_0``,
    ``tau_0`` the swing's duration without it, if that is before the strike. The kernel's
    ``(status, tau, state)`` and the :class:`Push` (None when none came)."""
    pid, beta, guard = plant_id(params.plant), params.strike_angle, guard_code(params)
    status, tau, y = integrator.integrate_to_guard(pid, start, u, beta, step=step, t_max=t_max,
                                                   guard=guard, slope=slope)
    if push is None or not push[0] * tau < tau:
        return int(status), float(tau), np.asarray(y[:4]), None
    t_p, dv = push[0] * float(tau), push[1]
    before = integrator.sample(pid, start, u, np.array([t_p]), step=step, slope=slope)[0]
    status, tau, y = integrator.integrate_to_guard(pid, start, u, beta, step=step, t_max=t_max,
                                                   guard=guard, slope=slope, push=(t_p, dv))
    return int(status), float(tau), np.asarray(y[:4]), Push(t_p, dv, before,
                                                            push_jump(before, dv, params.plant))


@dataclass
class Swing:
    """Result of one swing phase."""

    status: int
    tau: float
    strike: np.ndarray

    @property
    def ok(self) -> bool:
        return self.status == integrator.STRIKE

    def reason(self) -> str:
        th, thd = self.strike[0], self.strike[1]
        return (f"{integrator.STATUS_TEXT[self.status]} (t={self.tau:.6g}, theta={th:.6g}, "
                f"theta_dot={thd:.6g})")


def swing_phase(params: WalkerParams, start: np.ndarray, u: float, *,
                step: float = integrator.DEFAULT_STEP, t_max: float = integrator.DEFAULT_T_MAX,
                plant: Optional[str] = None) -> Swing:
    """Integrate the swing phase of ``plant`` (default ``params.plant``) to heel strike.

    :func:`biped_sim.model.integrator.integrate_to_guard` with the result typed.
    """
    status, tau, y = integrator.integrate_to_guard(
        plant_id(plant or params.plant), np.asarray(start, dtype=float), u, params.strike_angle,
        step=step, t_max=t_max, guard=guard_code(params), slope=params.slope)
    return Swing(int(status), float(tau), np.asarray(y[:4]))


@dataclass
class WalkResult:
    """Per-step records of a walk (arrays over the completed steps) and how it ended.

    ``start[k]`` is the state at the start of step k (``start[0]`` the initial state, and one
    more row than completed steps: the start of the step that was not completed or not
    taken); ``strike[k]`` the pre-impact state of step k; ``tau``, ``u``, ``p`` per completed step.
    """

    params: WalkerParams
    start: np.ndarray
    strike: np.ndarray
    tau: np.ndarray
    u: np.ndarray
    p: np.ndarray
    fell: bool = False
    fall_step: Optional[int] = None
    fall_reason: Optional[str] = None
    steps_requested: int = 0
    extra: dict = field(default_factory=dict)

    @property
    def steps_walked(self) -> int:
        return int(self.tau.shape[0])

    @property
    def x(self) -> np.ndarray:
        """Stance velocity at the start of each step, x_0 first (steps_walked + 1 values)."""
        return self.start[:, 1]

    @property
    def y(self) -> np.ndarray:
        return self.start[:, 3]

    def to_json(self) -> dict:
        return dict(steps_requested=self.steps_requested, steps_walked=self.steps_walked,
                    fell=self.fell, fall_step=self.fall_step, fall_reason=self.fall_reason,
                    x=self.x.tolist(), y=self.y.tolist(), tau=self.tau.tolist(),
                    u=self.u.tolist(), p=self.p.tolist(),
                    theta0=self.start[:, 0].tolist(), strike=self.strike.tolist())


def _step(params: WalkerParams, s: np.ndarray, k: int, torque_law: TorqueLaw,
          impulse_law: ImpulseLaw, noise: Optional[NoiseStream], alpha: float, step: float,
          t_max: float):
    """Step ``k`` of :func:`walk` from ``s`` on the ground slope ``alpha``: ``(strike, row,
    next start)`` (row: tau, u, p, push time, dv, work), or the reason it cannot be walked."""
    try:
        u = float(torque_law(s if noise is None else noise.sensed(s, k), params))
        if noise is not None:
            u = noise.torque(u, k)
    except StepInfeasible as exc:
        return f"torque law {params.torque_law}: {exc}"
    if not math.isfinite(u):
        return f"torque law {params.torque_law} gave a non-finite torque u={u!r}"
    status, tau, y, push = noisy_swing(params, s, u, None if noise is None else noise.push(k),
                                       slope=alpha, step=step, t_max=t_max)
    if status != integrator.STRIKE:
        return Swing(status, tau, y).reason()
    p = float(impulse_law(float(y[1]), params))
    if noise is not None:
        p = noise.impulse(p, k)
    if not math.isfinite(p):
        return f"impulse law gave a non-finite impulse p={p!r}"
    nxt = impact(y, p, params)
    if not np.all(np.isfinite(nxt)):
        return "the impact map gave a non-finite state"
    row = (tau, u, p) + ((push.t, push.dv, push.work) if push else (0.0, 0.0, 0.0))
    return y, row, nxt


def walk(params: WalkerParams, torque_law: TorqueLaw, impulse_law: ImpulseLaw, n_steps: int, *,
         x0: Optional[float] = None, start: Optional[np.ndarray] = None,
         step: float = integrator.DEFAULT_STEP, t_max: float = integrator.DEFAULT_T_MAX,
         progress: Optional[Callable[[int], None]] = None,
         noise: Optional[NoiseStream] = None) -> WalkResult:
    """Walk up to ``n_steps`` steps; stop cleanly at the first step that cannot be walked.

    Parameters
    ----------
    torque_law : callable ``(start_state, params) -> u``
        May raise :class:`StepInfeasible` with a reason.
    impulse_law : callable ``(theta_dot_minus, params) -> p``, e.g. (6).
    start : ndarray, shape (4,), optional
        Start state of step 0; default :func:`initial_state` with ``x0``.
    noise : NoiseStream, optional
        :mod:`biped_sim.model.noise`: the law sees the sensed start state, the plant applies
        the noisy torque and impulse; ``u`` and ``p`` of the result are what it applied. Each
        step is walked on its ground slope (``start`` rows in that step's frame) with its push;
        ``extra`` holds ``ground_slope`` per start row (the slope its frame is measured from:
        step k's ground) and ``push_time``, ``push_dv``, ``push_work`` per step.
        Default: walk 0 of ``Noise.of(params)`` when a noise field is on.

    Returns
    -------
    WalkResult
        Never contains NaN: a non-finite torque, impulse or state ends the walk as a fall
        with the step index and the reason.
    """
    if n_steps < 0:
        raise ValueError(f"n_steps={n_steps!r} is not accepted: a whole number >= 0 is needed")
    if noise is None and params.noisy:
        noise = stream(params, 0)
    starts = np.empty((n_steps + 1, 4))
    strikes = np.empty((n_steps, 4))
    rows = np.zeros((n_steps, 6))          # tau, u, p, push t, push dv, push work
    frames = np.full(n_steps + 1, params.slope)    # the ground slope each start row is seen from
    s = initial_state(params, x0) if start is None else np.asarray(start, dtype=float).copy()
    starts[0] = s
    reason = None
    alpha_prev = params.slope
    k = 0
    for k in range(n_steps):
        alpha = alpha_prev if noise is None else noise.ground_slope(params.slope, k)
        if k > 0 and alpha != alpha_prev:
            s = starts[k] = turn_frame(s, alpha - alpha_prev)
        frames[k] = alpha
        out = _step(params, s, k, torque_law, impulse_law, noise, alpha, step, t_max)
        if isinstance(out, str):
            reason = out
            break
        strikes[k], rows[k], nxt = out
        starts[k + 1] = s = nxt
        frames[k + 1] = alpha_prev = alpha
        if progress is not None:
            progress(k + 1)
    else:
        k = n_steps
    walked = k
    extra = {}
    if noise is not None:
        extra = dict(ground_slope=frames[:walked + 1].copy(), push_time=rows[:walked, 3].copy(),
                     push_dv=rows[:walked, 4].copy(), push_work=rows[:walked, 5].copy())
    return WalkResult(params=params, start=starts[:walked + 1].copy(), strike=strikes[:walked].copy(),
                      tau=rows[:walked, 0].copy(), u=rows[:walked, 1].copy(),
                      p=rows[:walked, 2].copy(), extra=extra,
                      fell=reason is not None, fall_step=walked if reason is not None else None,
                      fall_reason=(f"step {walked}: {reason}" if reason is not None else None),
                      steps_requested=n_steps)
