"""Torque laws (11)-(12) and the impulse law (6); the impact map (2)-(5)."""
import math

import numpy as np
import pytest

from biped_controller.laws import (exact_torque, impulse, measured_torque, paper_torque,
                                   torque_law)
from biped_sim.model.hybrid import StepInfeasible, impact, initial_state, swing_phase
from biped_sim.model.params import PLANTS, WalkerParams
from biped_sim.theory.closed_form import fixed_points, theory

P = WalkerParams()
BETA = P.strike_angle


@pytest.mark.parametrize("x", [fixed_points(P)[0], -0.21, -0.25, -0.4, -1.0])
def test_measured_equals_paper_at_nominal_start(x):
    s = initial_state(P, x)
    assert abs(measured_torque(s, P) - paper_torque(s, P)) < 1e-13


def test_paper_torque_at_fixed_point_is_u01():
    th = theory(P)
    s = initial_state(P, th.x01)
    assert abs(paper_torque(s, P) - th.u01) < 1e-15


def test_measured_equals_exact_on_linear_plant_off_nominal():
    s = np.array([0.21, -0.23, -0.19, -0.2])
    assert measured_torque(s, P) == exact_torque(s, P)
    sw = swing_phase(P, s, measured_torque(s, P))
    assert abs(sw.strike[2] - BETA / 2) < 1e-12, "measured law puts the swing leg at +beta/2"


@pytest.mark.parametrize("plant", PLANTS)
def test_exact_law_places_swing_leg_at_strike(plant):
    q = P.replace(plant=plant, torque_law="exact")
    for s in (initial_state(P, -0.21), np.array([0.205, -0.22, -0.2, -0.21])):
        u = exact_torque(s, q)
        sw = swing_phase(q, s, u)
        assert sw.ok and abs(sw.strike[2] - BETA / 2) < 1e-12, (plant, sw.strike)


@pytest.mark.parametrize("plant", ["cubic", "nonlinear"])
def test_paper_law_misses_on_nonlinear_plants(plant):
    s = initial_state(P, fixed_points(P)[0])
    sw = swing_phase(P.replace(plant=plant), s, paper_torque(s, P))
    assert abs(sw.strike[2] - BETA / 2) > 1e-3, "(12) assumes the linear swing leg (10)"


def test_paper_law_undefined_where_11_has_no_step_time():
    with pytest.raises(StepInfeasible, match=r"\(11\)"):
        paper_torque(initial_state(P, -0.195), P)
    with pytest.raises(StepInfeasible):
        measured_torque(np.array([0.21, -0.2, -0.2, -0.18]), P)


def test_impulse_law_6():
    assert impulse(-0.2, P) == pytest.approx(117 * 0.04 - 5.5, abs=1e-15)


def test_impact_map_against_3_4_and_matrix_form_5():
    s = np.array([-0.2, -0.21, 0.19, 0.05])
    p = -0.4
    out = impact(s, p, P)
    cb, sb = math.cos(BETA), math.sin(BETA)
    assert out[0] == s[2] and out[2] == s[0]                                    # (2)
    assert out[1] == pytest.approx(cb * s[1] + sb * p / (1 * 10), abs=1e-16)    # (3)
    assert out[3] == pytest.approx(cb * out[1], abs=1e-16)                      # (4)
    h1 = np.array([[0, 0, 1, 0], [0, cb, 0, 0], [1, 0, 0, 0], [0, cb * cb, 0, 0]])
    h2 = np.array([0, sb, 0, cb * sb]) * p / (1 * 10)
    assert np.allclose(out, h1 @ s + h2, rtol=0, atol=1e-16)                    # (5)


def test_torque_law_lookup():
    assert torque_law("exact") is exact_torque
    with pytest.raises(ValueError, match="torque_law='pid'"):
        torque_law("pid")


@pytest.mark.parametrize("plant", ["cubic", "nonlinear"])
@pytest.mark.parametrize("x0", [-0.2001, -0.2003, -0.2008])
def test_exact_torque_near_midstance_where_newton_alone_fails(plant, x0):
    """Slow steps just past the midstance limit: the swing is long and gamma-(u) far from
    affine, so Newton's method from the linear guess ran away (-0.2001: to u = 17.3 on the
    nonlinear plant; the cubic one's state became non-finite). The bracket and Brent's method
    find the torque, checked on the plant's own integrator: gamma- = +beta/2 to 1e-14."""
    from biped_sim.model import integrator as integ
    from biped_sim.model.hybrid import initial_state
    from biped_sim.model.plants import plant_id
    P = WalkerParams(plant=plant, torque_law="exact")
    s = initial_state(P, x0)
    u = exact_torque(s, P)
    status, _, y = integ.integrate_to_guard(plant_id(plant), s, u, P.strike_angle)
    assert status == integ.STRIKE and abs(y[2] - 0.5 * P.strike_angle) <= 1e-14
    assert 0.0 < u < 1.0
