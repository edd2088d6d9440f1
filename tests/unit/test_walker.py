"""Long walks of the reference walker; clean fall reports; multipliers seen in the walks."""
import math

import numpy as np
import pytest

from biped_controller.laws import impulse, torque_law
from biped_sim.model.hybrid import walk
from biped_sim.model.params import PLANTS, WalkerParams
from biped_sim.theory.closed_form import stride_map, theory

P = WalkerParams()
TH = theory(P)


def run(plant, law, n, **kw):
    q = P.replace(plant=plant, torque_law=law, **{k: v for k, v in kw.items() if k != "x0"})
    return walk(q, torque_law(law), impulse, n, x0=kw.get("x0"))


@pytest.mark.parametrize("plant", PLANTS)
def test_exact_law_walks_1000_steps_on_the_stride_map_13(plant):
    r = run(plant, "exact", 1000)
    assert not r.fell and r.steps_walked == 1000
    # with the swing leg at +beta/2 at every strike, every plant follows (13) exactly
    pred = np.array([stride_map(x, P) for x in r.x[:-1]])
    assert np.max(np.abs(r.x[1:] - pred)) < 1e-11
    # and converges to x01 at the rate |lambda01|^k
    err0 = abs(r.x[0] - TH.x01)
    assert abs(r.x[-1] - TH.x01) < err0 * abs(TH.lambda01) ** 1000 * 10 + 1e-13
    assert np.all(np.isfinite(r.u)) and np.all(np.isfinite(r.p))


def test_measured_law_walks_the_linear_plant():
    r = run("linear", "measured", 1000)
    assert not r.fell and abs(r.x[-1] - TH.x01) < 1e-9


def test_paper_law_on_linear_plant_falls_at_the_step_its_multiplier_predicts():
    # theta0 errors grow by mu = -17.17 a step (tests/unit/test_floquet.py); from round-off 1e-16
    # to the ~1e-2 that tips a step over: about ln(1e14)/ln(17.17) = 11.3 steps
    r = run("linear", "paper", 200)
    assert r.fell and 9 <= r.fall_step <= 16, r.fall_reason
    assert "step" in r.fall_reason and "(11)" in r.fall_reason or "fell back" in r.fall_reason
    dev = np.abs(r.start[:, 0] - 0.2)[1:r.fall_step]
    growth2 = dev[5:] / dev[3:-2]           # over two steps: mu^2 = 294.8
    assert np.all((growth2 > 250) & (growth2 < 340)), growth2


@pytest.mark.parametrize("plant", ["cubic", "nonlinear"])
@pytest.mark.parametrize("law", ["paper", "measured"])
def test_linear_laws_fall_on_nonlinear_plants_at_step_1(plant, law):
    r = run(plant, law, 100)
    assert r.fell and r.fall_step == 1 and r.steps_walked == 1, r.fall_reason


@pytest.mark.parametrize("x0", [-0.19, -0.1, 0.0, 0.3])
def test_x0_that_cannot_walk_is_a_clean_fall_at_step_0(x0):
    r = run("nonlinear", "exact", 10, x0=x0)
    assert r.fell and r.fall_step == 0 and r.steps_walked == 0
    assert r.fall_reason.startswith("step 0:")
    assert r.x.shape == (1,) and r.tau.shape == (0,)


def test_a120_walk_does_not_settle_on_the_papers_period2_orbit():
    q = P.replace(impulse_gain_a=120.0)
    th = theory(q)
    r = walk(q.replace(torque_law="exact"), torque_law("exact"), impulse, 2000,
             x0=th.x01 + 1e-4)
    assert r.fell, "the period-2 orbit has a step below the midstance speed"
    assert max(r.x[-3:]) > -0.2 + 1e-12 or "fell back" in r.fall_reason


def test_walk_json_has_the_documented_keys():
    d = run("linear", "exact", 3).to_json()
    for key in ("steps_walked", "fell", "fall_reason", "x", "tau", "u", "p"):
        assert key in d
    assert len(d["x"]) == 4 and len(d["tau"]) == 3
    assert all(math.isfinite(v) for v in d["x"])
