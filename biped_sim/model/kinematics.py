"""Where the walker is in the world frame (x forward along the walk, z up). Pure, no ROS.

Both angles are measured from the ground normal, positive when the foot is ahead of the
hip: a foot sits at ``hip + l (sin phi, -cos phi)``. The stance foot is fixed at
``(x_f, 0)``; at heel strike (``theta = -beta/2``, ``gamma = +beta/2``) the swing foot lands
``2 l sin(beta/2)`` ahead and becomes the next stance foot (impact map (2)).

On a slope ``alpha`` (downhill along the walk) these are coordinates along the slope and along
its normal; :func:`on_slope` turns them into the level world frame. On rough terrain
(:mod:`biped_sim.model.noise`) every step has its own slope: :func:`in_world` places a point of
the step's frame from the stance foot's world position, and :func:`along_ground` moves along it.
"""
from __future__ import annotations

import math


def hip(theta: float, foot_x: float, leg_length: float) -> tuple[float, float]:
    """Hip position ``(x, z)`` over the stance foot at ``(foot_x, 0)``."""
    return foot_x - leg_length * math.sin(theta), leg_length * math.cos(theta)


def swing_foot(theta: float, gamma: float, foot_x: float, leg_length: float) -> tuple[float, float]:
    """Swing-foot position ``(x, z)`` (z may dip below 0: the model ignores scuffing)."""
    hx, hz = hip(theta, foot_x, leg_length)
    return hx + leg_length * math.sin(gamma), hz - leg_length * math.cos(gamma)


def next_stance_foot(theta_minus: float, gamma_minus: float, foot_x: float,
                     leg_length: float) -> float:
    """x of the new stance foot after heel strike: where the swing foot touched down."""
    return swing_foot(theta_minus, gamma_minus, foot_x, leg_length)[0]


def on_slope(x: float, z: float, slope: float) -> tuple[float, float]:
    """World ``(X, Z)`` of the slope-frame point ``(x, z)`` (x along the slope, downhill for
    ``slope > 0``; z along its normal); the identity on level ground."""
    if slope == 0.0:
        return x, z
    c, s = math.cos(slope), math.sin(slope)
    return x * c + z * s, -x * s + z * c


def along_ground(origin: tuple[float, float], distance: float, slope: float) -> tuple[float, float]:
    """The world point ``distance`` along a ground of slope ``slope`` from ``origin`` (X, Z)."""
    return origin[0] + distance * math.cos(slope), origin[1] - distance * math.sin(slope)


def in_world(x: float, z: float, foot_x: float, foot_world: tuple[float, float],
             slope: float) -> tuple[float, float]:
    """World ``(X, Z)`` of the step-frame point ``(x, z)`` (x along the step's ground of slope
    ``slope``, z along its normal) whose stance foot at ``(foot_x, 0)`` sits at ``foot_world``;
    :func:`on_slope` when ``foot_world`` is ``on_slope(foot_x, 0, slope)``."""
    X, Z = on_slope(x - foot_x, z, slope)
    return foot_world[0] + X, foot_world[1] + Z
