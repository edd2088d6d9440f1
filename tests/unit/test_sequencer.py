"""The simulator's pure step sequence (biped_sim.model.sequencer) and publication grid (grid).

No ROS: the sequencer is driven here the way the simulator node drives it, with the controller's
laws called directly; the walk it produces equals the reference walker's (hybrid.walk).
"""
import dataclasses
import math
import subprocess
import sys
from fractions import Fraction

import numpy as np
import pytest

from biped_controller import laws
from biped_sim.model import integrator
from biped_sim.model.grid import GridPoint, rate_points, swing_grid
from biped_sim.model.hybrid import StepInfeasible, initial_state, walk
from biped_sim.model.params import RunSettings, WalkerParams
from biped_sim.model.sequencer import FOOTPRINTS, Phase, StepSequencer
from biped_sim.model.units import NS_PER_S


def test_the_pure_modules_import_no_ros():
    code = ("import sys, biped_sim.model.sequencer, biped_sim.model.grid; "
            "assert 'rclpy' not in sys.modules, 'rclpy imported'")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


# -- the grid ----------------------------------------------------------------------------
@pytest.mark.parametrize("t_start,tau,T,rate,marker_rate", [
    (0.0, 3.9, 0.3194, 50.0, 10.0),
    (12.345, 3.7, 0.3194, 30.0, 7.0),
    (1e4, 2.5, 1.0, 100.0, 30.0),
    (0.7, 0.4, 0.5, 3.0, 0.0),
])
def test_grid_points_lie_strictly_inside_the_swing_on_exact_stamps(t_start, tau, T, rate, marker_rate):
    t0, t1 = t_start * T, (t_start + tau) * T
    points = swing_grid(t_start, tau, T, rate, marker_rate)
    for p in points:
        r = rate if p.joint else marker_rate
        j = round(p.ns * r / NS_PER_S)
        # the stamp is j / rate seconds rounded to the nanosecond, in integer arithmetic
        assert p.ns == round(Fraction(j) * NS_PER_S / Fraction(r)), p
        assert t0 < j / r < t1, (p, t0, t1)
        assert abs((t_start + p.t_rel) * T - j / r) < 1e-9, p
    for r, joint in ((rate, True), (marker_rate, False)):
        want = [j for j in range(0, int(t1 * r) + 2) if t0 < j / r < t1] if r > 0 else []
        got = [round(p.ns * r / NS_PER_S) for p in points if p.joint == joint]
        assert got == want, (joint, got, want)


def test_grid_is_sorted_with_joint_states_first_at_equal_stamps():
    points = swing_grid(0.0, 3.0, 1.0, 10.0, 5.0)          # every 0.2 s both grids meet
    assert [p.ns for p in points] == sorted(p.ns for p in points)
    shared = [i for i in range(len(points) - 1) if points[i].ns == points[i + 1].ns]
    assert len(shared) == 14, shared
    for i in shared:
        assert points[i].joint and not points[i + 1].joint, points[i:i + 2]


def test_grid_ends_are_excluded_and_a_zero_rate_is_off():
    # t0 = 1.0 s and t1 = 2.0 s are grid points of a 10 Hz grid: neither is published
    assert [ns for _, ns in rate_points(1.0, 2.0, 10.0)] == [
        j * NS_PER_S // 10 for j in range(11, 20)]
    assert rate_points(0.0, 5.0, 0.0) == [] and rate_points(0.0, 5.0, -1.0) == []
    assert swing_grid(0.0, 2.0, 1.0, 0.0, 0.0) == []
    assert swing_grid(0.0, 0.05, 1.0, 10.0, 0.0) == []      # shorter than one grid period
    assert swing_grid(0.0, 2.0, 1.0, 1.0, 0.0) == [GridPoint(1.0, NS_PER_S, True)]


# -- the sequence ------------------------------------------------------------------------
def _drive(seq: StepSequencer, law, params: WalkerParams, max_steps: int = 1000):
    """What the simulator node does with its controller, without the messages."""
    stamps = []
    while not seq.walked_all and len(stamps) < max_steps:
        ns = seq.start_step()
        assert seq.phase == Phase.TORQUE and seq.accepts(Phase.TORQUE, ns)
        assert not seq.accepts(Phase.TORQUE, ns + 1) and not seq.accepts(Phase.IMPULSE, ns)
        sw = seq.start_swing(float(law(seq.state, params)))
        assert seq.phase == Phase.PACING
        while (sample := seq.next_sample()) is not None:
            stamps.append(sample.ns)
        assert seq.swing_due()
        strike_ns = seq.end_swing()
        if strike_ns is None:
            return stamps, sw
        assert seq.phase == Phase.IMPULSE and seq.accepts(Phase.IMPULSE, strike_ns)
        record = seq.impact(laws.impulse(float(sw.strike[1]), params))
        seq.advance(record)
    return stamps, None


@pytest.mark.parametrize("plant,law", [("linear", "paper"), ("cubic", "exact"),
                                       ("nonlinear", "exact")])
def test_the_sequence_walks_the_reference_walk(plant, law):
    params = WalkerParams(plant=plant, torque_law=law)
    settings = RunSettings(steps=12, publish_rate=40.0, marker_rate=9.0, integrator_step=0.05)
    seq = StepSequencer(params, settings)
    assert seq.phase == Phase.WAITING and seq.k == 0 and seq.t_n == 0.0
    torque = laws.torque_law(law)
    stamps, failed = _drive(seq, torque, params)
    ref = walk(params, torque, laws.impulse, settings.steps, step=settings.integrator_step)
    assert failed is None and not ref.fell
    assert seq.k == ref.steps_walked == 12 and seq.walked_all
    assert np.array_equal(seq.state, ref.start[-1]), "the same arithmetic: equal bit for bit"
    assert seq.t_n == pytest.approx(float(np.sum(ref.tau)), rel=1e-15)
    assert stamps and stamps == sorted(stamps), "the samples of the whole walk in stamp order"
    assert len(seq.footprints) == FOOTPRINTS and seq.footprints[-1] == (seq.foot_x, 0.0) and seq.foot_x > 0.0


def test_samples_are_the_integrated_states_on_the_grid_and_pace_by_sim_time():
    params = WalkerParams(plant="nonlinear")
    settings = RunSettings(publish_rate=20.0, marker_rate=4.0)
    seq = StepSequencer(params, settings)
    seq.start_step()
    u = laws.exact_torque(seq.state, params)
    sw = seq.start_swing(u)
    points = swing_grid(0.0, sw.tau, seq.units.time, 20.0, 4.0)
    want = integrator.sample(seq.plant_index, seq.state, u, np.array([p.t_rel for p in points]))
    t_half = 0.5 * sw.tau * seq.units.time
    early = []
    while (s := seq.next_sample(t_half)) is not None:
        early.append(s)
    assert early and all(s.ns / NS_PER_S <= t_half for s in early)
    assert not seq.swing_due(t_half) and not seq.swing_due(1e9)   # samples still queued
    rest = []
    while (s := seq.next_sample()) is not None:
        rest.append(s)
    got = early + rest
    assert [(s.ns, s.joint) for s in got] == [(p.ns, p.joint) for p in points]
    assert np.array_equal(np.array([s.state for s in got]), want)
    assert not seq.swing_due(sw.tau * seq.units.time * 0.999) and seq.swing_due(1e9)


def test_a_failed_swing_gives_its_reason_and_the_outcome_names_the_fall():
    params = WalkerParams()
    seq = StepSequencer(params, RunSettings(steps=5))
    seq.state = initial_state(params, 0.1)                       # moving backwards
    seq.start_step()
    sw = seq.start_swing(0.0)
    assert not sw.ok and seq.end_swing() is None and seq.phase == Phase.PACING
    assert sw.reason().startswith(integrator.STATUS_TEXT[integrator.FELL_BACK])
    outcome = seq.finish("fell", f"step 0: {sw.reason()}")
    assert seq.phase == Phase.DONE and seq.next_sample() is None
    assert list(outcome) == ["state", "message", "steps_walked", "fell", "fall_step", "fall_reason"]
    assert outcome["fell"] and outcome["fall_step"] == 0 and outcome["fall_reason"] == outcome["message"]
    done = StepSequencer(params, RunSettings(steps=0)).finish("done", "walked 0 steps")
    assert done["fall_step"] is None and done["fall_reason"] is None and not done["fell"]


def test_a_non_finite_impulse_is_refused_with_the_reason():
    params = WalkerParams()
    seq = StepSequencer(params, RunSettings())
    seq.start_step()
    seq.start_swing(laws.paper_torque(seq.state, params))
    while seq.next_sample() is not None:
        pass
    assert seq.end_swing() is not None
    with pytest.raises(StepInfeasible, match=r"impulse law gave a non-finite impulse p=nan"):
        seq.impact(math.nan)
    seq.swing = dataclasses.replace(seq.swing, strike=np.array([-0.2, math.inf, 0.2, 0.0]))
    with pytest.raises(StepInfeasible, match="the impact map gave a non-finite state"):
        seq.impact(0.0)
    assert seq.k == 0 and seq.phase == Phase.IMPULSE


def test_a_parameter_update_applies_from_the_next_step_start():
    params = WalkerParams()
    seq = StepSequencer(params, RunSettings(steps=3))
    new = params.replace(leg_length=2.0)
    seq.request_update(new, RunSettings(steps=1))
    assert seq.params is params and seq.settings.steps == 3, "nothing changes before take_update"
    assert seq.take_update() and not seq.take_update()
    assert seq.params is new and seq.settings.steps == 1
    assert seq.units.time == pytest.approx(math.sqrt(2.0 / params.gravity))


def test_the_noisy_sequence_walks_the_reference_walk():
    """Every noise source on (issue 13): the sequencer, driven as the nodes drive it (the
    controller adds the sensor draws of step k), walks hybrid.walk's walk bit for bit, the
    terrain's frame turn at each step start included, and the final row in the last step's
    frame (no step entered it) in both."""
    from biped_sim.model.noise import stream
    params = WalkerParams(plant="nonlinear", torque_law="exact", x0=-0.2083247156166392,
                          noise_impulse=0.01, noise_torque=2e-5, noise_sensor_theta_dot=2e-5,
                          noise_terrain=3e-5, noise_push=1e-4, noise_seed=5)
    settings = RunSettings(steps=6, publish_rate=40.0, marker_rate=9.0, integrator_step=0.05)
    seq = StepSequencer(params, settings)
    law, sensors = laws.torque_law("exact"), stream(params, 0)
    ref = walk(params, law, laws.impulse, settings.steps, step=settings.integrator_step)
    assert not ref.fell and np.count_nonzero(ref.extra["push_dv"]) == settings.steps
    starts = []
    while not seq.walked_all:
        seq.start_step()
        starts.append(seq.state.copy())
        sw = seq.start_swing(float(law(sensors.sensed(seq.state, seq.k), params)))
        while seq.next_sample() is not None:
            pass
        assert seq.end_swing() is not None and sw.push is not None
        seq.advance(seq.impact(laws.impulse(float(sw.strike[1]), params)))
    assert np.array_equal(np.array(starts), ref.start[:-1])
    assert np.array_equal(seq.state, ref.start[-1]) and seq.ground == ref.extra["ground_slope"][-1]


def test_a_live_slope_update_applies_from_the_next_step_start():
    """A live update of ``slope`` (no noise) is walked from the step start after it, as the
    ROS parameter descriptors promise; the review found it ignored (the ground was fixed at
    the start)."""
    params = WalkerParams(plant="nonlinear", torque_law="exact")
    seq = StepSequencer(params, RunSettings(steps=3))
    seq.start_step()
    seq.request_update(params.replace(slope=0.02), RunSettings(steps=3))
    assert seq.take_update()
    seq.enter_step()
    assert seq.ground == 0.02 and seq.params.slope == 0.02
