"""Noise of the reference walker, seeded and reproducible (issue 13; Byl & Tedrake, "Metastable
walking machines", IJRR 28(8), 2009).

Per step k of walk i, with ``xi(seed, i, k, j)`` standard normal draws (component j below):

- push-off impulse (j = 5): the plant applies ``p_k + sigma_p xi`` (the controller commands the
  noiseless ``p_k``; ``sigma_p`` in the paper's normalised impulse units, ``p = P sqrt(l/g)``);
- hip torque (j = 4): the plant applies ``u_k + sigma_u xi`` for the whole step (same form);
- sensor (j = 0..3): the torque law sees the step-start state plus ``sigma_s xi`` per component
  ``(theta, theta_dot, gamma, gamma_dot)`` (rad, rad/t_n); the plant goes on from the true state;
- rough terrain (j = 6): step k is walked on the ground slope ``alpha_k = slope + sigma_t xi``:
  the line from its stance foot to its foothold (Byl & Tedrake's rough terrain, as a slope per
  step). Angles are measured from the step's ground normal, so at the start of step k the state
  turns by ``alpha_k - alpha_{k-1}`` (:func:`biped_sim.model.hybrid.turn_frame`; the absolute
  angles ``theta - alpha`` are continuous); gravity along the slope as in (1) with ``slope``;
- random pushes (j = 7): once per step a horizontal push on the hip of impulse
  ``m_H sigma_h xi`` (``sigma_h`` in sqrt(g l): the velocity it would give a free hip; forward
  positive) at ``t = U tau_0``, ``U`` uniform on (0, 1) (the second normal of the same
  Box-Muller pair, through the normal CDF), ``tau_0`` the step's duration without the push
  (:func:`biped_sim.model.hybrid.push_jump` has the jump).

The counter of a draw is ``8 step + j``: the eight components fill it (a ninth source needs
another layout, or it would share the next step's draws).

**The draws are counter-based**: ``xi(seed, i, k, j)`` is a pure function of its four integers
(two SplitMix64 hashes of the counter, Box-Muller), so walk i is the same in any batch, on any
worker and in any order, and one kind of noise never shifts another's draws. Why not numpy's
Generator: one seeded PCG64 per walk cost 80 % of the batched walker's time (0.17 of 0.21 s for
4000 walks of ~100 steps, SeedSequence creation; scripts/bench_mfpt.py); a counter needs no state.
Cross-tested against scipy's normal distribution (moments, Kolmogorov-Smirnov, independence
of neighbouring counters: tests/unit/test_mfpt.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from biped_sim.model.params import (NOISE_FIELDS, SENSOR_NOISE_FIELDS, WalkerParams,
                                    check_value)


@dataclass(frozen=True)
class Noise:
    """Standard deviations of the module's noise sources and the seed of their generator
    (the noise fields of :class:`~biped_sim.model.params.WalkerParams`, :meth:`of`)."""

    impulse: float = 0.0
    torque: float = 0.0
    sensor: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    seed: int = 0
    terrain: float = 0.0
    push: float = 0.0

    def __post_init__(self) -> None:
        sensor = tuple(float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v
                       for v in self.sensor)
        if len(sensor) != 4:
            raise ValueError(f"noise_sensor={self.sensor!r} is not accepted: four standard "
                             "deviations (theta, theta_dot, gamma, gamma_dot) are needed")
        object.__setattr__(self, "sensor", sensor)
        for name, v in self.as_dict().items():
            check_value(name, v)

    @classmethod
    def of(cls, params) -> "Noise":
        """The noise of a :class:`~biped_sim.model.params.WalkerParams`."""
        return cls(impulse=params.noise_impulse, torque=params.noise_torque,
                   sensor=tuple(getattr(params, n) for n in SENSOR_NOISE_FIELDS),
                   seed=params.noise_seed, terrain=params.noise_terrain, push=params.noise_push)

    @property
    def any(self) -> bool:
        return bool(self.impulse or self.torque or any(self.sensor) or self.terrain or self.push)

    def as_dict(self) -> dict:
        """The WalkerParams noise fields (:data:`~biped_sim.model.params.NOISE_FIELDS`)."""
        out = dict(noise_impulse=self.impulse, noise_torque=self.torque,
                   **dict(zip(SENSOR_NOISE_FIELDS, self.sensor)),
                   noise_terrain=self.terrain, noise_push=self.push, noise_seed=self.seed)
        assert tuple(out) == NOISE_FIELDS
        return out


SENSOR, TORQUE, IMPULSE, TERRAIN, PUSH = 0, 4, 5, 6, 7    # the components j of xi(seed, walk, step, j)


def xi_pair(seed: int, walk: int, step: int, comp: int) -> tuple[float, float]:
    """The two independent standard normal draws ``(seed, walk, step, comp)`` of one Box-Muller
    pair (all integers >= 0); :func:`xi` is the first. The generator is
    :func:`biped_sim.model.draws.xi_pair` (numba, imported on the first draw: a walk without
    noise never imports numba)."""
    from biped_sim.model import draws
    return draws.xi_pair(seed, walk, step, comp)


def xi(seed: int, walk: int, step: int, comp: int) -> float:
    """The standard normal draw ``(seed, walk, step, comp)`` (all integers >= 0)."""
    from biped_sim.model import draws
    return draws.xi(seed, walk, step, comp)


@dataclass
class NoiseStream:
    """The draws of walk ``walk`` (:func:`stream`); ``k`` is the step."""

    noise: Noise
    walk: int = 0

    def sensed(self, state: np.ndarray, k: int) -> np.ndarray:
        """The step-start state the torque law sees."""
        if not any(self.noise.sensor):
            return state
        d = [sig * xi(self.noise.seed, self.walk, k, SENSOR + j) if sig else 0.0
             for j, sig in enumerate(self.noise.sensor)]
        return state + np.array(d)

    def torque(self, u: float, k: int) -> float:
        if not self.noise.torque:
            return u
        return u + self.noise.torque * xi(self.noise.seed, self.walk, k, TORQUE)

    def impulse(self, p: float, k: int) -> float:
        if not self.noise.impulse:
            return p
        return p + self.noise.impulse * xi(self.noise.seed, self.walk, k, IMPULSE)

    def ground_slope(self, slope: float, k: int) -> float:
        """The ground slope ``alpha_k`` step ``k`` is walked on (``slope``: the nominal one)."""
        if not self.noise.terrain:
            return slope
        return slope + self.noise.terrain * xi(self.noise.seed, self.walk, k, TERRAIN)

    def push(self, k: int) -> Optional[tuple[float, float]]:
        """Step ``k``'s push: ``(U, dv)``, the fraction of the unpushed step time at which it
        comes and its impulse over m_H (None without pushes)."""
        if not self.noise.push:
            return None
        z_dv, z_t = xi_pair(self.noise.seed, self.walk, k, PUSH)
        return 0.5 * math.erfc(-z_t / math.sqrt(2.0)), self.noise.push * z_dv


def warm_up(noise) -> None:
    """Load the generator's kernels now when ``noise`` (a :class:`Noise` or a WalkerParams)
    draws anything: a node's start, not its first step, pays numba (import and target
    context, about a second). Without noise nothing is loaded."""
    s = stream(noise)
    if s is not None:
        xi_pair(0, 0, 0, PUSH)
        xi(0, 0, 0, SENSOR)


def stream(noise, walk_index: int = 0) -> Optional[NoiseStream]:
    """The draws of walk ``walk_index`` under ``noise`` (a :class:`Noise`, or the noise fields of
    a :class:`~biped_sim.model.params.WalkerParams`); None without noise."""
    if isinstance(noise, WalkerParams):
        noise = Noise.of(noise)
    if noise is None or not noise.any:
        return None
    return NoiseStream(noise, int(walk_index))


def parse_sensor(text: str) -> tuple[float, float, float, float]:
    """``--noise-sensor``: one number (all four components) or four, comma-separated."""
    parts: Sequence[str] = [t for t in text.split(",") if t.strip()]
    try:
        vals = [float(t) for t in parts]
    except ValueError:
        raise ValueError(f"--noise-sensor {text!r} is not accepted: one standard deviation or four "
                         "(theta, theta_dot, gamma, gamma_dot), comma-separated") from None
    if len(vals) == 1:
        vals *= 4
    if len(vals) != 4:
        raise ValueError(f"--noise-sensor {text!r} is not accepted: one standard deviation or four "
                         "(theta, theta_dot, gamma, gamma_dot), comma-separated")
    return tuple(vals)
