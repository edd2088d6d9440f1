"""Issue 13, first part: seeded noise in the reference walker, the batched stride-map walker,
and the MFPT by Monte Carlo and by the Markov chain (Byl & Tedrake 2009).

The agreement test is the issue's: at the paper's parameters (linear plant, exact law) and
sigma_p in {0.03, 0.05}, the chain's MFPT lies inside the Monte Carlo 95 % interval of 4000
walks (seed 1). Measured: 103.48 in [101.48, 107.53] and 30.88 in [29.55, 31.12].
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from biped_controller.laws import impulse, torque_law
from biped_sim.app.mfpt import hybrid_first_passage, mfpt
from biped_sim.model.batch import first_passage
from biped_sim.model.hybrid import walk
from biped_sim.model.noise import Noise, stream
from biped_sim.model.params import WalkerParams
from biped_sim.theory.closed_form import fixed_points
from biped_sim.theory.mfpt import markov_mfpt, monte_carlo_estimate

P = WalkerParams(torque_law="exact")
X01 = fixed_points(P)[0]


@pytest.mark.parametrize("plant,walks", [("linear", 40), ("nonlinear", 25)])
def test_batched_walker_equals_the_hybrid_walker(plant, walks):
    """Same streams, same walks: the numba stride map is the hybrid walker under the exact law
    with impulse noise (every walk's steps to its fall, or to the cap). On the nonlinear plant
    it needs the exact law's bracketed fallback near midstance (Newton's method alone fell
    early in 62 of 200 walks at sigma_p = 0.03); 200 walks there: all equal."""
    prm = P.replace(plant=plant)
    noise = Noise(impulse=0.05, seed=7)
    start = np.array([0.2, X01, -0.2, np.cos(0.4) * X01])
    a_steps, a_fell = first_passage(prm, noise, walks, 60, X01)
    b_steps, b_fell = hybrid_first_passage(prm, noise, walks, 60, start)
    assert np.array_equal(a_steps, b_steps) and np.array_equal(a_fell, b_fell), (a_steps, b_steps)
    assert 0 < a_fell.sum() < walks       # some fell, some reached the cap: both ends covered


def test_the_cubic_plant_leaves_the_stride_map_near_midstance():
    """On the cubic plant (25) the slowest walkable steps have no exact torque (its swing leg
    runs away on the long swing, gamma^3/6): walk 62 of seed 1 at sigma_p = 0.03 falls at step
    18 from x = -0.19977, which (13) still walks; so its MFPT takes the hybrid walker."""
    from biped_sim.app.mfpt import stride_map_holds
    prm = P.replace(plant="cubic")
    assert "cubic" in stride_map_holds(prm, Noise(impulse=0.03, seed=1))
    start = np.array([0.2, X01, -0.2, np.cos(0.4) * X01])
    r = walk(prm, torque_law("exact"), impulse, 100, start=start,
             noise=stream(Noise(impulse=0.03, seed=1), 62))
    assert r.fall_step == 18 and "no torque" in r.fall_reason and -0.1998 < r.x[-1] < -0.1996
    b_steps, _ = first_passage(prm, Noise(impulse=0.03, seed=1), 1, 100, X01, first_walk=62)
    assert b_steps[0] > 18


@pytest.mark.parametrize("sigma,lo,hi", [(0.03, 90.0, 120.0), (0.05, 25.0, 36.0)])
def test_markov_chain_inside_the_monte_carlo_interval(sigma, lo, hi):
    out = mfpt(P, Noise(impulse=sigma, seed=1), 4000, 100_000)
    assert out["falls"] == 4000 and out["agree"] is True, out
    lo_ci, hi_ci = out["mfpt_ci"]
    assert lo_ci <= out["mfpt_markov"] <= hi_ci
    assert lo < out["mfpt_markov"] < hi                     # the measured magnitude (docstring)
    assert out["mass_below_grid"] < 1e-12                   # the grid's low end is never reached


def test_counter_based_draws_are_standard_normal_and_independent():
    """The hand-written generator (noise.xi, SplitMix64 + Box-Muller) against scipy's normal:
    200,000 draws over walks and steps; moments to 5 standard errors, Kolmogorov-Smirnov at
    the 1e-3 level, neighbouring counters (step k, k+1; walk i, i+1; components) uncorrelated."""
    from scipy import stats
    from biped_sim.model.noise import xi
    z = np.array([[xi(1, i, k, 5) for k in range(400)] for i in range(500)])
    n = z.size
    assert abs(z.mean()) < 5 / np.sqrt(n) and abs(z.var() - 1.0) < 5 * np.sqrt(2.0 / n)
    assert abs(stats.skew(z.ravel())) < 5 * np.sqrt(6.0 / n)
    assert stats.kstest(z.ravel(), "norm").pvalue > 1e-3
    for a, b in ((z[:, :-1], z[:, 1:]), (z[:-1], z[1:])):
        assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 5 / np.sqrt(a.size)
    other = np.array([[xi(1, i, k, 4) for k in range(400)] for i in range(500)])
    assert abs(np.corrcoef(z.ravel(), other.ravel())[0, 1]) < 5 / np.sqrt(n)
    assert xi(1, 2, 3, 5) == xi(1, 2, 3, 5) and xi(1, 2, 3, 5) != xi(2, 2, 3, 5)


def test_the_chain_converges_with_its_grid():
    a = markov_mfpt(P, 0.05, X01, cells=1000)["mfpt_markov"]
    b = markov_mfpt(P, 0.05, X01, cells=3000)["mfpt_markov"]
    assert abs(a - b) < 1e-3 * b, (a, b)


def test_noise_is_seeded_and_zero_noise_is_the_plain_walk():
    law = torque_law("exact")
    n = Noise(impulse=0.02, torque=0.01, sensor=(1e-4, 1e-4, 0.0, 0.0), seed=3)
    a = walk(P, law, impulse, 50, noise=stream(n, 5))
    b = walk(P, law, impulse, 50, noise=stream(n, 5))
    c = walk(P, law, impulse, 50, noise=stream(n, 6))
    assert np.array_equal(a.start, b.start) and not np.array_equal(a.start[:5], c.start[:5])
    plain = walk(P, law, impulse, 50)
    quiet = walk(P, law, impulse, 50, noise=stream(Noise(seed=3), 0))
    assert stream(Noise(seed=3), 0) is None and np.array_equal(plain.start, quiet.start)


def test_the_law_sees_the_sensed_state_and_the_plant_the_true_one():
    seen = []

    def law(s, params):
        seen.append(np.array(s))
        return torque_law("exact")(np.asarray(s), params)

    n = Noise(sensor=(0.0, 1e-5, 0.0, 0.0), seed=1)
    r = walk(P, law, impulse, 3, noise=stream(n, 0))
    assert r.steps_walked == 3, r.fall_reason
    for k in range(3):
        d = seen[k] - r.start[k]
        assert d[0] == d[2] == d[3] == 0.0 and 0.0 < abs(d[1]) < 5e-5, d


def test_monte_carlo_estimators():
    est = monte_carlo_estimate(np.array([10, 20, 30]), np.array([True, True, True]))
    assert est["mfpt_monte_carlo"] == 20.0 and est["censored"] == 0
    est = monte_carlo_estimate(np.array([10, 100, 100]), np.array([True, False, False]))
    assert est["mfpt_monte_carlo"] == 210.0 and est["censored"] == 2      # total steps / falls
    lo, hi = est["mfpt_ci"]
    assert lo < 210.0 < hi


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "biped_sim.app.cli", "mfpt", *args],
                          capture_output=True, text=True, timeout=300)


def test_mfpt_json_keys_of_the_issue():
    p = _cli("--plant", "linear", "--law", "exact", "--noise-impulse", "0.05", "--walks", "500",
             "--seed", "1", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    for key in ("mfpt_monte_carlo", "mfpt_ci", "mfpt_markov", "walks", "seed", "parameters"):
        assert key in d, key
    assert d["walks"] == 500 and d["seed"] == 1 and len(d["mfpt_ci"]) == 2


@pytest.mark.parametrize("args,needle", [
    (["--noise-impulse", "-1"], "noise_impulse"),
    (["--noise-sensor", "a,b"], "--noise-sensor 'a,b'"),
    (["--noise-sensor", "0.1,0.1"], "four"),
    (["--walks", "0"], "--walks"),
    (["--noise-impulse", "nan"], "nan"),
])
def test_bad_mfpt_input_is_one_line_exit_2(args, needle):
    p = _cli(*args)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and needle in lines[0], p.stderr
