"""The compiled integrator against closed form (10), scipy, energy conservation, the guard."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from biped_sim.model import dop853, integrator
from biped_sim.model.hybrid import initial_state, swing_phase
from biped_sim.model.params import PLANTS, WalkerParams
from biped_sim.model.plants import linear_state, plant_id, rhs, stance_energy
from biped_sim.theory.closed_form import fixed_points, step_time

P = WalkerParams()
BETA = P.strike_angle
X01 = fixed_points(P)[0]


def closed_form(s0, u, t):
    """(10) generalised to any start state (linear plant)."""
    th0, thd0, ga0, gad0 = s0
    th = 0.5 * (th0 + thd0) * math.exp(t) + 0.5 * (th0 - thd0) * math.exp(-t)
    thd = 0.5 * (th0 + thd0) * math.exp(t) - 0.5 * (th0 - thd0) * math.exp(-t)
    ga = (ga0 - th0 / 2 - u) * math.cos(t) + (gad0 - thd0 / 2) * math.sin(t) + th / 2 + u
    gad = -(ga0 - th0 / 2 - u) * math.sin(t) + (gad0 - thd0 / 2) * math.cos(t) + thd / 2
    return np.array([th, thd, ga, gad])


@pytest.mark.parametrize("x0,u", [(X01, 0.0120612), (-0.25, 0.05), (-0.3, -0.1)])
def test_linear_plant_matches_closed_form_10(x0, u):
    s0 = initial_state(P, x0)
    # the DOP853 kernel, not the closed form
    status, tau, strike = integrator.integrate_to_guard(0, s0, u, BETA, closed_form=False)
    assert status == integrator.STRIKE
    assert abs(tau - step_time(x0, BETA)) < 1e-11, "strike time vs (11)"
    err = np.max(np.abs(strike - closed_form(s0, u, step_time(x0, BETA))))
    assert err < 1e-11, f"strike state vs (10): {err:.2e}"
    ts = np.linspace(0, tau, 7)
    ref = np.array([closed_form(s0, u, t) for t in ts])
    kernel = np.empty((len(ts), 4))        # the DOP853 sampler the other plants take
    dop853._sample(0, s0, u, 0.0, ts, integrator.DEFAULT_STEP, dop853._A, dop853._B, kernel)
    assert np.max(np.abs(kernel - ref)) < 1e-11
    # the linear plant's samples are the closed form (10) itself (plants.linear_state)
    assert np.max(np.abs(integrator.sample(0, s0, u, ts) - ref)) < 1e-15
    assert integrator.sample(0, s0, u, ts[:0]).shape == (0, 4)
    assert (integrator.sample(0, s0, u, ts[:1]) == s0).all(), "t = 0 is the start state"
    # the time-by-time closed form is math's, bit for bit what the strike uses (no numpy exp)
    assert all((integrator.sample(0, s0, u, np.array([t]))[0] == np.array(
        linear_state(s0, u, t))).all() for t in ts[1:])


@pytest.mark.parametrize("plant", PLANTS)
def test_guard_located_to_1e_14(plant):
    sw = swing_phase(P.replace(plant=plant), initial_state(P, X01), 0.01)
    assert sw.ok and abs(2 * sw.strike[0] + BETA) <= 1e-14


@pytest.mark.parametrize("plant", PLANTS)
def test_stance_energy_conserved_in_swing(plant):
    s0 = initial_state(P, -0.23)
    sw = swing_phase(P.replace(plant=plant), s0, 0.02)
    e0 = stance_energy(plant, s0[0], s0[1])
    e1 = stance_energy(plant, sw.strike[0], sw.strike[1])
    assert abs(e1 - e0) < 1e-12, f"{plant}: energy drift {e1 - e0:.2e}"
    # symmetric potential: theta_dot at -beta/2 equals theta_dot at +beta/2
    assert abs(sw.strike[1] - s0[1]) < 1e-11


@pytest.mark.parametrize("plant", ["cubic", "nonlinear"])
def test_nonlinear_plants_match_scipy_to_1e_10(plant):
    s0 = initial_state(P, X01)
    u = 0.012

    def guard(t, s, u):
        return 2 * s[0] + BETA
    guard.terminal, guard.direction = True, -1
    ref = solve_ivp(lambda t, s, u: rhs(plant, s, u), (0, 20), s0, method="DOP853", args=(u,),
                    events=guard, rtol=1e-13, atol=1e-14)
    sw = swing_phase(P.replace(plant=plant), s0, u)
    assert abs(sw.tau - ref.t_events[0][0]) < 1e-10
    assert np.max(np.abs(sw.strike - ref.y_events[0][0])) < 1e-10


@pytest.mark.parametrize("plant", PLANTS)
def test_compiled_rhs_equals_reference_rhs(plant):
    from biped_sim.model.dop853 import _deriv
    rng = np.random.default_rng(1)
    for _ in range(20):
        s = rng.uniform(-0.5, 0.5, 6)
        out = np.empty(6)
        _deriv(plant_id(plant), s, 0.3, out, 2)
        assert np.allclose(out[:4], rhs(plant, s[:4], 0.3), rtol=0, atol=1e-15)


def test_falls_are_reported_not_hidden():
    s = initial_state(P, -0.19)                # |x| < beta/2: cannot pass midstance
    sw = swing_phase(P, s, 0.0)
    assert sw.status == integrator.FELL_BACK and sw.strike[0] > 0
    sw = swing_phase(P, initial_state(P, 0.1), 0.0)  # moving backwards
    assert sw.status == integrator.FELL_BACK
    sw = swing_phase(P, np.array([-0.3, -0.3, 0, 0]), 0.0)
    assert sw.status == integrator.START_PAST_GUARD
    sw = swing_phase(P, initial_state(P, X01), math.nan)
    assert sw.status == integrator.NOT_FINITE
    sw = swing_phase(P, initial_state(P, -0.2000001), 0.0, t_max=5.0)  # barely over: very long step
    assert sw.status == integrator.TIMEOUT


def test_linear_closed_form_swing_equals_the_integrator():
    """hybrid.swing_phase uses the closed form (10)-(11) on the linear plant: same results as DOP853."""
    rng = np.random.default_rng(7)
    seen = set()
    for _ in range(300):
        s0 = np.array([rng.uniform(-0.3, 0.4), rng.uniform(-0.6, 0.2), rng.uniform(-0.4, 0.4),
                       rng.uniform(-0.6, 0.6)])
        u = rng.uniform(-0.2, 0.2)
        a = integrator.integrate_to_guard(0, s0, u, BETA, t_max=40.0)
        b = integrator.integrate_to_guard(0, s0, u, BETA, t_max=40.0, closed_form=False)
        assert a[0] == b[0] or {a[0], b[0]} == {integrator.TIMEOUT, integrator.FELL_BACK}, (s0, a, b)
        seen.add(a[0])
        if a[0] == integrator.STRIKE and a[1] < 15:
            assert abs(a[1] - b[1]) < 1e-10 * max(1.0, a[1])
            assert np.max(np.abs(a[2] - b[2][:4])) < 1e-10 * max(1.0, np.max(np.abs(a[2]))), s0
    assert {integrator.STRIKE, integrator.FELL_BACK, integrator.START_PAST_GUARD} <= seen
