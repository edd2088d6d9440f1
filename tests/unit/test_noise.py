"""The noise sources of issue 13 in the reference walker: rough terrain (a slope per step) and
random pushes on the hip, beside the impulse, torque and sensor noise of test_mfpt.py.

Oracles: the push's jump from the model's geometry (the hip keeps the push's part along its
path, the swing foot's velocity across its leg does not jump; :mod:`biped_sim.model.kinematics`
positions differentiated), the linear plant's closed form (10) after a push, the energy balance
of :mod:`biped_sim.model.energetics` (the push's work and the per-step slopes in it), the frame
turn of the terrain (the impact swaps the legs, (2)), and the draws' distribution (scipy).
"""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from biped_controller.laws import impulse, torque_law
from biped_sim.model import integrator, kinematics
from biped_sim.model.energetics import walk_energetics
from biped_sim.model.hybrid import noisy_swing, push_jump, turn_frame, walk
from biped_sim.model.noise import PUSH, TERRAIN, Noise, stream, xi, xi_pair
from biped_sim.model.params import NOISE_FIELDS, WalkerParams
from biped_sim.model.plants import linear_state
from biped_sim.theory.closed_form import fixed_points

X01 = fixed_points(WalkerParams())[0]
FP = np.array([0.2, X01, -0.2, math.cos(0.4) * X01])      # the paper's period-1 step start


def _hip_velocity(th: float, thd: float) -> np.ndarray:
    h = 1e-6                                     # central difference of kinematics.hip
    a, b = kinematics.hip(th - h * thd, 0.0, 1.0), kinematics.hip(th + h * thd, 0.0, 1.0)
    return (np.array(b) - np.array(a)) / (2 * h)


def _foot_velocity(th: float, thd: float, ga: float, gad: float) -> np.ndarray:
    h = 1e-6
    a = kinematics.swing_foot(th - h * thd, ga - h * gad, 0.0, 1.0)
    b = kinematics.swing_foot(th + h * thd, ga + h * gad, 0.0, 1.0)
    return (np.array(b) - np.array(a)) / (2 * h)


@pytest.mark.parametrize("state,dv", [((0.15, -0.2, -0.1, 0.05), 0.01),
                                      ((-0.12, -0.25, 0.1, 0.3), -0.02),
                                      ((0.02, -0.3, -0.2, -0.1), 0.05)])
def test_push_jump_is_the_geometry_of_the_model(state, dv):
    """Hip velocity change = the push's part along the hip's path (at right angles to the stance
    leg); swing foot's velocity across its leg unchanged (no impulsive hip torque)."""
    after = push_jump(np.array(state), dv)
    th, thd, ga, gad = state
    v0, v1 = _hip_velocity(th, thd), _hip_velocity(th, after[1])
    path = _hip_velocity(th, -1.0) / np.linalg.norm(_hip_velocity(th, -1.0))
    assert v1 - v0 == pytest.approx(dv * path[0] * path, abs=1e-9)
    across = np.array([math.cos(ga), math.sin(ga)])           # the swing leg's normal
    f0 = _foot_velocity(th, thd, ga, gad) @ across
    f1 = _foot_velocity(th, after[1], ga, after[3]) @ across
    assert f1 == pytest.approx(f0, abs=1e-9)
    assert after[0] == th and after[2] == ga                  # angles do not jump


def test_a_pushed_linear_swing_is_the_closed_form_10_from_the_jumped_state():
    u, t_p, dv = 0.0016, 1.3, 0.004
    status, tau, y = integrator.integrate_to_guard(0, FP, u, 0.4, push=(t_p, dv), step=0.01)
    assert status == integrator.STRIKE
    before = np.array(linear_state(FP, u, t_p))
    after = push_jump(before, dv, "linear")        # (7)'s expansion: cosines 1
    assert after[1] - before[1] == pytest.approx(-dv, abs=1e-17) and after[3] - before[3] == pytest.approx(-dv, abs=1e-17)
    from biped_sim.model.plants import linear_strike_time
    tau2 = linear_strike_time(after[0], after[1], 0.4)
    assert tau == pytest.approx(t_p + tau2, abs=1e-10)
    assert y[:4] == pytest.approx(np.array(linear_state(after, u, tau2)), abs=1e-10)
    # a push of 0 splits a kernel step only: the unpushed swing to DOP853's truncation error
    s0, t0, y0 = integrator.integrate_to_guard(0, FP, u, 0.4, closed_form=False)
    s1, t1, y1 = integrator.integrate_to_guard(0, FP, u, 0.4, push=(t_p, 0.0))
    assert s0 == s1 == integrator.STRIKE and abs(t1 - t0) < 1e-11
    assert np.max(np.abs(y1[:4] - y0[:4])) < 1e-11


def test_noisy_swing_places_the_push_at_a_fraction_of_the_unpushed_step():
    P = WalkerParams(plant="nonlinear", torque_law="exact")
    st0, tau0, _, none = noisy_swing(P, FP, 0.0016, None, slope=0.0)
    assert none is None and st0 == integrator.STRIKE
    st, tau, y, push = noisy_swing(P, FP, 0.0016, (0.4, 0.003), slope=0.0)
    assert st == integrator.STRIKE and push.t == pytest.approx(0.4 * tau0, rel=1e-15)
    ref = integrator.sample(2, FP, 0.0016, np.array([push.t]))[0]
    assert np.array_equal(push.before, ref) and push.dv == 0.003
    assert push.work == pytest.approx(0.5 * (push.after[1] ** 2 - ref[1] ** 2), rel=1e-15)
    assert push.work > 0.0 and push.after[1] < push.before[1]   # forward push: faster forward
    _, _, _, late = noisy_swing(P, FP, 0.0016, (1.0, 0.003), slope=0.0)
    assert late is None, "a push due at the strike comes in no step"


WALKERS = [("linear", dict(noise_push=0.0003)), ("cubic", dict(noise_push=0.0003)),
           ("nonlinear", dict(noise_push=0.0003, noise_terrain=0.0001, noise_impulse=0.01)),
           ("nonlinear", dict(noise_terrain=0.0002, slope=0.002))]


@pytest.mark.parametrize("plant,kw", WALKERS, ids=[f"{p}-{'-'.join(k)}" for p, k in WALKERS])
def test_energy_balance_holds_with_pushes_and_terrain(plant, kw):
    """E_{k+1} - E_k = W_p - L + W_g + W_push on every step (energetics docstring), with each
    step's ground slope and the frame turn between steps; to 1e-12 of m_H g l."""
    P = WalkerParams(plant=plant, torque_law="exact", noise_seed=4, **kw)
    r = walk(P, torque_law("exact"), impulse, 40, start=FP)
    assert r.steps_walked >= 3, r.fall_reason
    e = walk_energetics(P, r.start, r.strike, r.u, r.p, r.tau, slopes=r.extra["ground_slope"],
                        push_work=r.extra["push_work"])
    assert e["totals"]["max_abs_balance_residual"] <= 1e-12
    if P.noise_push:
        assert np.count_nonzero(r.extra["push_work"]) >= r.steps_walked - 1
        assert np.all(r.extra["push_time"] < r.tau) and np.all(r.extra["push_time"] >= 0.0)
    if P.noise_terrain:
        alpha = r.extra["ground_slope"]
        draws = np.array([xi(4, 0, k, TERRAIN) for k in range(alpha.size)])
        assert np.array_equal(alpha[:r.steps_walked], P.slope + P.noise_terrain * draws[:r.steps_walked])
        turn = r.start[1:, 0] - r.strike[:, 2]                  # theta+ = gamma- (2), turned
        assert np.max(np.abs(turn - np.diff(alpha))) <= 1e-16
        # the absolute angles theta - alpha go on across the turn
        assert np.max(np.abs((r.start[1:, 0] - alpha[1:]) - (r.strike[:, 2] - alpha[:-1]))) <= 1e-16


def test_turn_frame_keeps_the_rates_and_turns_both_angles():
    s = turn_frame(FP, 0.01)
    assert s == pytest.approx(FP + [0.01, 0.0, 0.01, 0.0], abs=1e-17)


def test_the_same_seed_walks_the_same_walk_another_seed_another():
    P = WalkerParams(plant="nonlinear", torque_law="exact", noise_push=0.0003, noise_terrain=1e-4,
                     noise_impulse=0.01, noise_torque=1e-5, noise_sensor_theta=1e-5)
    law = torque_law("exact")
    a, b = walk(P, law, impulse, 15, start=FP), walk(P, law, impulse, 15, start=FP)
    c = walk(P.replace(noise_seed=1), law, impulse, 15, start=FP)
    assert np.array_equal(a.start, b.start) and np.array_equal(a.p, b.p)
    assert not np.array_equal(a.start[:3], c.start[:3])
    # default: walk 0 of the parameters' noise; an explicit stream of walk 0 is the same walk
    d = walk(P, law, impulse, 15, start=FP, noise=stream(P, 0))
    assert np.array_equal(a.start, d.start)


def test_push_draws_are_a_normal_and_an_independent_uniform_time():
    """The push's size and time come from one Box-Muller pair: both standard normal, not
    correlated (|r| < 4/sqrt(n)), the time's uniform through the normal CDF (KS, p > 1e-3)."""
    n = 20000
    z = np.array([xi_pair(3, i % 7, i, PUSH) for i in range(n)])
    assert np.array_equal(z[:, 0], [xi(3, i % 7, i, PUSH) for i in range(n)])
    for col in z.T:
        assert stats.kstest(col, "norm").pvalue > 1e-3
    assert abs(np.corrcoef(z[:, 0], z[:, 1])[0, 1]) < 4.0 / math.sqrt(n)
    P = WalkerParams(noise_push=0.5, noise_seed=3)
    st = stream(P, 0)
    U = np.array([st.push(k)[0] for k in range(2000)])
    assert stats.kstest(U, "uniform").pvalue > 1e-3


def test_noise_is_one_table_every_field_validated():
    P = WalkerParams(noise_impulse=0.03, noise_sensor_gamma_dot=0.01, noise_seed=2 ** 63 - 1)
    n = Noise.of(P)
    assert tuple(n.as_dict()) == NOISE_FIELDS and n.seed == 2 ** 63 - 1 and n.any
    assert n.sensor == (0.0, 0.0, 0.0, 0.01)
    with pytest.raises(ValueError, match=r"noise_seed=9223372036854775808 is not accepted: the "
                                         r"range is \[0, 9223372036854775807\]"):
        WalkerParams(noise_seed=2 ** 63)
    assert WalkerParams.from_mapping({"noise_seed": "9223372036854775807"}).noise_seed == 2 ** 63 - 1
    with pytest.raises(ValueError, match="noise_terrain=0.01 is not accepted with plant=linear"):
        WalkerParams(noise_terrain=0.01)
    with pytest.raises(ValueError, match="noise_push=-0.1 is not accepted"):
        WalkerParams(noise_push=-0.1)
    assert not WalkerParams(noise_seed=5).noisy and stream(WalkerParams(noise_seed=5)) is None


@pytest.mark.parametrize("argv,needle", [
    (["theory", "--noise-impulse", "0.03"], "unrecognized arguments: --noise-impulse"),
    (["floquet", "--seed", "3"], "unrecognized arguments: --seed"),
    (["basins", "--noise-push", "0.01"], "unrecognized arguments: --noise-push"),
    (["simulate", "--noise-terrain", "0.01"], "noise_terrain=0.01 is not accepted with plant=linear"),
    (["mfpt", "--noise-sensor", "0.1", "--noise-sensor-theta", "0.1"],
     "--noise-sensor and --noise-sensor-theta are not accepted together"),
    (["run", "--seed", "-1"], "noise_seed=-1 is not accepted"),
])
def test_bad_noise_input_is_one_line_exit_2(argv, needle):
    p = subprocess.run([sys.executable, "-m", "biped_sim.app.cli", *argv], capture_output=True,
                       text=True, timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and needle in lines[0], p.stderr
