"""Closed forms of sections 2-3 checked against their own definitions (invariants)."""
import math

import pytest

from biped_sim.model.params import WalkerParams
from biped_sim.model.plants import midstance_speed
from biped_sim.theory.closed_form import (a1, feasible_a_range, fixed_points, period2_points, stride_map,
                              stride_map_slope, theory)

P = WalkerParams()


def test_fixed_points_solve_the_stride_map():
    for x in fixed_points(P):
        assert abs(stride_map(x, P) - x) < 1e-15


def test_lambda01_is_slope_and_the_sqrt_form_of_18():
    th = theory(P)
    S, cb = P.impulse_scale, math.cos(P.strike_angle)
    sqrt_form = 1 - math.sqrt((cb - 1) ** 2 - 4 * P.impulse_gain_a * P.impulse_offset_c * S ** 2)
    assert abs(th.lambda01 - sqrt_form) < 1e-14
    assert abs(th.lambda01 - stride_map_slope(th.x01, P)) < 1e-15


def test_a1_is_where_lambda01_is_minus_one_and_x01_at_a1_closed_form():
    q = P.replace(impulse_gain_a=a1(P))
    th = theory(q)
    assert abs(th.lambda01 + 1) < 1e-13
    assert abs(th.x01 - th.x01_at_a1) < 1e-14


def test_period2_points_are_a_two_cycle_and_exist_only_beyond_a1():
    q = P.replace(impulse_gain_a=120.0)
    x03, x04 = period2_points(q)
    assert abs(stride_map(x03, q) - x04) < 1e-13 and abs(stride_map(x04, q) - x03) < 1e-13
    assert x04 < theory(q).x01 < x03
    assert all(math.isnan(v) for v in period2_points(P.replace(impulse_gain_a=a1(P) * 0.999)))


def test_paper_scenario_a120_period2_not_walkable():
    th = theory(P.replace(impulse_gain_a=120.0))
    # x03 = -0.1950 > -beta/2 = -0.2: the stance leg cannot get over midstance on that step
    assert abs(th.x03 - (-0.19500)) < 5e-5 and th.x03 > -0.2
    assert th.tau03 is None or math.isnan(th.tau03)
    assert not th.period2_feasible
    assert not th.period1_stable and th.period1_feasible


def test_feasibility_boundaries():
    a_p1, a_p2 = feasible_a_range(P)
    xc = midstance_speed("linear", P.strike_angle)
    assert xc == pytest.approx(0.2, abs=1e-15)
    assert abs(fixed_points(P.replace(impulse_gain_a=a_p1))[0] + xc) < 1e-12
    assert abs(period2_points(P.replace(impulse_gain_a=a_p2))[0] + xc) < 1e-10
    assert a1(P) < a_p2 < 120.0 < a_p1
    assert abs(a_p1 - 127.3645) < 1e-4 and abs(a_p2 - 119.79975) < 1e-4


def test_cond17_right_side_is_x01_by_symmetry_of_the_stance_leg():
    th = theory(P)
    assert abs(th.cond17_rhs - th.x01) < 1e-13


def test_p01_and_u01_from_6_and_12():
    th = theory(P)
    assert abs(th.p01 - (117 * th.x01 ** 2 - 5.5)) < 1e-15
    tau = th.tau01
    u = (0.3 * (math.cos(tau) + 1) - (th.y01 - th.x01 / 2) * math.sin(tau)) / (1 - math.cos(tau))
    assert abs(th.u01 - u) < 1e-15
