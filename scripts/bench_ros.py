#!/usr/bin/env python3
"""Benchmark of the ROS 2 walk against its parts, measured side by side in one run.

- reference: the core's reference walker (biped_sim.model.hybrid.walk), no middleware;
- floor: the middleware alone: two nodes exchanging the same request/reply pairs and
  publishing the same number of messages of the same types and QoS per step, with prebuilt
  messages and no simulation (the floor controller deserializes every joint state, as the
  real one does); never with a recorder (it has no acknowledgement window: a recorder falls
  behind it). Its messages are Python messages, so each publish pays rclpy's conversion;
  the *floor of CDR bytes* publishes the same messages serialized once (``publish(bytes)``),
  the middleware's own cost. The walk publishes joint_states, /clock and walker_markers as
  CDR bytes (:mod:`biped_sim.ros.cdr_patch`), so both ratios are printed;
- ROS walk: SimulatorNode + ControllerNode in one process (EventsExecutor), without and
  with the recorder writing a bag; and ``--processes`` (startup excluded: timed from the
  first to the last step summary in the bag);
- real-time factor at the default publish rate; memory over a long run.

Target (issue 3): ROS walk <= 1.25 x (reference + floor) for the same steps, in one process;
real-time factor >= 100 at the default publish rate; memory flat over 100,000 steps. The walk
and the floor alternate ``--pairs`` times (a slow spell of the machine hits both); the ratio is
that of the medians.

    .venv/bin/python scripts/bench_ros.py [--steps 2000] [--pairs 3] [--memory-steps 100000]
    .venv/bin/python scripts/bench_ros.py --publish-costs      # one publish, three ways
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from biped_sim.bag import cdr, contract
from biped_sim.ros.environment import setup_environment

setup_environment()

import rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402

from biped_sim.bag.reader import iter_messages
from biped_sim.model import hybrid
from biped_sim.ros import node_support
from biped_sim.model.params import RunSettings, WalkerParams
from biped_sim.ros.recorder_node import RecorderNode
from biped_sim.app.run import node_parameters, run, _overrides
from biped_sim.ros.simulator_node import SimulatorNode
from biped_controller import laws  # noqa: E402
from biped_controller.controller_node import ControllerNode  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Vector3Stamped  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

DOMAIN = 110


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


class FloorSim(Node):
    """Publishes per step what the simulator publishes, answers nothing, computes nothing."""

    def __init__(self, ctx, counts: dict[str, int], steps: int, template_markers: MarkerArray,
                 raw: bool = False):
        super().__init__("floor_sim", context=ctx)
        self.pubs = {t: self.create_publisher(node_support.msg_class(contract.topic(t).type), t, node_support.qos(t))
                     for t in (contract.JOINT_STATES, contract.CLOCK, contract.HEEL_STRIKE, contract.STEP_SUMMARY, contract.MARKERS,
                               contract.DIAGNOSTICS)}
        self.create_subscription(JointState, contract.HIP_TORQUE_CMD, self.torque_callback,
                                 node_support.qos(contract.HIP_TORQUE_CMD))
        self.create_subscription(Vector3Stamped, contract.HEEL_IMPULSE_CMD, self.impulse_callback,
                                 node_support.qos(contract.HEEL_IMPULSE_CMD))
        self.steps = steps
        self.k = 0
        # per-step message budget (the swing samples; step starts and strikes are separate)
        self.samples = (counts[contract.JOINT_STATES] - (steps + 1)) / steps
        self.markers_per = (counts[contract.MARKERS] - (steps + 1)) / steps
        self.sent_samples = 0
        self.sent_markers = 0
        self.js_start = JointState(name=["stance_leg", "swing_leg"], position=[0.2, -0.2],
                                   velocity=[-0.6, -0.6])
        self.js = JointState(name=["stance_leg", "swing_leg"], position=[0.1, 0.0],
                             velocity=[-0.6, 0.3], effort=[0.0, 0.5])
        self.clock = Clock()
        self.markers = template_markers
        self.summary = Float64MultiArray(data=[0.0] * 9)
        if raw:     # the same messages serialized once: publish() hands rmw the CDR as it is
            from rclpy.serialization import serialize_message
            for name in ("js_start", "js", "clock", "markers", "summary"):
                setattr(self, name, serialize_message(getattr(self, name)))
        self.finished = False

    def start(self):
        self._step_start()

    def _step_start(self):
        if not isinstance(self.js_start, bytes):
            self.js_start.header.stamp.sec = self.k
        self.pubs[contract.CLOCK].publish(self.clock)
        self.pubs[contract.JOINT_STATES].publish(self.js_start)
        self.pubs[contract.MARKERS].publish(self.markers)
        if self.k >= self.steps:
            self.pubs[contract.DIAGNOSTICS].publish(DiagnosticArray())
            self.finished = True

    def torque_callback(self, msg):
        target = round(self.samples * (self.k + 1))
        while self.sent_samples < target:
            self.pubs[contract.CLOCK].publish(self.clock)
            self.pubs[contract.JOINT_STATES].publish(self.js)
            self.sent_samples += 1
        target = round(self.markers_per * (self.k + 1))
        while self.sent_markers < target:
            self.pubs[contract.MARKERS].publish(self.markers)
            self.sent_markers += 1
        self.pubs[contract.CLOCK].publish(self.clock)
        self.pubs[contract.HEEL_STRIKE].publish(self.js)

    def impulse_callback(self, msg):
        self.pubs[contract.STEP_SUMMARY].publish(self.summary)
        self.k += 1
        self._step_start()


class FloorController(Node):
    """Answers step starts and strikes with prebuilt commands, taking ``joint_states`` as the
    real controller does in each floor: issue 3's floor deserializes every joint state and has
    ``use_sim_time`` (its TimeSource takes every /clock message), as the controller did then;
    the floor of CDR bytes (``raw``) takes the bytes and reads the stamp and the effort count
    only, without ``use_sim_time``, as the controller does now."""

    def __init__(self, ctx, raw: bool = False):
        from rclpy.parameter import Parameter
        super().__init__("floor_controller", context=ctx,
                         parameter_overrides=[Parameter("use_sim_time", value=not raw)])
        self.tp = self.create_publisher(JointState, contract.HIP_TORQUE_CMD, node_support.qos(contract.HIP_TORQUE_CMD))
        self.ip = self.create_publisher(Vector3Stamped, contract.HEEL_IMPULSE_CMD, node_support.qos(contract.HEEL_IMPULSE_CMD))
        self.create_subscription(JointState, contract.JOINT_STATES,
                                 self.js_bytes_callback if raw else self.js_callback,
                                 node_support.qos(contract.JOINT_STATES), raw=raw)
        self.create_subscription(JointState, contract.HEEL_STRIKE, self.strike_callback, node_support.qos(contract.HEEL_STRIKE))
        self.torque = JointState(name=["hip"], effort=[1.0])
        self.impulse = Vector3Stamped()

    def js_callback(self, msg):
        if len(msg.effort) == 0:
            self.torque.header.stamp = msg.header.stamp
            self.tp.publish(self.torque)

    def js_bytes_callback(self, data):
        ns, _p, _v, n_effort = cdr.parse_joint_state(data, want_values=False)
        if n_effort == 0:
            node_support.set_stamp(self.torque.header.stamp, ns)
            self.tp.publish(self.torque)

    def strike_callback(self, msg):
        self.impulse.header.stamp = msg.header.stamp
        self.ip.publish(self.impulse)


def time_ros_walk(params, settings, bag_path=None, domain=DOMAIN):
    ctx = node_support.init_context([], domain)
    per = node_parameters(params, settings, recorder=bool(bag_path))
    try:
        rec = RecorderNode(bag_path, context=ctx) if bag_path else None
        sim = SimulatorNode(context=ctx, parameter_overrides=_overrides(per[contract.SIMULATOR_NODE]))
        ctl = ControllerNode(context=ctx, parameter_overrides=_overrides(per[contract.CONTROLLER_NODE]))
        ex = node_support.make_executor(ctx)
        ex.add_node(sim)
        ex.add_node(ctl)
        # startup (discovery) excluded: wait until the simulator starts walking
        node_support.spin_until(ex, lambda: sim.phase != "waiting", poll=0.01,
                     tick=(rec.drain if rec else None))
        t0 = time.perf_counter()
        if rec:
            node_support.spin_until(ex, lambda: sim.finished and rec.poll(), poll=0.05,
                         tick=lambda: rec.drain(0.01))
        else:
            node_support.spin_until(ex, lambda: sim.finished, poll=0.05)
        wall = time.perf_counter() - t0
        counts = dict(sim.published)
        sim_s = sim.t_n * sim.units.time
        if rec:
            rec.close()
        markers = MarkerArray(markers=sim.markers)
        for n in (sim, ctl) + ((rec,) if rec else ()):
            n.destroy_node()
        return wall, counts, sim_s, markers
    finally:
        rclpy.try_shutdown(context=ctx)


def time_floor(counts, steps, markers, domain=DOMAIN + 1, raw=False):
    """The middleware floor, without a recorder: the floor publishes with no acknowledgement
    window, so a recorder beside it falls behind its keep_last histories and the time says
    nothing (measured 31 steps/s, against 101 for the walk with its window). ``raw``: the
    floor's messages are serialized once and published as CDR bytes (no rclpy conversion)."""
    ctx = node_support.init_context([], domain)
    try:
        fs = FloorSim(ctx, counts, steps, markers, raw=raw)
        fc = FloorController(ctx, raw=raw)
        ex = node_support.make_executor(ctx)
        ex.add_node(fs)
        ex.add_node(fc)

        def ready():
            return all(p.get_subscription_count() >= (1 if t in (contract.JOINT_STATES, contract.HEEL_STRIKE) else 0)
                       for t, p in fs.pubs.items())
        node_support.spin_until(ex, ready, poll=0.01)
        t0 = time.perf_counter()
        fs.start()
        node_support.spin_until(ex, lambda: fs.finished, poll=0.05)
        wall = time.perf_counter() - t0
        for n in (fs, fc):
            n.destroy_node()
        return wall
    finally:
        rclpy.try_shutdown(context=ctx)


def time_reference(params, steps):
    law = laws.torque_law(params.torque_law)
    hybrid.walk(params, law, laws.impulse, 5)
    t0 = time.perf_counter()
    res = hybrid.walk(params, law, laws.impulse, steps)
    assert res.steps_walked == steps, res.fall_reason
    return time.perf_counter() - t0


def processes_rate(params, settings, tmp):
    path = os.path.join(tmp, "proc.mcap")
    t0 = time.perf_counter()
    rep = run(params, settings, bag=path, processes=True, domain_id=DOMAIN + 2, progress=False,
              stop=node_support.StopFlag())
    total = time.perf_counter() - t0
    times = [log for topic, _t, log, _p, _d in iter_messages(path, ["/step_summary"])]
    walk = (times[-1] - times[0]) / 1e9 if len(times) > 1 else float("nan")
    return rep, total, walk, len(times)


def memory_run(params, steps, every):
    """RSS along a long one-process walk (no bag), sampled every ``every`` steps."""
    settings = RunSettings(steps=steps)
    ctx = node_support.init_context([], DOMAIN + 3)
    per = node_parameters(params, settings)
    samples = []
    try:
        sim = SimulatorNode(context=ctx, parameter_overrides=_overrides(per[contract.SIMULATOR_NODE]))
        ctl = ControllerNode(context=ctx, parameter_overrides=_overrides(per[contract.CONTROLLER_NODE]))
        ex = node_support.make_executor(ctx)
        ex.add_node(sim)
        ex.add_node(ctl)
        t0 = time.perf_counter()

        def tick():
            if sim.k >= len(samples) * every:
                samples.append((sim.k, rss_mb(), time.perf_counter() - t0))
                sys.stderr.write(f"\r  memory run: step {sim.k}/{steps}, RSS {samples[-1][1]:.1f} MB ")
        node_support.spin_until(ex, lambda: sim.finished, poll=0.05, tick=tick)
        samples.append((sim.k, rss_mb(), time.perf_counter() - t0))
        sys.stderr.write("\n")
        for n in (sim, ctl):
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    return samples


def publish_costs(rounds: int = 5, n: int = 4000) -> None:
    """Microseconds a publish of the walk's three busiest messages, no subscriber: rclpy's
    ``publish(msg)`` (conversion + serialization + rmw), ``publish(bytes)`` of the same CDR
    and the simulator's way (:mod:`biped_sim.ros.cdr_patch`: patch the numbers, publish the
    bytes); alternated ``rounds`` times, medians."""
    from rclpy.serialization import serialize_message
    from biped_sim.ros.cdr_patch import ClockBytes, JointStateBytes
    from biped_sim.ros.markers import WalkerMarkers
    ctx = node_support.init_context([], DOMAIN + 3)
    try:
        node = rclpy.create_node("publish_costs", context=ctx)
        js, clk, wm = JointStateBytes(contract.JOINT_NAMES), ClockBytes(), WalkerMarkers()
        kw = dict(k=3, foot_x=0.5, foot_world=(0.5, 0.0), leg_length=1.0,
                  footprints=[(0.4 * i, 0.0) for i in range(10)])
        cases = {
            contract.JOINT_STATES: (JointState, lambda i: js.encode(i, (0.1, 0.2), (0.3, 0.4), (0.0, 0.5))),
            contract.CLOCK: (Clock, lambda i: clk.encode(i)),
            contract.MARKERS: (MarkerArray, lambda i: wm.update(i, (0.1, 0.0, -0.2, 0.0), **kw)),
        }
        times: dict = {(t, w): [] for t in cases for w in ("msg", "bytes", "patch")}
        for topic, (cls, patch) in cases.items():
            pub = node.create_publisher(cls, topic, node_support.qos(topic))
            patch(0)
            msg = deserialize_message(patch(1), cls)
            raw = serialize_message(msg)
            ways = {"msg": lambda i: pub.publish(msg), "bytes": lambda i: pub.publish(raw),
                    "patch": lambda i: pub.publish(patch(i))}
            for _ in range(rounds):
                for way, f in ways.items():
                    t0 = time.perf_counter()
                    for i in range(n):
                        f(i)
                    times[(topic, way)].append((time.perf_counter() - t0) / n * 1e6)
        print(f"publish costs, us (no subscriber; medians of {rounds} rounds of {n}):")
        for topic in cases:
            m = {w: statistics.median(times[(topic, w)]) for w in ("msg", "bytes", "patch")}
            print(f"  {topic:16} publish(msg) {m['msg']:7.2f}   publish(bytes) {m['bytes']:6.2f}   "
                  f"patch + publish(bytes) {m['patch']:6.2f}")
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--process-steps", type=int, default=500)
    ap.add_argument("--memory-steps", type=int, default=100_000)
    ap.add_argument("--plant", default="linear")
    ap.add_argument("--pairs", type=int, default=3,
                    help="walk/floor pairs, interleaved; the ratios use the medians (default 3)")
    ap.add_argument("--publish-costs", action="store_true",
                    help="only time one publish of each busy message three ways, and stop")
    args = ap.parse_args()
    if args.publish_costs:
        publish_costs()
        return 0
    params = WalkerParams(torque_law="exact", plant=args.plant)
    settings = RunSettings(steps=args.steps)
    n = args.steps
    print(f"biped_walker ROS benchmark: {n} steps, plant {params.plant}, law exact, "
          f"publish_rate {settings.publish_rate:g} Hz, marker_rate {settings.marker_rate:g} Hz, "
          f"{os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        time_ros_walk(params, RunSettings(steps=20))                  # warm-up (JIT, imports)
        ref = time_reference(params, n)
        walks, floors, raw_floors, walk_bags = [], [], [], []
        for i in range(max(args.pairs, 1)):     # interleaved: a slow spell hits both sides
            walk, counts, sim_s, markers = time_ros_walk(params, settings)
            walks.append(walk)
            floors.append(time_floor(counts, n, markers))
            raw_floors.append(time_floor(counts, n, markers, DOMAIN + 5, raw=True))
            walk_bags.append(time_ros_walk(params, settings, os.path.join(tmp, f"w{i}.mcap"), DOMAIN + 4)[0])
            print(f"  pair {i + 1}: walk / (reference + floor) = {walks[-1] / (ref + floors[-1]):.3f}",
                  flush=True)
        walk, floor = statistics.median(walks), statistics.median(floors)
        raw_floor = statistics.median(raw_floors)
        walk_bag = statistics.median(walk_bags)
        ratios = [w / (ref + f) for w, f in zip(walks, floors)]
        print(f"medians of {len(walks)} pairs; per-pair ratios {min(ratios):.3f}-{max(ratios):.3f}")
        msgs = sum(counts.values())
        print(f"messages per step: {msgs / n:.1f} ({', '.join(f'{t} {c}' for t, c in counts.items())})")
        print(f"{'':32} {'wall s':>8} {'steps/s':>10}")
        for name, t in (("reference walker (no ROS)", ref), ("middleware floor", floor),
                        ("floor of CDR bytes", raw_floor),
                        ("ROS walk, one process", walk), ("ROS walk + recorder", walk_bag)):
            print(f"  {name:30} {t:8.3f} {n / t:10,.0f}")
        r1 = walk / (ref + floor)
        print(f"ratio ROS walk / (reference + floor)            = {r1:.3f}  (target <= 1.25)")
        print(f"ratio ROS walk / (reference + floor of bytes)   = {walk / (ref + raw_floor):.3f}  "
              "(the walk publishes joint_states, /clock, walker_markers as CDR bytes)")
        print(f"real-time factor, one process, no bag           = {sim_s / walk:,.0f}  (target >= 100)")
        print(f"real-time factor, one process, recording        = {sim_s / walk_bag:,.0f}")
        rep, total, pwalk, nsum = processes_rate(params, RunSettings(steps=args.process_steps), tmp)
        print(f"--processes, {args.process_steps} steps: {rep.state}, total {total:.2f} s (startup "
              f"and shutdown included), walk {pwalk:.3f} s = {(nsum - 1) / pwalk:,.0f} steps/s, "
              f"real-time factor {rep.sim_s / pwalk:,.0f} (walk only)")
    if args.memory_steps:
        every = max(args.memory_steps // 10, 1)
        samples = memory_run(params, args.memory_steps, every)
        print(f"memory over {args.memory_steps} steps (one process, no bag): "
              + ", ".join(f"{k}: {m:.1f} MB" for k, m, _ in samples))
        first = [m for k, m, _ in samples if k >= every]
        growth = first[-1] - first[0] if len(first) > 1 else 0.0
        print(f"RSS growth from step {every} to {samples[-1][0]}: {growth:+.1f} MB; "
              f"{samples[-1][0] / samples[-1][2]:,.0f} steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
