"""The mean first-passage time of a noisy walk, by Monte Carlo and by the Markov chain of the
stochastic stride map (issue 13; :mod:`biped_sim.theory.mfpt`, :mod:`biped_sim.model.noise`).

Monte Carlo, two ways with the same noise streams (walk i's draws are the counter-based
``xi(seed, i, k, j)`` of :mod:`biped_sim.model.noise`):

- the **batched stride-map walker** (:mod:`biped_sim.model.batch`, numba) when it is exactly
  the hybrid walker: the paper's walker under the ``exact`` law with impulse noise only;
- the **hybrid walker** (:func:`biped_sim.model.hybrid.walk`, one walk at a time) otherwise:
  any plant, law and noise, slower.

The Markov chain holds where the stride map (13) does (the same case as the batched walker);
elsewhere ``mfpt_markov`` is None and ``markov_note`` says why.
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable, Optional

import numpy as np

from biped_controller.laws import impulse, torque_law
from biped_sim.model import noise as noise_mod
from biped_sim.model.batch import first_passage
from biped_sim.model.hybrid import initial_state, walk
from biped_sim.model.params import WalkerParams
from biped_sim.theory.floquet import find_fixed_point
from biped_sim.theory.mfpt import markov_mfpt, monte_carlo_estimate


def stride_map_holds(params: WalkerParams, noise: noise_mod.Noise) -> Optional[str]:
    """None when the noisy walk is the stochastic stride map (13); else the reason it is not."""
    if not params.paper_walker:
        return "the stride map (13) is the paper's walker's (guard fixed, slope 0)"
    if params.torque_law != "exact":
        return f"only the exact law keeps every step on (13) (law {params.torque_law})"
    if params.plant == "cubic":
        return ("on the cubic plant (25) the slowest walkable steps have no exact torque (its "
                "swing leg runs away on the long swing), so the walk leaves (13) near midstance")
    if noise.torque or any(noise.sensor) or noise.terrain or noise.push:
        return ("torque, sensor, terrain or push noise moves the walk off (13) (impulse noise "
                "only)")
    return None


def start_state(params: WalkerParams) -> tuple[np.ndarray, str]:
    """The period-1 fixed point of the walker's return map (Newton), or x0's start state."""
    res = find_fixed_point(params, torque_law(params.torque_law), impulse)
    if res.converged:
        return res.fixed_point, "the period-1 fixed point of the return map"
    return initial_state(params), f"x0's start state (no fixed point: {res.message})"


def hybrid_first_passage(params: WalkerParams, noise: noise_mod.Noise, walks: int,
                         max_steps: int, start: np.ndarray,
                         progress: Optional[Callable[[int], None]] = None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Steps walked and fell of each walk, by the hybrid walker with the noise streams."""
    law = torque_law(params.torque_law)
    steps = np.zeros(walks, dtype=np.int64)
    fell = np.zeros(walks, dtype=bool)
    for i in range(walks):
        r = walk(params, law, impulse, max_steps, start=start, noise=noise_mod.stream(noise, i))
        steps[i], fell[i] = r.steps_walked, r.fell
        if progress is not None:
            progress(i + 1)
    return steps, fell


def mfpt(params: WalkerParams, noise: noise_mod.Noise, walks: int, max_steps: int, *,
         cells: int = 2000, progress: Optional[Callable[[int], None]] = None,
         from_x0: bool = False) -> dict[str, Any]:
    """Both estimates side by side (the JSON of ``biped-walk mfpt``), from the period-1 fixed
    point (or, ``from_x0``, from x0's start state ``(beta/2, x0, -beta/2, cos(beta) x0)``)."""
    start, start_note = ((initial_state(params), "x0's start state (--x0)") if from_x0
                         else start_state(params))
    why = stride_map_holds(params, noise)
    t0 = time.monotonic()
    if why is None:
        steps, fell = first_passage(params, noise, walks, max_steps, float(start[1]))
        path = "batched stride-map walker (model/batch.py): exactly the hybrid walker here"
    else:
        steps, fell = hybrid_first_passage(params, noise, walks, max_steps, start, progress)
        path = "hybrid walker (model/hybrid.py), one walk at a time"
    t_mc = time.monotonic() - t0
    out: dict[str, Any] = monte_carlo_estimate(steps, fell)
    out.update(monte_carlo_path=path, monte_carlo_s=round(t_mc, 3), start=start.tolist(),
               start_note=start_note, seed=noise.seed, max_steps=max_steps,
               noise=noise.as_dict(), parameters=params.as_dict())
    if why is None and noise.impulse > 0.0:
        t0 = time.monotonic()
        mk = markov_mfpt(params, noise.impulse, float(start[1]), cells=cells)
        out.update(mk, markov_s=round(time.monotonic() - t0, 3), markov_note=None)
    else:
        out.update(mfpt_markov=None, markov_note=why or "no impulse noise: the chain has no "
                   "first passage")
    out["agree"] = (None if out.get("mfpt_markov") is None or out["mfpt_monte_carlo"] is None
                    else bool(out["mfpt_ci"][0] <= out["mfpt_markov"] <= out["mfpt_ci"][1]))
    return out


def ratio_text(v: Optional[float]) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.6g}"
