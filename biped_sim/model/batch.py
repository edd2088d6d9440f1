"""The batched Monte Carlo walker: many noisy walks of the stride map (13) at once (issue 13).

Under the ``exact`` law a plant walks the stride map (13) exactly wherever the law has a torque
(the swing leg is placed at ``+beta/2`` at the strike, and the stance energy is symmetric, so
``theta_dot- = x_k``): every walkable step of the linear and the nonlinear plant (the latter
with the law's bracketed fallback near midstance), not the cubic plant's slowest steps, whose
swing leg runs away (:func:`biped_sim.app.mfpt.stride_map_holds`); and
the impulse noise of :mod:`biped_sim.model.noise` enters (3) additively:

    x_{k+1} = cos(beta) x_k + S (a x_k^2 + c + sigma_p xi_k),   S = sin(beta) / (l m_H)

A step from ``x_k`` can be walked iff ``x_k < -x_crit`` (the plant's midstance speed,
:func:`biped_sim.model.plants.midstance_speed`; (16) on the linear plant). So for impulse noise
alone this kernel *is* the hybrid walker of that law on those plants, step for step: walk i draws
its ``xi_k`` from the same counter-based draws ``xi(seed, i, k, impulse)`` as
:func:`biped_sim.model.noise.stream` (test ``test_batched_walker_equals_the_hybrid_walker``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from biped_sim.model.draws import xi
from biped_sim.model.noise import IMPULSE, Noise
from biped_sim.model.params import WalkerParams
from biped_sim.model.plants import midstance_speed

@njit(cache=True)
def _walks(x0, first_walk, walks, max_steps, seed, cb, S, a, c, sig, xcrit, steps, fell):
    """Walk i from x0 to its first start it cannot walk (fell) or to max_steps (censored)."""
    for i in range(walks):
        v = x0
        k = 0
        while k < max_steps and v < -xcrit:
            v = cb * v + S * (a * v * v + c + sig * xi(seed, first_walk + i, k, IMPULSE))
            k += 1
        steps[i] = k
        fell[i] = not v < -xcrit


def first_passage(params: WalkerParams, noise: Noise, walks: int, max_steps: int,
                  x0: float, *, first_walk: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Steps walked by each of ``walks`` walks from ``x0`` (walk indices ``first_walk`` on, the
    draws of :func:`biped_sim.model.noise.xi`) and whether it fell (False: still walking after
    ``max_steps``, censored)."""
    steps = np.zeros(walks, dtype=np.int64)
    fell = np.zeros(walks, dtype=np.bool_)
    _walks(float(x0), int(first_walk), int(walks), int(max_steps), int(noise.seed),
           math.cos(params.strike_angle), params.impulse_scale, params.impulse_gain_a,
           params.impulse_offset_c, noise.impulse, midstance_speed(params.plant, params.strike_angle),
           steps, fell)
    return steps, fell
