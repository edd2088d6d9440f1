"""Units at the ROS boundary: the paper's normalised time against REP 103 SI units.

The model (1), (7), (25) runs in normalised time ``t_n = t / T`` with ``T = sqrt(l/g)``
(:attr:`~biped_sim.model.params.WalkerParams.time_scale`). On the wire (``msg_configs/topics.yaml``)
everything is SI:

- time ``t [s] = t_n T``; angular rates ``w [rad/s] = w_n / T``; angles unchanged;
- hip torque ``tau [N m] = u m g l``: the swing-leg equation of (1) is Newton's law for the
  foot mass divided by ``m l^2`` with time scaled by ``T``, so ``u = tau T^2 / (m l^2)``;
- heel impulse ``P [N s] = p / T``: the impact map (3) adds ``sin(beta) p / (l m_H)`` to the
  normalised rate, while an impulse ``P`` along the trailing leg adds
  ``sin(beta) P / (m_H l)`` rad/s, i.e. ``sin(beta) P T / (m_H l)`` in normalised rate; so
  ``p = P T``. (MODEL.md's ``p = P / sqrt(l/g)`` would make ``p / (l m_H)`` carry units of
  1/s^2; the dimensionally consistent reading is ``p = P sqrt(l/g)``.)

Pure functions, no ROS.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biped_sim.model.params import WalkerParams

NS_PER_S = 1_000_000_000
S_PER_NS = 1.0 / NS_PER_S      # the same float as the literal 1e-9


@dataclass(frozen=True)
class Units:
    """Conversion factors for one parameter set (see the module docstring for the derivation)."""

    time: float       # s per unit of normalised time, T = sqrt(l/g)
    torque: float     # N m per unit of u, m g l
    impulse: float    # N s per unit of p, 1/T

    @classmethod
    def of(cls, params: WalkerParams) -> "Units":
        T = params.time_scale
        return cls(time=T, torque=params.foot_mass * params.gravity * params.leg_length,
                   impulse=1.0 / T)

    # -- model (normalised) -> wire (SI) ------------------------------------------------
    def seconds(self, t_n: float) -> float:
        return t_n * self.time

    def stamp_ns(self, t_n: float) -> int:
        """Sim time in integer nanoseconds (what ``builtin_interfaces/Time`` holds)."""
        return int(round(t_n * self.time * NS_PER_S))

    def state_si(self, state) -> tuple[list[float], list[float]]:
        """``(theta, theta_dot, gamma, gamma_dot)`` -> positions [rad] and velocities [rad/s]."""
        th, thd, ga, gad = (float(v) for v in state)
        return [th, ga], [thd / self.time, gad / self.time]

    # -- wire (SI) -> model -------------------------------------------------------------
    def state_model(self, position, velocity) -> np.ndarray:
        """Positions [rad] and velocities [rad/s] of [stance_leg, swing_leg] -> model state."""
        return np.array([float(position[0]), float(velocity[0]) * self.time,
                         float(position[1]), float(velocity[1]) * self.time])

    def u_from_torque(self, torque_nm: float) -> float:
        return torque_nm / self.torque

    def p_from_impulse(self, impulse_ns: float) -> float:
        return impulse_ns / self.impulse


def split_ns(ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> ``(sec, nanosec)`` of ``builtin_interfaces/Time``."""
    return ns // NS_PER_S, ns % NS_PER_S


def join_ns(sec: int, nanosec: int) -> int:
    """``(sec, nanosec)`` of ``builtin_interfaces/Time`` -> integer nanoseconds (inverse of
    :func:`split_ns`)."""
    return int(sec) * NS_PER_S + int(nanosec)
