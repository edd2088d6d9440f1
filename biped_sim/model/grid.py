"""The sim-time grid a swing phase is published on (pure; no ROS).

``joint_states`` are published at ``t = j / publish_rate`` and ``walker_markers`` at
``t = j / marker_rate`` (``j`` a whole number, ``t`` global sim time in seconds), so the stamps
do not depend on where the steps start. :func:`swing_grid` lists the grid points that fall
strictly inside one swing phase, in the order they are published.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from biped_sim.model.units import NS_PER_S


@dataclass(frozen=True)
class GridPoint:
    """One publication time inside a swing phase.

    Attributes
    ----------
    t_rel : float
        Normalised time since the start of the step (what the integrator samples at).
    ns : int
        Sim-time stamp, integer nanoseconds: ``round(j * 1e9 / rate)``, exact for the grid.
    joint : bool
        True for a ``joint_states`` sample, False for a ``walker_markers`` one.
    """

    t_rel: float
    ns: int
    joint: bool


def rate_points(t0: float, t1: float, rate: float) -> list[tuple[float, int]]:
    """``(t, ns)`` of the points ``t = j / rate`` [s] with ``t0 < t < t1``, increasing.

    ``rate <= 0`` (publication off) gives no points.
    """
    if rate <= 0.0:
        return []
    out = []
    j = math.floor(t0 * rate) + 1
    while True:
        ts = j / rate
        if ts >= t1:
            return out
        if ts > t0:
            out.append((ts, int(round(j * NS_PER_S / rate))))
        j += 1


def swing_grid(t_start: float, tau: float, time_scale: float, publish_rate: float,
               marker_rate: float) -> list[GridPoint]:
    """The ``joint_states`` and ``walker_markers`` points strictly inside one swing phase.

    Parameters
    ----------
    t_start : float
        Normalised sim time of the step start.
    tau : float
        Normalised duration of the swing phase (step start to heel strike).
    time_scale : float
        ``T = sqrt(l/g)``, seconds per unit of normalised time.
    publish_rate, marker_rate : float
        Grid rates in Hz of sim time (``<= 0``: none).

    Returns
    -------
    list of GridPoint
        Sorted by stamp; at equal stamps the ``joint_states`` point comes first.
    """
    t0 = t_start * time_scale
    t1 = (t_start + tau) * time_scale
    points = [GridPoint(ts / time_scale - t_start, ns, joint)
              for rate, joint in ((publish_rate, True), (marker_rate, False))
              for ts, ns in rate_points(t0, t1, rate)]
    points.sort(key=lambda p: (p.ns, not p.joint))
    return points
