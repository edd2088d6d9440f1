"""The counter-based normal draws of :mod:`biped_sim.model.noise` (numba; the docstring there
has the scheme and its cross-tests): compiled code calls these (:mod:`biped_sim.model.batch`),
Python code calls :func:`biped_sim.model.noise.xi`, which imports this module on first use."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


@njit(cache=True)
def _mix(z):
    """SplitMix64's finaliser (Steele, Lea & Flood 2014), uint64 -> uint64."""
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def xi_pair(seed, walk, step, comp):
    """The two independent standard normal draws ``(seed, walk, step, comp)`` of one Box-Muller
    pair (all integers >= 0); :func:`xi` is the first."""
    key = _mix(np.uint64(seed) * _GOLDEN + np.uint64(1))
    key = _mix(key ^ (np.uint64(walk) * _GOLDEN))
    key = _mix(key ^ (np.uint64(step) * np.uint64(8) + np.uint64(comp)))
    h1 = _mix(key ^ np.uint64(0x632BE59BD9B4E019))
    h2 = _mix(key ^ np.uint64(0x8CB92BA72F3D8DD7))
    u1 = (np.float64(h1 >> np.uint64(11)) + 0.5) * 1.1102230246251565e-16   # (0, 1)
    u2 = np.float64(h2 >> np.uint64(11)) * 1.1102230246251565e-16            # [0, 1)
    r = math.sqrt(-2.0 * math.log(u1))
    return r * math.cos(2.0 * math.pi * u2), r * math.sin(2.0 * math.pi * u2)


@njit(cache=True)
def xi(seed, walk, step, comp):
    """The standard normal draw ``(seed, walk, step, comp)`` (all integers >= 0)."""
    return xi_pair(seed, walk, step, comp)[0]
