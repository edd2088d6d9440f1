"""The recorder's acknowledgement window in a real ROS graph (one process, own domain ids
24, 28, 29): the walk pauses for a recorder that is behind, ends cleanly when it stops
acknowledging or closes, and the bag holds what the nodes really ran with."""
from __future__ import annotations

import rclpy
from rclpy.parameter import Parameter

from biped_sim.app.run import node_parameters, run
from biped_sim.bag import contract
from biped_sim.bag.reader import iter_messages, open_bag
from biped_sim.model.params import RunSettings, WalkerParams
from biped_sim.ros import node_support

PAPER = WalkerParams(torque_law="exact", x0=-0.21)


def _overrides(values):
    return [Parameter(k, value=v) for k, v in values.items()]


def _stack(ctx, path, settings, params=PAPER):
    from biped_controller.controller_node import ControllerNode
    from biped_sim.ros.recorder_node import RecorderNode
    from biped_sim.ros.simulator_node import SimulatorNode
    per = node_parameters(params, settings, recorder=True)
    rec = RecorderNode(path, context=ctx, parameters={"mode": "test"})
    sim = SimulatorNode(context=ctx, parameter_overrides=_overrides(per[contract.SIMULATOR_NODE]))
    ctl = ControllerNode(context=ctx, parameter_overrides=_overrides(per[contract.CONTROLLER_NODE]))
    ex = node_support.make_executor(ctx)
    ex.add_node(sim)
    ex.add_node(ctl)
    return rec, sim, ctl, ex


def test_more_samples_per_step_than_the_window_pause_and_lose_nothing(tmp_path):
    """10 kHz: about 12,500 joint_states and as many /clock per step, some 250 bundles of
    ``_biped/record`` (bundle.MAX_BYTES each), more than their window of 128, within one
    callback of the simulator (before the window, a keep_all history of 5000 deadlocked the
    lockstep, issue 10; 4 kHz no longer filled the window once the samples went in bundles)."""
    from biped_sim.ros import bundle
    path = str(tmp_path / "dense.mcap")
    rep = run(PAPER, RunSettings(steps=2, publish_rate=10_000.0, marker_rate=0.0), bag=path,
              domain_id=24, progress=False, stop=node_support.StopFlag())
    assert rep.state == "done" and rep.steps_walked == 2, rep
    per_step = rep.published[contract.JOINT_STATES] / 2
    # a swing sample is a joint_states (124 bytes) and a /clock (12), each with a record head
    per_step_bytes = per_step * (124 + 12 + 2 * bundle._RECORD.size)
    assert per_step_bytes > contract.topic(contract.RECORD_BUNDLE).window * bundle.MAX_BYTES, rep.published
    assert rep.recorded == {**rep.recorded, **rep.published}, (rep.published, rep.recorded)
    bag = open_bag(path)
    final = bag.metadata[contract.RUN_RECORD]
    assert int(final["recorder_pauses"]) >= 1, final         # the window really closed
    assert bag.topics["/joint_states"].count == rep.published[contract.JOINT_STATES]


def test_a_recorder_that_stops_acknowledging_ends_the_walk_with_a_timeout(tmp_path):
    path = str(tmp_path / "stall.mcap")
    ctx = node_support.init_context([], 28)
    try:
        rec, sim, ctl, ex = _stack(ctx, path, RunSettings(steps=100000, command_timeout=1.0))
        assert node_support.spin_until(ex, lambda: sim.k >= 3 or sim.finished,
                                       tick=lambda: rec.drain(0.01), timeout=60.0), "no walk"
        assert not sim.finished, sim.outcome
        # the recorder stalls: no drain, so no acknowledgement
        assert node_support.spin_until(ex, lambda: sim.finished, timeout=30.0), "never ended"
        assert sim.outcome["state"] == "timeout", sim.outcome
        assert "no acknowledgement from biped_recorder within 10 s (command_timeout, at " \
            "least 10 s)" in sim.outcome["message"], sim.outcome
        assert node_support.spin_until(ex, rec.poll, timeout=30.0), "the recorder never closed"
        bag = open_bag(path)
        run_rec = bag.metadata[contract.RUN_RECORD]
        assert run_rec["state"] == "timeout" and "recorder_note" not in run_rec, run_rec
        assert int(run_rec["recorded step_summary"]) == sim.k, (run_rec, sim.k)
        for n in (sim, ctl, rec):
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_a_recorder_that_closes_stops_the_walk_and_the_bag_has_the_nodes_parameters(tmp_path):
    path = str(tmp_path / "closed.mcap")
    ctx = node_support.init_context([], 29)
    try:
        settings = RunSettings(steps=100000, real_time_factor=50.0, publish_rate=77.0)
        rec, sim, ctl, ex = _stack(ctx, path, settings)
        assert node_support.spin_until(ex, lambda: sim.k >= 2 or sim.finished,
                                       tick=lambda: rec.drain(0.01), timeout=60.0), "no walk"
        # the nodes' walker_parameters (transient_local) reach the recorder: then close
        assert node_support.spin_until(ex, lambda: rec.params.complete(True),
                                       tick=lambda: rec.drain(0.01), timeout=30.0), rec.params.nodes
        rec.close("closed by the test")
        assert node_support.spin_until(ex, lambda: sim.finished, timeout=30.0), "never ended"
        assert sim.outcome["state"] == "stopped", sim.outcome
        assert "biped_recorder closed its bag" in sim.outcome["message"], sim.outcome
        assert node_support.spin_until(ex, sim.flushed, timeout=10.0)
        bag = open_bag(path)
        prm = contract.decode_parameters(bag.metadata[contract.PARAMETERS_RECORD])
        # what the nodes run with (not the recorder's fallback, which had only "mode")
        assert prm["publish_rate"] == 77.0 and prm["real_time_factor"] == 50.0, prm
        assert prm["torque_law"] == "exact" and prm["x0"] == -0.21 and prm["mode"] == "test", prm
        assert bag.metadata[contract.RUN_RECORD]["parameters_from"] == \
            "walker_parameters of both nodes"
        events = list(iter_messages(bag, ["/walker_parameters"]))
        assert len(events) == 2, events
        for n in (sim, ctl, rec):
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_a_slow_time_scale_walks_and_records_everything(tmp_path):
    """Issue 10 item 5: ``run --gravity 1e-3`` (in range) ended in a false "the controller
    died": sqrt(l/g) = 31.6 s per t_n gives about 6,000 joint_states per step at 50 Hz, some
    125 bundles of ``_biped/record`` a step, about their window of 128. Domain 106."""
    from biped_sim.ros import bundle
    path = str(tmp_path / "slow.mcap")
    params = WalkerParams(gravity=1e-3, torque_law="exact")
    rep = run(params, RunSettings(steps=2, marker_rate=0.0), bag=path, domain_id=106,
              progress=False, stop=node_support.StopFlag())
    assert rep.state == "done" and rep.steps_walked == 2, rep
    per_step_bytes = rep.published[contract.JOINT_STATES] / 2 * (124 + 12 + 2 * bundle._RECORD.size)
    assert per_step_bytes > contract.topic(contract.RECORD_BUNDLE).window * bundle.MAX_BYTES / 2
    assert rep.recorded == {**rep.recorded, **rep.published}, (rep.published, rep.recorded)
