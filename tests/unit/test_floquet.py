"""Floquet multipliers of the simulated return map against closed forms."""
import math

import numpy as np
import pytest

from biped_controller.laws import impulse, torque_law
from biped_sim.theory.floquet import find_fixed_point
from biped_sim.model.params import PLANTS, WalkerParams
from biped_sim.theory.closed_form import theory

P = WalkerParams()
TH = theory(P)


def fq(plant, law, params=P):
    q = params.replace(plant=plant, torque_law=law)
    return find_fixed_point(q, torque_law(law), impulse)


@pytest.mark.parametrize("plant", PLANTS)
def test_exact_law_multipliers_are_lambda01_and_zeros(plant):
    r = fq(plant, "exact")
    assert r.converged
    fp = np.array([0.2, TH.x01, -0.2, math.cos(0.4) * TH.x01])
    assert np.max(np.abs(r.fixed_point - fp)) < 1e-12
    m = sorted(r.multipliers, key=abs, reverse=True)
    assert abs(m[0] - TH.lambda01) < 1e-7 and max(abs(v) for v in m[1:]) < 1e-7


def test_measured_law_on_linear_plant_same_as_exact():
    a, b = fq("linear", "measured"), fq("linear", "exact")
    assert np.allclose(sorted(np.abs(a.multipliers)), sorted(np.abs(b.multipliers)), atol=1e-9)


def test_paper_law_on_linear_plant_is_unstable_with_closed_form_multiplier():
    r = fq("linear", "paper")
    assert r.converged and not r.stable
    # theta0 direction (12) ignores: mu = d gamma^-/d theta0
    #   = -gamma_dot^-(tau) cosh(tau) / x01 + (cosh(tau) - cos(tau)) / 2   (from (10))
    x, y, tau, u, beta = TH.x01, TH.y01, TH.tau01, TH.u01, 0.4
    gd = (0.75 * beta + u) * math.sin(tau) + (y - x / 2) * math.cos(tau) + x / 2
    mu = -gd * math.cosh(tau) / x + (math.cosh(tau) - math.cos(tau)) / 2
    m = sorted(r.multipliers, key=abs, reverse=True)
    assert abs(m[0] - mu) < 1e-6 and abs(mu - (-17.1697)) < 1e-4
    assert abs(m[1] - TH.lambda01) < 1e-7


@pytest.mark.parametrize("plant", ["cubic", "nonlinear"])
def test_paper_law_on_nonlinear_plants_has_an_unstable_fixed_point(plant):
    r = fq(plant, "paper")
    assert r.converged and not r.stable
    assert abs(r.fixed_point[0] - 0.2) > 1e-4, "theta0 != beta/2: (12) misses the swing leg"
    assert np.max(np.abs(r.multipliers)) > 10


def test_period_doubling_seen_by_the_return_map_at_a1():
    q = P.replace(impulse_gain_a=TH.a1)
    r = fq("nonlinear", "exact", q)
    assert abs(max(r.multipliers, key=abs) + 1) < 1e-6
