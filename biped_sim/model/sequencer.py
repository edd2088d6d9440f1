"""The simulator's lockstep step sequence as a pure state machine (no ROS, no wall time).

One step ``k`` of the walk, driven by the commands of a controller:

1. :meth:`StepSequencer.start_step` - the step-start state ``A_k`` is published and the
   sequencer waits for the hip torque (phase ``TORQUE``) stamped with the step-start time;
2. :meth:`StepSequencer.start_swing` - the swing phase of the selected plant ((7), (25) or
   (1)) is integrated with that constant torque to heel strike ``2 theta + beta = 0``
   (:func:`biped_sim.model.hybrid.swing_phase`), and the states on the publication grid
   (:func:`biped_sim.model.grid.swing_grid`) are queued (phase ``PACING``);
3. :meth:`StepSequencer.end_swing` - once the queue is out, the pre-impact state is published
   and the sequencer waits for the heel impulse (phase ``IMPULSE``);
4. :meth:`StepSequencer.impact` and :meth:`StepSequencer.advance` - the impact map (2)-(5)
   with that impulse gives the next step start; the stance foot moves to the old swing foot.

The node that drives it (:mod:`biped_sim.ros.simulator_node`) builds and publishes the
messages, paces the queue against wall time and watches the command timeouts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Optional

import numpy as np

from biped_sim.model import integrator, kinematics
from biped_sim.model.energetics import summary_row
from biped_sim.model.grid import swing_grid
from biped_sim.model.hybrid import (Push, StepInfeasible, Swing, impact, initial_state, noisy_swing,
                                    turn_frame)
from biped_sim.model.noise import stream
from biped_sim.model.params import RunSettings, WalkerParams, check_sampling
from biped_sim.model.plants import plant_id
from biped_sim.model.units import NS_PER_S, Units

#: how many footprints (stance foot positions, the newest last) the walk keeps
FOOTPRINTS = 8


class Phase(StrEnum):
    """Where the lockstep sequence is (the values are the words the node logs)."""

    WAITING = "waiting"        # for the peers, before step 0
    TORQUE = "torque"          # for hip_torque_cmd of the step start
    PACING = "pacing"          # publishing the queued swing samples
    IMPULSE = "impulse"        # for heel_impulse_cmd of the heel strike
    DONE = "done"              # the run is over


@dataclass(frozen=True)
class SwingResult:
    """One integrated swing phase: how it ended, its duration, the pre-impact state, the torque.

    Attributes
    ----------
    status : int
        :data:`biped_sim.model.integrator.STRIKE` or why the step failed (``STATUS_TEXT``).
    tau : float
        Normalised step time (or the time the failure was seen).
    strike : ndarray, shape (4,)
        Pre-impact state ``(theta, theta_dot, gamma, gamma_dot)`` (or the last state reached).
    u : float
        The constant normalised hip torque the plant applied (the command plus its noise).
    push : Push, optional
        The step's random push (:mod:`biped_sim.model.noise`), None without one.
    """

    status: int
    tau: float
    strike: np.ndarray
    u: float
    push: Optional[Push] = None

    @property
    def ok(self) -> bool:
        return self.status == integrator.STRIKE

    def reason(self) -> str:
        """Why the swing phase did not reach heel strike (see :meth:`hybrid.Swing.reason`)."""
        return Swing(self.status, self.tau, self.strike).reason()


@dataclass(frozen=True)
class Sample:
    """A queued swing-phase state on the publication grid."""

    ns: int                    # sim-time stamp, integer nanoseconds
    state: list[float]         # (theta, theta_dot, gamma, gamma_dot), normalised
    joint: bool                # True: joint_states; False: walker_markers


@dataclass(frozen=True)
class StepRecord:
    """A completed step ``k``: start, swing, impulse and the next step's start state."""

    k: int
    t_start: float             # normalised sim time of the step start
    start: np.ndarray          # A_k, shape (4,)
    tau: float
    u: float                   # the torque and the impulse the plant applied (noise included)
    p: float
    strike: np.ndarray         # pre-impact state, shape (4,)
    next_state: np.ndarray     # A_{k+1} = impact map (5) of the pre-impact state (this step's
    slope: float = 0.0         # frame); the ground slope of the step (rough terrain)
    push: Optional[Push] = None

    def summary(self, units: Units, params: WalkerParams) -> list[float]:
        """The ``step_summary`` row in SI units, in the order of ``contract.SUMMARY_FIELDS``:
        ``k, t_start [s], x [rad/s], y [rad/s], tau [s], u [N m], P [N s], theta0, gamma0``,
        then the step's energetics (``contract.ENERGY_FIELDS``, :mod:`biped_sim.model.energetics`)
        and its noise (``contract.NOISE_SUMMARY_FIELDS``: ground slope [rad], push time [s] from
        the step start, its impulse over m_H [m/s] and its work [J]; 0 without)."""
        T = units.time
        s = self.start
        push = self.push
        w = push.work if push else 0.0
        e = params.hip_mass * params.gravity * params.leg_length
        return [float(self.k), self.t_start * T, s[1] / T, s[3] / T, self.tau * T,
                self.u * units.torque, self.p * units.impulse, float(s[0]), float(s[2])] + (
            summary_row(params, s, self.strike, self.next_state, self.u, self.p, self.tau,
                        slope=self.slope, next_slope=self.slope, push_work=w)) + [
            self.slope, push.t * T if push else 0.0,
            push.dv * math.sqrt(params.gravity * params.leg_length) if push else 0.0, w * e]


class StepSequencer:
    """The lockstep walk of the simulator: phase, step count, sim time, state, footprints.

    Parameters
    ----------
    params : WalkerParams
        The plant side of the parameter table (the laws belong to the controller).
    settings : RunSettings
        Steps, publication rates, integrator step, timeouts.
    """

    def __init__(self, params: WalkerParams, settings: RunSettings) -> None:
        check_sampling(params, settings)
        self.params = params
        self.settings = settings
        self._set_model()
        self._pending: Optional[tuple[WalkerParams, RunSettings]] = None
        self.k = 0
        self.t_n = 0.0                     # sim time of the step start, normalised
        self.state = initial_state(params)
        self.foot_x = 0.0                  # stance foot position along the ground [m]
        self.ground = params.slope         # the current step's ground slope [rad] (enter_step)
        self.foot_world = (0.0, 0.0)       # the stance foot in the world frame (X, Z) [m]
        self.footprints: list[tuple[float, float]] = [self.foot_world]
        self.phase = Phase.WAITING
        self.awaited_ns: Optional[int] = None
        self.swing: Optional[SwingResult] = None
        self._queue: list[Sample] = []     # newest last: pop() takes the next one

    def _set_model(self) -> None:
        self.units = Units.of(self.params)
        self.plant_index = plant_id(self.params.plant)
        self.noise = stream(self.params, 0)     # None without noise

    # -- parameters ------------------------------------------------------------------
    def request_update(self, params: WalkerParams, settings: RunSettings) -> None:
        """New parameters, applied from the next step start (:meth:`take_update`); a
        ValueError (:func:`~biped_sim.model.params.check_sampling`) refuses them."""
        check_sampling(params, settings)
        self._pending = (params, settings)

    def take_update(self) -> bool:
        """Apply a pending update; True if there was one."""
        if self._pending is None:
            return False
        (self.params, self.settings), self._pending = self._pending, None
        self._set_model()
        return True

    # -- the step ----------------------------------------------------------------------
    @property
    def walked_all(self) -> bool:
        """Every requested step is walked (the state after the last impact starts no step)."""
        return self.k >= self.settings.steps

    def stamp_ns(self, t_n: float) -> int:
        return self.units.stamp_ns(t_n)

    def enter_step(self) -> None:
        """Step ``k`` begins (after :meth:`take_update`, from :meth:`start_step`): its
        ground slope (rough terrain: ``slope + sigma_t xi_k``, :mod:`biped_sim.model.noise`),
        and the state turned into its frame, as :func:`biped_sim.model.hybrid.walk` does."""
        alpha = (self.params.slope if self.noise is None
                 else self.noise.ground_slope(self.params.slope, self.k))
        if self.k > 0 and alpha != self.ground:
            self.state = turn_frame(self.state, alpha - self.ground)
        self.ground = alpha

    def start_step(self) -> int:
        """Enter step ``k`` (:meth:`enter_step`: its ground, its frame) and wait for its
        torque; the step-start stamp [ns] the torque must carry (the node publishes the
        start after this)."""
        self.enter_step()
        return self._await(Phase.TORQUE, self.stamp_ns(self.t_n))

    def _await(self, phase: Phase, ns: int) -> int:
        self.phase = phase
        self.awaited_ns = ns
        return ns

    def accepts(self, phase: Phase, ns: int) -> bool:
        """A command of ``phase`` stamped ``ns`` is the one awaited."""
        return self.phase == phase and ns == self.awaited_ns

    def start_swing(self, u: float) -> SwingResult:
        """Integrate the swing with torque ``u`` to heel strike; queue the grid samples.

        The samples are the states at the ``joint_states`` and ``walker_markers`` grid points
        strictly inside the swing (:func:`biped_sim.model.grid.swing_grid`).
        """
        k, noise, h = self.k, self.noise, self.settings.integrator_step
        if noise is not None:
            u = noise.torque(u, k)
        status, tau, strike, push = noisy_swing(self.params, self.state, u,
                                                None if noise is None else noise.push(k),
                                                slope=self.ground, step=h)
        self.swing = SwingResult(status, tau, np.asarray(strike, dtype=float), u, push)
        points = swing_grid(self.t_n, tau, self.units.time, self.settings.publish_rate,
                            self.settings.marker_rate)
        times = np.array([p.t_rel for p in points])
        cut = int(np.searchsorted(times, push.t)) if push else len(points)
        rows = (integrator.sample(self.plant_index, self.state, u, times[:cut], step=h,
                                  slope=self.ground).tolist() if cut else [])
        if cut < len(points):           # after the push: from the pushed state
            rows += integrator.sample(self.plant_index, push.after, u, times[cut:] - push.t,
                                      step=h, slope=self.ground).tolist()
        self._queue = [Sample(p.ns, rows[i], p.joint) for i, p in enumerate(points)]
        self._queue.reverse()
        self.phase = Phase.PACING
        return self.swing

    @property
    def step_start_s(self) -> float:
        """Sim time [s] of the current step start."""
        return self.t_n * self.units.time

    def next_sample(self, until_s: Optional[float] = None) -> Optional[Sample]:
        """Take the next queued sample if its stamp is at or before ``until_s`` [s] of sim time
        (``None``: no bound); ``None`` when the queue is empty or the next one is not due."""
        if not self._queue or (until_s is not None and self._queue[-1].ns / NS_PER_S > until_s):
            return None
        return self._queue.pop()

    def swing_due(self, until_s: Optional[float] = None) -> bool:
        """Every sample is out and the heel strike is at or before ``until_s`` [s] (None: now)."""
        if self._queue:
            return False
        return until_s is None or (self.t_n + self.swing.tau) * self.units.time <= until_s

    def end_swing(self) -> Optional[int]:
        """After the swing: wait for the heel impulse; the strike stamp [ns] it must carry.

        ``None`` if the swing did not reach heel strike (:meth:`SwingResult.reason` says why).
        """
        if not self.swing.ok:
            return None
        return self._await(Phase.IMPULSE, self.stamp_ns(self.t_n + self.swing.tau))

    def impact(self, p: float) -> StepRecord:
        """The impact map (2)-(5) with the normalised impulse ``p`` (the command; the plant adds
        its noise): the completed step (its next start in this step's frame: the next step turns
        it, :meth:`enter_step`).

        Raises
        ------
        StepInfeasible
            A non-finite impulse or post-impact state (the message is the reason).
        """
        if not math.isfinite(p):
            raise StepInfeasible(f"impulse law gave a non-finite impulse p={p!r}")
        sw, noise = self.swing, self.noise
        if noise is not None:
            p = noise.impulse(p, self.k)
        nxt = impact(sw.strike, p, self.params)
        if not np.all(np.isfinite(nxt)):
            raise StepInfeasible("the impact map gave a non-finite state")
        return StepRecord(self.k, self.t_n, self.state, sw.tau, sw.u, p, sw.strike, nxt,
                          self.ground, sw.push)

    def advance(self, record: StepRecord) -> None:
        """Step ``k`` is done: the stance foot moves to the swing foot, ``k + 1`` starts."""
        y = record.strike
        x_new = kinematics.next_stance_foot(float(y[0]), float(y[2]), self.foot_x,
                                            self.params.leg_length)
        self.foot_world = kinematics.along_ground(self.foot_world, x_new - self.foot_x,
                                                  record.slope)
        self.foot_x = x_new
        self.footprints = (self.footprints + [self.foot_world])[-FOOTPRINTS:]
        self.k += 1
        self.t_n += record.tau
        self.state = record.next_state

    # -- ending ------------------------------------------------------------------------
    def finish(self, state: str, message: str) -> dict[str, Any]:
        """End the run: phase ``DONE``, queue dropped; the outcome (``state`` one of
        ``contract.FINAL_STATES``) with the steps walked and, for a fall, where and why."""
        self.phase = Phase.DONE
        self._queue = []
        fell = state == "fell"
        return dict(state=state, message=message, steps_walked=self.k, fell=fell,
                    fall_step=self.k if fell else None, fall_reason=message if fell else None)
