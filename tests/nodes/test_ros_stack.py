"""The ROS 2 stack over pub/sub: nodes in one process, --processes, faults, bags.

Tier 2 and 3 of the test plan: nodes on a private Context and domain id (each test its own),
and the real entrypoint in subprocesses. Reference values come from the core's reference
walker (biped_sim.model.hybrid.walk), which needs no middleware.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from biped_sim.bag.reader import iter_messages, open_bag
from biped_sim.bag import contract
from biped_sim.model import hybrid
from biped_sim.model.params import RunSettings, WalkerParams
from biped_sim.model.units import Units
from biped_controller import laws

import rclpy  # noqa: E402  (conftest sets the environment)
from rclpy.serialization import deserialize_message  # noqa: E402

from biped_sim.ros import node_support
from biped_sim.app.run import run

ROOT = Path(__file__).resolve().parents[2]
ROUND_TRIP = 1e-12    # SI <-> normalised conversions at the node boundary cost a few ulps


def _stop():
    return node_support.StopFlag()            # not installed: pytest keeps its own SIGINT handling


def read_bag(path):
    """Per-topic lists of (log_ns, decoded message) from a bag, via our streaming reader."""
    bag = open_bag(path)
    out: dict[str, list] = {}
    classes = {}
    for topic, type_name, log, pub, data in iter_messages(bag):
        cls = classes.setdefault(type_name, node_support.msg_class(type_name))
        out.setdefault(topic, []).append(deserialize_message(data, cls))
    return bag, out


def stride_from_bag(path, params):
    """x_k, u_k, p_k, tau_k (normalised) from the raw topics of a bag."""
    units = Units.of(params)
    _, msgs = read_bag(path)
    starts = [m for m in msgs.get("/joint_states", []) if len(m.effort) == 0]
    x = np.array([units.state_model(m.position, m.velocity)[1] for m in starts])
    u = np.array([units.u_from_torque(m.effort[0]) for m in msgs.get("/hip_torque_cmd", [])])
    p = np.array([units.p_from_impulse(m.vector.x) for m in msgs.get("/heel_impulse_cmd", [])])
    strikes = [node_support.stamp_ns(m.header.stamp) for m in msgs.get("/heel_strike", [])]
    return x, u, p, strikes, msgs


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
    x, u, p, strikes, msgs = stride_from_bag(path, params)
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
    """Deterministic: two runs with the same parameters publish byte-identical messages."""
    params = WalkerParams(plant="nonlinear", torque_law="exact")
    contents = []
    for i in range(2):
        path = str(tmp_path / f"d{i}.mcap")
        run(params, RunSettings(steps=8), bag=path, domain_id=21 + i, progress=False, stop=_stop())
        by_topic: dict[str, list[bytes]] = {}
        for topic, _t, _log, _pub, data in iter_messages(path):
            by_topic.setdefault(topic, []).append(data)
        contents.append(by_topic)
    assert contents[0].keys() == contents[1].keys()
    for topic in contents[0]:
        if topic == "/diagnostics":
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
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def _env(domain: int) -> dict:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


@pytest.mark.parametrize("module,arg,needle", [
    ("biped_sim.ros.simulator_node", "hip_mass:=-1.0", "hip_mass"),
    ("biped_sim.ros.simulator_node", "plant:=quadratic", "plant"),
    ("biped_sim.ros.simulator_node", "steps:=1.5", "steps"),
    ("biped_controller.controller_node", "impulse_gain_a:=-3", "impulse_gain_a"),
    ("biped_controller.controller_node", "torque_law:=magic", "torque_law"),
])
def test_bad_node_parameter_is_one_line_exit_2(module, arg, needle):
    r = subprocess.run([sys.executable, "-m", module, "--ros-args", "-p", arg],
                       capture_output=True, text=True, env=_env(24), timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_bad_run_flags_are_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    impulse_gain_b: 3\n")
    for args, needle in ([["--steps", "-4"], "steps"], [["--publish-rate", "0"], "publish_rate"],
                         [["--params-file", str(bad)], "impulse_gain_b"],
                         [["--params-file", str(tmp_path / "none.yaml")], "none.yaml"],
                         [["--bag", str(tmp_path)], "directory"],
                         [["--domain-id", "999"], "999"]):
        r = subprocess.run([sys.executable, "-m", "biped_sim.app.cli", "run", *args],
                           capture_output=True, text=True, env=_env(25), timeout=60)
        assert r.returncode == 2, (args, r.returncode, r.stderr)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and needle in lines[0], (args, r.stderr)


# -- the entrypoint in subprocesses ----------------------------------------------------------
def _run_cli(args, domain, timeout=120):
    return subprocess.run([sys.executable, "-m", "biped_sim.app.cli", "run", "--json",
                           "--domain-id", str(domain), *args],
                          capture_output=True, text=True, env=_env(domain), timeout=timeout)


def _assert_complete_bag(path, steps):
    bag = open_bag(path)
    assert not bag.recovered, bag.recovery_note
    run_meta = bag.metadata.get("biped_walker/run", {})
    assert run_meta.get("state") == "done", run_meta
    n_summary = bag.topics["/step_summary"].count
    assert n_summary == steps, (n_summary, steps)
    for topic, info in bag.topics.items():
        key = "published " + topic.lstrip("/") if topic != "/clock" else "published /clock"
        if key in run_meta:
            assert int(run_meta[key]) == info.count, (topic, run_meta[key], info.count)
    return bag


@pytest.mark.parametrize("processes", [False, True], ids=["one-process", "processes"])
def test_run_leaves_a_complete_bag(tmp_path, processes):
    path = tmp_path / "x.mcap"
    args = ["--steps", "50", "--bag", str(path), "--law", "exact"] + (["--processes"] if processes else [])
    r = _run_cli(args, 26 + int(processes))
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["state"] == "done" and rep["steps_walked"] == 50, rep
    bag = _assert_complete_bag(str(path), 50)
    ref = reference(WalkerParams(torque_law="exact"), 50)
    x, *_ = stride_from_bag(str(path), WalkerParams())
    np.testing.assert_allclose(x, ref.x[:50], rtol=0, atol=ROUND_TRIP, err_msg="x_k")
    assert bag.topics["/hip_torque_cmd"].count == 50, bag.topics["/hip_torque_cmd"]
    assert bag.topics["/heel_impulse_cmd"].count == 50


def test_two_runs_at_once_do_not_interfere(tmp_path):
    procs = []
    for i, a in enumerate((117.0, 118.5)):
        path = tmp_path / f"r{i}.mcap"
        procs.append((a, path, subprocess.Popen(
            [sys.executable, "-m", "biped_sim.app.cli", "run", "--json", "--domain-id", str(28 + i),
             "--steps", "40", "--law", "exact", "--a", str(a), "--bag", str(path)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(28 + i))))
    for a, path, pr in procs:
        out, err = pr.communicate(timeout=120)
        assert pr.returncode == 0, err
        _assert_complete_bag(str(path), 40)
        params = WalkerParams(torque_law="exact", impulse_gain_a=a)
        x, *_ = stride_from_bag(str(path), params)
        np.testing.assert_allclose(x, reference(params, 40).x[:40], rtol=0, atol=ROUND_TRIP,
                                   err_msg=f"run with a={a} heard the other run")


# -- faults -----------------------------------------------------------------------------------
def _wait_for_file(path, min_bytes, timeout=60.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if path.exists() and path.stat().st_size >= min_bytes:
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize("sig,processes", [(signal.SIGINT, False), (signal.SIGTERM, False),
                                           (signal.SIGINT, True), (signal.SIGTERM, True)],
                         ids=["SIGINT", "SIGTERM", "SIGINT-processes", "SIGTERM-processes"])
def test_signal_to_run_finalizes_the_bag(tmp_path, sig, processes):
    path = tmp_path / "long.mcap"
    domain = 30 + 2 * int(processes) + int(sig == signal.SIGTERM)
    pr = subprocess.Popen([sys.executable, "-m", "biped_sim.app.cli", "run", "--json",
                           "--domain-id", str(domain), "--steps", "1000000", "--law", "exact",
                           "--real-time", "20", "--bag", str(path)]
                          + (["--processes"] if processes else []),
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(domain))
    try:
        assert _wait_for_file(path, 200_000), "the run did not start recording"
        pr.send_signal(sig)
        out, err = pr.communicate(timeout=30)
    finally:
        if pr.poll() is None:
            pr.kill()
    assert pr.returncode == (130 if sig == signal.SIGINT else 143), (pr.returncode, err)
    rep = json.loads(out)
    assert rep["state"] == "stopped", rep
    bag = open_bag(str(path))
    assert not bag.recovered, bag.recovery_note
    assert bag.metadata["biped_walker/run"]["state"] == "stopped", bag.metadata["biped_walker/run"]
    assert bag.topics["/step_summary"].count == rep["steps_walked"], rep


def _signal_a_child(tmp_path, domain, module, sig, extra=()):
    """A long --processes run; ``sig`` to its child ``module`` once it records; its report."""
    path = tmp_path / "child.mcap"
    pr = subprocess.Popen([sys.executable, "-m", "biped_sim.app.cli", "run", "--json", "--processes",
                           "--domain-id", str(domain), "--steps", "1000000", "--real-time", "20",
                           "--law", "exact", "--bag", str(path), *extra],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(domain))
    try:
        assert _wait_for_file(path, 100_000), "the run did not start recording"
        children = subprocess.run(["pgrep", "-f", module, "-P", str(pr.pid)],
                                  capture_output=True, text=True).stdout.split()
        assert children, f"no {module} child process"
        os.kill(int(children[0]), sig)
        out, err = pr.communicate(timeout=60)
    finally:
        if pr.poll() is None:
            pr.kill()
    return pr.returncode, json.loads(out), open_bag(str(path))


def test_sigterm_to_the_simulator_process_ends_the_run(tmp_path):
    """SIGTERM to a node process (the simulator child of a --processes run)."""
    code, rep, bag = _signal_a_child(tmp_path, 34, "biped_sim.ros.simulator_node", signal.SIGTERM)
    assert rep["state"] == "stopped" and "SIGTERM" in rep["message"], rep
    assert not bag.recovered and bag.metadata["biped_walker/run"]["state"] == "stopped"


def test_sigterm_to_the_controller_process_ends_the_run(tmp_path):
    code, rep, bag = _signal_a_child(tmp_path, 19, "biped_controller.controller_node",
                                     signal.SIGTERM)
    assert rep["state"] == "stopped" and "biped_controller stopped (stopped by SIGTERM)" in rep["message"], rep
    assert not bag.recovered and bag.metadata["biped_walker/run"]["state"] == "stopped"


def test_controller_that_dies_times_out_and_the_bag_is_finalized(tmp_path):
    """SIGKILL the controller child: the simulator's command timeout ends the run."""
    code, rep, bag = _signal_a_child(tmp_path, 35, "biped_controller.controller_node",
                                     signal.SIGKILL, ("--command-timeout", "1"))
    assert rep["state"] == "timeout" and "controller died or never came" in rep["message"], rep
    assert code == 1, code
    assert not bag.recovered and bag.metadata["biped_walker/run"]["state"] == "timeout"


def test_controller_that_never_comes():
    r = subprocess.run([sys.executable, "-m", "biped_sim.ros.simulator_node", "--ros-args",
                        "-p", "startup_timeout:=1.0"], capture_output=True, text=True,
                       env=_env(36), timeout=60)
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert "no controller" in r.stderr and "startup_timeout=1 s" in r.stderr, r.stderr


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
        assert sim.outcome["message"].startswith("step 0: no hip_torque_cmd within command_timeout=0.5 s")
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


def test_nodes_as_console_scripts(tmp_path):
    """ros2 run-style: three processes (recorder, controller, simulator) with --ros-args."""
    bin_dir = Path(sys.executable).parent
    cfg = str(ROOT / "msg_configs" / "paper_period1.yaml")
    path = tmp_path / "sa.mcap"
    env = _env(39)
    rec = subprocess.Popen([str(bin_dir / "biped-record"), "--bag", str(path), "--params-file", cfg],
                           env=env, stderr=subprocess.PIPE, text=True)
    ctl = subprocess.Popen([str(bin_dir / "biped-controller"), "--ros-args", "--params-file", cfg,
                            "-p", "wait_for:=[biped_recorder]"],
                           env=env, stderr=subprocess.PIPE, text=True)
    sim = subprocess.run([str(bin_dir / "biped-sim"), "--ros-args", "--params-file", cfg,
                          "-p", "steps:=20", "-p", "wait_for:=[biped_recorder]"],
                         env=env, capture_output=True, text=True, timeout=120)
    try:
        assert sim.returncode == 0, sim.stderr
        assert ctl.wait(timeout=30) == 0, ctl.stderr.read()
        assert rec.wait(timeout=30) == 0, rec.stderr.read()
    finally:
        for p in (rec, ctl):
            if p.poll() is None:
                p.kill()
    bag = _assert_complete_bag(str(path), 20)
    assert bag.metadata["biped_walker/parameters"]["torque_law"] == "exact"
    x, *_ = stride_from_bag(str(path), WalkerParams())
    np.testing.assert_allclose(x, reference(WalkerParams(torque_law="exact"), 20).x[:20], rtol=0,
                               atol=ROUND_TRIP, err_msg="x_k of the three-process walk")


def test_sigkill_during_recording_is_recovered_and_analyze_says_so(tmp_path):
    """A recorder killed with SIGKILL cannot finalize: the bag is read up to its last chunk."""
    path = tmp_path / "killed.mcap"
    pr = subprocess.Popen([sys.executable, "-m", "biped_sim.app.cli", "run", "--domain-id", "9",
                           "--steps", "1000000", "--law", "exact", "--bag", str(path)],
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env(9))
    try:
        assert _wait_for_file(path, 1_500_000), "no chunk was written"
    finally:
        pr.kill()
        pr.wait()
    r = subprocess.run([sys.executable, "-m", "biped_sim.app.cli", "analyze", str(path), "--json"],
                       capture_output=True, text=True, env=_env(9), timeout=120)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["recovered"] is True and rep["recovery_note"], rep.get("recovery_note")
    assert rep["steps"] > 10, rep["steps"]
    ref = reference(WalkerParams(torque_law="exact"), rep["steps"])
    np.testing.assert_allclose(rep["x"][:rep["steps"]], ref.x[:rep["steps"]], rtol=0,
                               atol=ROUND_TRIP, err_msg="x_k of the recovered part")


def test_processes_without_a_bag_reports_the_walk():
    r = _run_cli(["--steps", "20", "--law", "exact", "--processes"], 8)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["state"] == "done" and rep["steps_walked"] == 20 and rep["bag"] is None, rep
    assert rep["recorded"]["step_summary"] == 20, rep
