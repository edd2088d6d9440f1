"""The ROS 2 stack over pub/sub, in this process: the nodes, faults, bags.

Tier 2 of the test plan: nodes on a private Context and domain id (each test its own: 10-18,
20-22, 38). Reference values come from the core's reference walker
(biped_sim.model.hybrid.walk), which needs no middleware. The real entrypoint in subprocesses
(``--processes``, signals, the console scripts) is tier 3, in tests/e2e/.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from biped_sim.bag.reader import iter_messages, open_bag
from biped_sim.bag import cdr, contract
from biped_sim.model import hybrid
from biped_sim.model.params import RunSettings, WalkerParams
from biped_sim.bag.walk import rebuild_walk
from biped_controller import laws

import rclpy

from biped_sim.ros import node_support
from biped_sim.app.run import run

SEVERAL_PUBLISHERS = contract.several_publishers()
ROUND_TRIP = 1e-12    # SI <-> normalised conversions at the node boundary cost a few ulps


def _stop():
    return node_support.StopFlag()            # not installed: pytest keeps its own SIGINT handling


def stride_from_bag(path):
    """x_k, u_k, p_k (normalised) and strike stamps (ns) from the raw topics of a bag, rebuilt
    by the package's one reconstruction (:func:`biped_sim.bag.walk.rebuild_walk`)."""
    w = rebuild_walk(path)
    return w.starts[:, 1], w.torque_u, w.impulse_p, list(w.strike_ns)


def reference(params, steps):
    law = laws.torque_law(params.torque_law)
    return hybrid.walk(params, law, laws.impulse, steps)


# -- one process: every plant x law against the reference walker ---------------------------
CASES = [(plant, law) for plant in ("linear", "cubic", "nonlinear")
         for law in ("paper", "measured", "exact")]


@pytest.mark.parametrize("plant,law", CASES, ids=[f"{p}-{l}" for p, l in CASES])
def test_ros_walk_equals_reference_walker(tmp_path, plant, law):
    domain = 10 + CASES.index((plant, law))
    steps = 60
    params = WalkerParams(plant=plant, torque_law=law)
    settings = RunSettings(steps=steps, publish_rate=20.0, marker_rate=2.0)
    path = str(tmp_path / "walk.mcap")
    rep = run(params, settings, bag=path, domain_id=domain, progress=False, stop=_stop())
    ref = reference(params, steps)
    assert rep.steps_walked == ref.steps_walked, (rep.message, ref.fall_reason)
    assert (rep.state == "fell") == ref.fell, (rep.state, ref.fall_reason)
    x, u, p, strikes = stride_from_bag(path)
    n = ref.steps_walked
    # a step start is published for every step begun: n + 1 after a fall, n after a full walk
    assert len(x) == (n + 1 if ref.fell else n), (len(x), n)
    if ref.fell:
        # A walk that falls is unstable: (12) as printed has the multiplier -17.17 on the
        # linear plant (README, `biped-walk floquet --law paper`), so the ulps of the SI round
        # trip grow by about 18x per step; the fall itself must be the same step and cause.
        assert rep.fall_step == ref.fall_step, (rep.fall_step, ref.fall_step)
        assert rep.message.split(" (t=")[0] == ref.fall_reason.split(" (t=")[0], \
            (rep.message, ref.fall_reason)
        tol = 1e-15 * 18.0 ** np.arange(n + 1)
    else:
        tol = np.full(n + 1, ROUND_TRIP)
    assert np.all(np.abs(x - ref.x[:len(x)]) <= tol[:len(x)]), "x_k through ROS vs the reference walker"
    assert len(u) == len(x) and len(p) == n, (len(u), len(p), n)
    u = u[:n]
    assert np.all(np.abs(u - ref.u) <= tol[:n] * max(1.0, np.abs(ref.u).max(initial=1))), "u_k"
    assert np.all(np.abs(p - ref.p) <= tol[:n] * 100), "p_k (|p| ~ 0.1-5, |a x^2| ~ 5)"
    # strike stamps: the sums of tau in ns (1 ns quantisation of builtin_interfaces/Time)
    T = params.time_scale
    t_ref = np.cumsum(ref.tau) * T * 1e9
    t_tol = 2.0 + t_ref * tol[1:]
    assert np.all(np.abs(np.array(strikes, dtype=float) - t_ref) <= t_tol), "strike times (ns)"
    # the bag holds exactly what the simulator published
    for topic, count in rep.published.items():
        assert rep.recorded[topic] == count, (topic, rep.recorded[topic], count)


def test_bag_metadata_and_foreign_decoder(tmp_path):
    """The bag is rosbag2-shaped and Foxglove's decoder reads it from the schema text alone."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    import yaml
    params = WalkerParams(torque_law="exact")
    path = str(tmp_path / "b.mcap")
    rep = run(params, RunSettings(steps=5), bag=path, domain_id=20, progress=False, stop=_stop())
    assert rep.state == "done", rep.message
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert channel.message_encoding == "cdr"
            assert schema.encoding == "ros2msg"
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_"), channel.topic
            assert yaml.safe_load(channel.metadata["offered_qos_profiles"]), channel.topic
            if channel.topic == "/joint_states":
                assert list(decoded.name) == list(contract.JOINT_NAMES)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert counts == {"/" + t.lstrip("/"): n for t, n in rep.recorded.items() if n}, \
        (counts, rep.recorded)
    assert "rosbag2" in meta and "serialized_metadata" in meta["rosbag2"]
    info = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    assert info["message_count"] == sum(counts.values())
    prm = meta["biped_walker/parameters"]
    assert json.loads(prm["impulse_gain_a"]) == 117.0 and prm["torque_law"] == "exact", prm
    assert meta["biped_walker/run"]["state"] == "done", meta["biped_walker/run"]


def test_same_parameters_same_messages(tmp_path):
    """Deterministic: two runs with the same parameters publish byte-identical messages (the
    final statuses but for what depends on the machine's timing: how often the walk paused for
    the recorder, cdr.TIMING_STATUS_KEYS)."""
    params = WalkerParams(plant="nonlinear", torque_law="exact")
    contents = []
    for i in range(2):
        path = str(tmp_path / f"d{i}.mcap")
        run(params, RunSettings(steps=8), bag=path, domain_id=21 + i, progress=False, stop=_stop())
        by_topic: dict[str, list] = {}
        for topic, _t, _log, pub, data in iter_messages(path):
            by_topic.setdefault(topic, []).append((pub, data))
        # publish order (source time): the bag is in log-time (receive) order, and a sample
        # repaired by reliable delivery is received after the next one
        contents.append({t: [cdr.status_without_timing(d) if t == "/diagnostics" else d
                             for _p, d in sorted(v, key=lambda m: m[0])] for t, v in by_topic.items()})
    assert contents[0].keys() == contents[1].keys()
    for topic in contents[0]:
        if topic in SEVERAL_PUBLISHERS:
            # two publishers (simulator, controller): the order between them is not defined
            for c in contents:
                c[topic].sort()
        assert contents[0][topic] == contents[1][topic], f"{topic} differs between runs"


# -- parameters ---------------------------------------------------------------------------
def test_live_parameter_updates_are_validated():
    from rclpy.parameter import Parameter
    from biped_sim.ros.simulator_node import SimulatorNode
    ctx = node_support.init_context([], 23)
    try:
        node = SimulatorNode(context=ctx)
        bad = node.set_parameters([Parameter("hip_mass", value=-1.0)])[0]
        assert not bad.successful and "hip_mass" in bad.reason and "-1.0" in bad.reason, bad
        bad = node.set_parameters([Parameter("plant", value="quadratic")])[0]
        assert not bad.successful and "linear" in bad.reason, bad
        bad = node.set_parameters([Parameter("foot_mass", value=20.0)])[0]
        assert not bad.successful and "foot_mass" in bad.reason, bad   # cross-field: m < m_H
        good = node.set_parameters([Parameter("x0", value=-0.22)])[0]
        assert good.successful, good.reason
        assert node.relay.rate == 500                                  # the table's default
        for bad_value in (-1, 2.5):
            bad = node.set_parameters([Parameter("relay_rate", value=bad_value)])[0]
            assert not bad.successful and "relay_rate" in bad.reason and node.relay.rate == 500
        good = node.set_parameters([Parameter("relay_rate", value=0)])[0]
        assert good.successful and node.relay.rate == 0, good.reason       # applied at once
        _assert_types_kept(node)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def _assert_types_kept(node):
    """A live update never changes a parameter's type (issue 10: '118' was taken)."""
    from rclpy.parameter import Parameter
    for name, value, want in [("impulse_gain_a", "118", "a double"),
                              ("impulse_gain_a", 118, "a double"),
                              ("steps", 5.0, "an integer")]:
        if not node.has_parameter(name):
            continue
        before = node.get_parameter(name).value
        r = node.set_parameters([Parameter(name, value=value)])[0]
        assert not r.successful and name in r.reason and want in r.reason, (name, value, r)
        after = node.get_parameter(name).value
        assert after == before and type(after) is type(before), (name, before, after)


def test_a_refused_cross_field_update_leaves_the_controller_running():
    """Issue 10: hip_mass=0.5 (in range) on the controller failed the cross-check
    foot_mass < hip_mass as a ParamError the callback did not catch: no reply, a traceback,
    a dead controller. Now a refusal with the reason, and the node keeps its values."""
    from rclpy.parameter import Parameter
    from biped_controller.controller_node import ControllerNode
    ctx = node_support.init_context([], 23)
    try:
        node = ControllerNode(context=ctx)
        before = node.get_parameter("hip_mass").value
        r = node.set_parameters([Parameter("hip_mass", value=0.5)])[0]
        assert not r.successful and "foot_mass" in r.reason and "hip_mass" in r.reason, r
        assert node.get_parameter("hip_mass").value == before
        good = node.set_parameters([Parameter("impulse_gain_a", value=118.0)])[0]
        assert good.successful, good.reason
        _assert_types_kept(node)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


# -- faults -----------------------------------------------------------------------------------
def test_a_silent_controller_times_out():
    """A peer that matches the command topics but never answers: command_timeout."""
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState
    from biped_sim.ros.simulator_node import SimulatorNode
    from rclpy.parameter import Parameter
    ctx = node_support.init_context([], 37)
    try:
        sim = SimulatorNode(context=ctx, parameter_overrides=[Parameter("command_timeout", value=0.5)])
        mute = rclpy.create_node("mute_controller", context=ctx)
        mute.create_publisher(JointState, contract.HIP_TORQUE_CMD, node_support.qos(contract.HIP_TORQUE_CMD))
        mute.create_publisher(Vector3Stamped, contract.HEEL_IMPULSE_CMD, node_support.qos(contract.HEEL_IMPULSE_CMD))
        mute.create_subscription(JointState, contract.JOINT_STATES, lambda m: None, node_support.qos(contract.JOINT_STATES))
        mute.create_subscription(JointState, contract.HEEL_STRIKE, lambda m: None, node_support.qos(contract.HEEL_STRIKE))
        ex = node_support.make_executor(ctx)
        ex.add_node(sim)
        ex.add_node(mute)
        assert node_support.spin_until(ex, lambda: sim.finished, timeout=30.0), "simulator did not give up"
        assert sim.outcome["state"] == "timeout", sim.outcome
        assert sim.outcome["message"].startswith(
            "step 0: no hip_torque_cmd from biped_controller within command_timeout=0.5 s"), sim.outcome
        for n in (sim, mute):
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_an_exception_in_the_run_still_finalizes_the_bag(tmp_path, monkeypatch):
    from biped_sim.ros import simulator_node
    calls = {"n": 0}
    original = simulator_node.SimulatorNode._summary

    def broken(self, *a):
        calls["n"] += 1
        if calls["n"] == 5:
            raise RuntimeError("injected failure")
        return original(self, *a)
    monkeypatch.setattr(simulator_node.SimulatorNode, "_summary", broken)
    path = str(tmp_path / "exc.mcap")
    with pytest.raises(Exception, match="injected failure"):
        run(WalkerParams(torque_law="exact"), RunSettings(steps=20), bag=path, domain_id=38,
            progress=False, stop=_stop())
    bag = open_bag(path)
    assert not bag.recovered, bag.recovery_note
    assert bag.topics["/step_summary"].count == 4, bag.topics["/step_summary"]
    assert "biped_walker/run" in bag.metadata


def test_hears_waits_for_the_named_publisher_and_every_match():
    """node_support.hears (the simulator's check that it hears the recorder's acks before
    step 0): False without the named publisher, True once it is matched (a condition with a
    deadline, no fixed sleep). Domain 79."""
    import time
    from std_msgs.msg import Int64MultiArray
    ctx = node_support.init_context([], 79)
    qos = node_support.qos(contract.RECORDER_ACK)
    try:
        listener = rclpy.create_node("listener", context=ctx)
        sub = listener.create_subscription(Int64MultiArray, contract.RECORDER_ACK, lambda m: None, qos)
        assert not node_support.hears(listener, sub, [contract.RECORDER_NODE])
        talker = rclpy.create_node(contract.RECORDER_NODE, context=ctx)
        talker.create_publisher(Int64MultiArray, contract.RECORDER_ACK, qos)
        t_end = time.monotonic() + 30
        while not node_support.hears(listener, sub, [contract.RECORDER_NODE]):
            assert time.monotonic() < t_end, "the recorder's publisher never matched in 30 s"
            time.sleep(0.01)
        assert not node_support.hears(listener, sub, [contract.RECORDER_NODE, "nobody"])
        talker.destroy_node()
        listener.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("hearing", [False, True], ids=["deaf", "hearing"])
def test_the_walk_waits_for_an_acknowledgement_that_the_recorder_hears(hearing):
    """A stand-in recorder subscribes to every topic and acknowledges, but says ``hearing`` 0:
    the simulator does not start, and its startup timeout names the missing acknowledgement
    (the graph-only check it replaced would have started it: its subscription heard that
    recorder). With ``hearing`` 1 the same stand-in lets it walk. Domain 58 (deaf) and 59."""
    import time
    from std_msgs.msg import Int64MultiArray
    from biped_sim.app.run import _overrides, node_parameters
    from biped_sim.ros.ack_window import ack_labels
    from biped_sim.ros.simulator_node import SimulatorNode
    from biped_sim.ros.recorder_node import ACKED, SUBSCRIBED
    from biped_controller.controller_node import ControllerNode
    from std_msgs.msg import MultiArrayDimension
    ctx = node_support.init_context([], 59 if hearing else 58)
    per_node = node_parameters(WalkerParams(torque_law="exact"),
                               RunSettings(steps=5, startup_timeout=4.0), recorder=True)
    nodes, ex = [], None
    try:
        sim = SimulatorNode(context=ctx, parameter_overrides=_overrides(per_node[contract.SIMULATOR_NODE]))
        ctl = ControllerNode(context=ctx, parameter_overrides=_overrides(per_node[contract.CONTROLLER_NODE]))
        fake = rclpy.create_node(contract.RECORDER_NODE, context=ctx)
        nodes += [sim, ctl, fake]
        for t in SUBSCRIBED:                # what the recorder reads, on the walk's own names
            fake.create_subscription(node_support.msg_class(contract.topic(t).type), contract.own_name(t),
                                     lambda m: None, node_support.qos(t, keep_all=True))
        ack_pub = fake.create_publisher(Int64MultiArray, contract.RECORDER_ACK,
                                        node_support.qos(contract.RECORDER_ACK))
        labels = ack_labels(ACKED)
        ack = Int64MultiArray(data=[0] * len(ACKED) + [0, int(hearing)])
        ack.layout.dim = [MultiArrayDimension(label=",".join(labels), size=len(labels), stride=len(labels))]
        fake.create_timer(0.05, lambda: ack_pub.publish(ack))
        ex = node_support.make_executor(ctx)
        for n in nodes:
            ex.add_node(n)
        t_end = time.monotonic() + 60
        walking = lambda: sim.seq.phase.name != "WAITING"          # noqa: E731
        while not (sim.finished or (hearing and walking())):
            assert time.monotonic() < t_end, "neither walked nor timed out in 60 s"
            ex.spin_once(timeout_sec=0.05)
        assert sim.window.last_heard is not None, "no acknowledgement arrived"
        if hearing:
            assert walking(), sim.outcome
        else:
            assert sim.outcome["state"] == "timeout" and sim.seq.k == 0, sim.outcome
            assert "biped_recorder (acknowledging on _biped/recorder_ack that it hears" in \
                sim.outcome["message"], sim.outcome["message"]
    finally:
        node_support.teardown(ctx, nodes, ex)


def test_an_unknown_live_parameter_is_refused_by_name():
    """Issue 10: ``ros2 param set /biped_simulator bogus 1`` was refused as "undeclared
    parameter(s): []"; through the node's set_parameters service it now names the parameter
    and what is accepted. Domain 104."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from biped_sim.ros.simulator_node import SimulatorNode
    ctx = node_support.init_context([], 104)
    nodes, ex = [], None
    try:
        sim = SimulatorNode(context=ctx)
        user = rclpy.create_node("user", context=ctx)
        nodes += [sim, user]
        ex = node_support.make_executor(ctx)
        for n in nodes:
            ex.add_node(n)
        client = user.create_client(SetParameters, f"/{contract.SIMULATOR_NODE}/set_parameters")
        assert client.wait_for_service(timeout_sec=30), "no set_parameters service in 30 s"
        req = SetParameters.Request(parameters=[Parameter("bogus", value=1.0).to_parameter_msg(),
                                                Parameter("x0", value=-0.22).to_parameter_msg()])
        future = client.call_async(req)
        ex.spin_until_future_complete(future, timeout_sec=30)
        assert future.done(), "no reply from set_parameters in 30 s"
        bad, good = future.result().results
        assert not bad.successful and bad.reason.startswith("unknown parameter(s) bogus; accepted:") \
            and "impulse_offset_c" not in bad.reason and "x0" in bad.reason, bad.reason
        assert good.successful and sim.get_parameter("x0").value == -0.22, good.reason
    finally:
        node_support.teardown(ctx, nodes, ex)


def test_analyze_compares_each_stretch_with_the_theory_of_its_parameters(tmp_path):
    """Issue 10: after a live ``impulse_gain_a`` 117 -> 118 on the controller, analyze compared
    the whole walk with the theory of 117. Now the bag's update record cuts the walk: steps
    after the update are fitted alone and compared with the fixed point (14) of a = 118, which
    they approach (linear plant, exact law: x_{k+1} = f(x_k) is the map (13), so the return-map
    fit of a stretch recovers its fixed point to the fit's standard error). Domain 105."""
    from rclpy.parameter import Parameter
    from biped_sim.app.analysis import analyze
    from biped_sim.app.run import _overrides, node_parameters
    from biped_sim.ros.recorder_node import RecorderNode
    from biped_sim.ros.simulator_node import SimulatorNode
    from biped_sim.theory.closed_form import theory
    from biped_controller.controller_node import ControllerNode
    path = str(tmp_path / "update.mcap")
    params = WalkerParams(torque_law="exact")
    per_node = node_parameters(params, RunSettings(steps=60, publish_rate=20.0), recorder=True)
    ctx = node_support.init_context([], 105)
    nodes, ex, rec = [], None, None
    try:
        rec = RecorderNode(path, context=ctx)
        sim = SimulatorNode(context=ctx, parameter_overrides=_overrides(per_node[contract.SIMULATOR_NODE]))
        ctl = ControllerNode(context=ctx, parameter_overrides=_overrides(per_node[contract.CONTROLLER_NODE]))
        nodes += [sim, ctl]
        ex = node_support.make_executor(ctx)
        for n in nodes:
            ex.add_node(n)
        updated = []

        def done() -> bool:
            if not updated and sim.k >= 20:
                r = ctl.set_parameters([Parameter("impulse_gain_a", value=118.0)])[0]
                assert r.successful, r.reason
                updated.append(sim.k)
            if not sim.finished:
                rec.drain(0.01)
                return False
            return rec.poll()
        assert node_support.spin_until(ex, done, None, timeout=120), "the walk did not end in 120 s"
    finally:
        if rec is not None:
            rec.close(None if rec.final else "the test ended before the final status")
        node_support.teardown(ctx, [*nodes, rec], ex)
    a = analyze(path)
    assert [s["parameters"]["impulse_gain_a"] for s in a.segments] == [117.0, 118.0], a.segments
    first, second = a.segments
    assert first["from_step"] == 0 and second["to_step"] == 59, a.segments
    assert second["from_step"] in (updated[0], updated[0] + 1, updated[0] + 2), (updated, a.segments)
    for seg, a_value in ((first, 117.0), (second, 118.0)):
        x01 = theory(params.replace(impulse_gain_a=a_value)).x01
        fit = seg["fit"]
        assert seg["theory"]["x01"] == pytest.approx(x01, abs=1e-15)
        # the pair of the step the update came in is left out of the first fit (it mixes)
        assert abs(fit["fixed_point"] - x01) < max(1e-12, 10 * fit["stderr_fixed_point"]), (a_value, fit)
    # and the two fixed points differ by far more than that: the cut matters
    assert abs(first["theory"]["x01"] - second["theory"]["x01"]) > 1e-4
    assert any("steps from" in n and "theory of the new parameters" in n for n in a.notes), a.notes


# -- the public relay (biped_sim/ros/relay.py) ---------------------------------------------------
class _ForeignNode:
    """A node of a user's own in a context of its own, spun by a thread once :meth:`start`."""

    def __init__(self, domain: int, name: str):
        self.ctx = node_support.init_context([], domain)
        self.node = rclpy.create_node(name, context=self.ctx)

    def start(self):
        import threading
        self.ex = node_support.make_executor(self.ctx)
        self.ex.add_node(self.node)
        self.halt = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        return self

    def _spin(self):
        while not self.halt.is_set():
            self.ex.spin_once(timeout_sec=0.05)

    def close(self):
        self.halt.set()
        self.thread.join(10.0)
        node_support.teardown(self.ctx, [self.node], self.ex)


class _ForeignReader(_ForeignNode):
    """Raw subscriptions to the public names of the relayed topics, as ``ros2 topic echo`` or
    a bridge would make."""

    def __init__(self, domain: int):
        super().__init__(domain, "foreign_echo")
        self.got: dict[str, list[bytes]] = {t: [] for t in contract.relayed_topics()}
        for t in contract.relayed_topics():
            self.node.create_subscription(node_support.msg_class(contract.topic(t).type), t,
                                          self.got[t].append, node_support.qos(t, keep_all=True),
                                          raw=True)
        self.start()


def _bag_bytes(path: str, topic: str) -> list[bytes]:
    return [bytes(d) for _t, _ty, _l, _p, d in iter_messages(path, ["/" + topic.lstrip("/")])]


def test_a_foreign_reader_gets_the_public_copies_in_order_and_complete(tmp_path):
    """The walk's own copies go to the recorder on ``_biped/...``; a foreign reader of the
    public names gets the relay's copies: from its first message on, exactly the bag's messages
    of each relayed topic, byte for byte, in order, up to the last one (the relay sends what it
    has queued before the node goes). Domain 116."""
    import time
    from biped_sim.ros.relay import CAPACITY
    reader = _ForeignReader(116)
    try:
        path = str(tmp_path / "relay.mcap")
        # paced (real-time factor 10, about 3 s): the reader's listener keeps up on a loaded
        # machine, so no sample can leave the writer's keep_last history unacknowledged; no
        # rate limit (joint_states and /clock come at 500/s, the default limit: a catch-up
        # after a stall could go over it)
        report = run(WalkerParams(torque_law="exact"),
                     RunSettings(steps=25, real_time_factor=10.0, relay_rate=0.0),
                     bag=path, domain_id=116, progress=False, stop=_stop())
        assert report.state == "done", report.message
        want = {t: _bag_bytes(path, t) for t in contract.relayed_topics()}
        # fewer relayed messages than the relay's queue holds: however late its thread runs
        # (a loaded machine), it cannot have dropped one
        assert sum(map(len, want.values())) < CAPACITY, {t: len(w) for t, w in want.items()}
        t_end = time.monotonic() + 30
        while any(len(reader.got[t]) < 1 or reader.got[t][-1] != want[t][-1] for t in want):
            assert time.monotonic() < t_end, {t: len(g) for t, g in reader.got.items()}
            time.sleep(0.02)
        for t, got in reader.got.items():       # the bag's last len(got) messages, exactly
            assert got == want[t][len(want[t]) - len(got):], f"{t}: {len(got)} of {len(want[t])}"
        # (how early it matched is discovery's business: a step start at the latest)
        assert len(reader.got[contract.STEP_SUMMARY]) >= 1
    finally:
        reader.close()


def _final_statuses(path: str) -> dict:
    """The last ``/diagnostics`` values of each node in the bag at ``path``."""
    from biped_sim.bag.cdr import parse_diagnostic_array
    finals = {}
    for _t, _ty, _l, _p, data in iter_messages(path, ["/diagnostics"]):
        for st in parse_diagnostic_array(bytes(data))[1]:
            finals[st["name"]] = st["values"]
    return finals


def _is_subsequence(got: list, of: list) -> bool:
    it = iter(of)
    return all(any(g == x for x in it) for g in got)


def test_over_its_rate_the_relay_thins_the_sample_streams_never_a_step_start(tmp_path):
    """``relay_rate`` 1 (a message a second of each sample stream, after a burst): a foreign
    reader gets a subsequence of the bag's joint_states, /clock and walker_markers, byte for
    byte and in order, and yet every step start (the question a foreign controller answers)
    and every per-step message (heel strike, summary) from its first on; the simulator's final
    status counts the rest as ``relay_limited``; the bag has every message. Domain 169."""
    import time
    from biped_sim.model.params import spec
    assert spec("relay_rate")["default"] == 500
    reader = _ForeignReader(169)
    try:
        path = str(tmp_path / "thin.mcap")
        report = run(WalkerParams(torque_law="exact"), RunSettings(steps=200, relay_rate=1),
                     bag=path, domain_id=169, progress=False, stop=_stop())
        assert report.state == "done", report.message
        assert report.recorded == report.published, (report.recorded, report.published)
        final = _final_statuses(path)[contract.SIMULATOR_NODE]
        ours = contract.relayed_topics(contract.SIMULATOR_NODE)
        want = {t: _bag_bytes(path, t) for t in ours}
        per_step = (contract.HEEL_STRIKE, contract.STEP_SUMMARY)          # no limit on these
        # the reader takes all the relay had sent when the walk ended, and the last per-step
        # messages (what was queued then goes out after it)
        t_end = time.monotonic() + 30
        while (sum(len(reader.got[t]) for t in ours) < int(final["relay_sent"])
               or any(not reader.got[t] or reader.got[t][-1] != want[t][-1] for t in per_step)):
            assert time.monotonic() < t_end, (final, {t: len(reader.got[t]) for t in ours})
            time.sleep(0.02)
        js = contract.JOINT_STATES
        # 200 steps of about 60 samples: thousands left out at 1 a second
        assert int(final["relay_limited"]) > 200 * 30, final
        # a foreign reader, our controller: no foreign controller, so no question cut a gather
        assert int(final["relay_prompted"]) == 0, final
        for t in ours:
            assert _is_subsequence(reader.got[t], want[t]), f"{t}: not a subsequence of the bag's"
        assert reader.got[js], "the reader got no joint_states"
        first = want[js].index(reader.got[js][0])
        later = [d for d in want[js][first:] if len(cdr.parse_joint_state(d)[3]) == 0]  # starts
        assert len(later) >= 100 and _is_subsequence(later, reader.got[js]), (len(later), first)
        for t in per_step:
            got = reader.got[t]
            assert got and got == want[t][len(want[t]) - len(got):], f"{t}: {len(got)}"
        assert len(reader.got[js]) < len(later) + 200, "the swing samples were not thinned"
    finally:
        reader.close()


def test_a_stuck_public_relay_never_holds_the_walk(tmp_path, monkeypatch):
    """The relay's send blocks for good (a stand-in for a send into a dead reader's port): the
    walk still walks every step, the bag holds everything, and the simulator's final status
    counts what the full queue dropped. Every public writer counts as read (no foreign reader
    needed, none to discover in time). Domain 117."""
    import ctypes
    import threading
    from biped_sim.ros import relay as relay_mod
    gate, entered = threading.Event(), threading.Event()

    def stuck(_publisher, _msg, _allocation):
        entered.set()
        gate.wait(60.0)
        return 0
    fn = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)(stuck)
    monkeypatch.setattr(relay_mod, "rcl_publish_serialized_address",
                        lambda: ctypes.cast(fn, ctypes.c_void_p).value)
    monkeypatch.setattr(relay_mod.PublicRelay, "refresh",
                        lambda self: self.set_live(dict.fromkeys(self._live, True)))
    try:
        path = str(tmp_path / "stuck.mcap")
        # no rate limit: every message offered reaches the queue
        report = run(WalkerParams(torque_law="exact"), RunSettings(steps=120, relay_rate=0.0),
                     bag=path, domain_id=117, progress=False, stop=_stop())
        assert entered.is_set(), "the relay never had anything to send"
        assert report.state == "done", report.message
        assert report.recorded == report.published, (report.recorded, report.published)
        finals = _final_statuses(path)
        final = finals[contract.SIMULATOR_NODE]
        per_step = report.published[contract.JOINT_STATES] / 120
        assert int(final["relay_sent"]) == 0, final
        # everything offered but the one in the stuck send and the queue's 4096 was dropped
        assert int(final["relay_dropped"]) > 120 * per_step - relay_mod.CAPACITY - 1, final
        # the controller's relay is stuck too: its 240 commands all fit in its queue
        ctl = finals[contract.CONTROLLER_NODE]
        assert (ctl["state"], ctl["relay_sent"], ctl["relay_dropped"]) == ("done", "0", "0"), ctl
    finally:
        gate.set()


class _ForeignController(_ForeignNode):
    """A controller of a user's own, as the README describes it: a node in a context of its
    own that reads ``joint_states`` and ``heel_strike`` on their public names and answers on
    ``hip_torque_cmd`` and ``heel_impulse_cmd`` (the exact law (12) and (6), as ours would)."""

    def __init__(self, domain: int, params: WalkerParams, step: float):
        from geometry_msgs.msg import Vector3Stamped
        from sensor_msgs.msg import JointState
        from biped_sim.model.units import Units
        super().__init__(domain, "users_controller")
        self.params, self.step, self.units = params, step, Units.of(params)
        self.sent = {contract.HIP_TORQUE_CMD: [], contract.HEEL_IMPULSE_CMD: []}
        q = node_support.qos
        self.torque = self.node.create_publisher(JointState, contract.HIP_TORQUE_CMD, q(contract.HIP_TORQUE_CMD))
        self.impulse = self.node.create_publisher(Vector3Stamped, contract.HEEL_IMPULSE_CMD,
                                                  q(contract.HEEL_IMPULSE_CMD))
        self.node.create_subscription(JointState, contract.JOINT_STATES, self._joint_states,
                                      q(contract.JOINT_STATES))
        self.node.create_subscription(JointState, contract.HEEL_STRIKE, self._strike, q(contract.HEEL_STRIKE))
        self.start()

    def _joint_states(self, msg):
        from sensor_msgs.msg import JointState
        if msg.effort:                          # a swing sample: only step starts are asked
            return
        u = laws.exact_torque(self.units.state_model(msg.position, msg.velocity), self.params,
                              step=self.step)
        cmd = JointState(name=["hip"], effort=[u * self.units.torque])
        cmd.header.stamp = msg.header.stamp
        self.torque.publish(cmd)
        self.sent[contract.HIP_TORQUE_CMD].append(cmd.effort[0])

    def _strike(self, msg):
        from geometry_msgs.msg import Vector3Stamped
        cmd = Vector3Stamped()
        cmd.header.stamp, cmd.header.frame_id = msg.header.stamp, "trailing_leg"
        cmd.vector.x = laws.impulse(msg.velocity[0] * self.units.time, self.params) * self.units.impulse
        self.impulse.publish(cmd)
        self.sent[contract.HEEL_IMPULSE_CMD].append(cmd.vector.x)


def test_a_foreign_controller_on_the_public_names_drives_a_recorded_walk(tmp_path):
    """The simulator and the recorder read the commands on both names: a user's controller,
    on the public names only, drives the walk, every command it sent is in the bag exactly
    once, in order, and the recording ends without waiting for a final status of ours (the
    recorder saw no walk's own copy of the commands). Domain 118."""
    from biped_sim.app.run import _overrides, node_parameters
    from biped_sim.ros.recorder_node import RecorderNode
    from biped_sim.ros.simulator_node import SimulatorNode
    # the relay at 1 message/s: every swing sample is left out, but never a question (the step
    # start, the heel strike): without that the walk would stall at the second step
    params, settings = WalkerParams(torque_law="exact"), RunSettings(steps=30, relay_rate=1.0)
    user = _ForeignController(118, params, settings.integrator_step)
    ctx = node_support.init_context([], 118)
    try:
        path = str(tmp_path / "users.mcap")
        recorder = RecorderNode(path, context=ctx, parameters={"test": "foreign controller"})
        per_node = node_parameters(params, settings, recorder=True)
        sim = SimulatorNode(context=ctx, parameter_overrides=_overrides(per_node[contract.SIMULATOR_NODE]))
        ex = node_support.make_executor(ctx)
        ex.add_node(sim)                        # the recorder takes its messages in drain()

        def done() -> bool:                     # as biped_sim.app.run drives the recorder
            if not sim.finished:
                recorder.drain(0.01)
                return False
            return recorder.poll()
        assert node_support.spin_until(ex, done, timeout=60.0), (sim.outcome, recorder.counts)
        assert sim.outcome["state"] == "done", sim.outcome
        assert not recorder.expect_controller and recorder.end_note is None, recorder.end_note
        for n in (sim, recorder):
            n.destroy_node()
        torques = [cdr.parse_joint_state(bytes(d))[3][0]
                   for *_x, d in iter_messages(path, ["/" + contract.HIP_TORQUE_CMD])]
        impulses = [cdr.parse_vector3_stamped(bytes(d))[1]
                    for *_x, d in iter_messages(path, ["/" + contract.HEEL_IMPULSE_CMD])]
        assert torques == user.sent[contract.HIP_TORQUE_CMD] and len(torques) == 30
        assert impulses == user.sent[contract.HEEL_IMPULSE_CMD] and len(impulses) == 30
        final = _final_statuses(path)[contract.SIMULATOR_NODE]
        assert int(final["relay_limited"]) > 30 * 50
        # the simulator saw a foreign controller: its questions went out without the gather
        assert int(final["relay_prompted"]) > 0, final
    finally:
        user.close()
        rclpy.try_shutdown(context=ctx)
