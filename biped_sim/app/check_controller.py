"""``biped-walk replay --check-controller``: does a live controller issue the recorded commands?

Runs a :class:`biped_controller.controller_node.ControllerNode` in this process (own Context
and domain) with the parameters of the bag's ``biped_walker/parameters`` record (the table
flags given on the command line override them), and replays the plant side of the bag into
it in lockstep: every ``/clock`` and ``joint_states`` message in order; after a step-start
``joint_states`` (empty effort) it waits for the controller's ``hip_torque_cmd`` (the torque
law (11)-(12)), after a ``heel_strike`` for its ``heel_impulse_cmd`` (the impulse (6)). Each
reply's CDR bytes are compared with the recorded reply to the same request (the next recorded
message of that topic): the computation is deterministic, so equal means bitwise equal. Every
step is checked (the states fed in are the recorded ones, so one difference does not
propagate); the report names the first differing step with both values. Exit 0 all equal,
1 a difference (or a missing reply), 2 a bad bag or flag.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Iterator, Optional

from biped_sim.bag import contract
from biped_sim.bag.playback import Controls, ReplayError
from biped_sim.bag.reader import Bag, check_chunks, iter_messages, open_bag
from biped_sim.model.params import WalkerParams, check_value, coerce, spec

JOINT_STATES = "/" + contract.JOINT_STATES
HEEL_STRIKE = "/" + contract.HEEL_STRIKE
PLANT_TOPICS = (JOINT_STATES, contract.CLOCK, HEEL_STRIKE)
REPLIES = (contract.HIP_TORQUE_CMD, contract.HEEL_IMPULSE_CMD)
DRIVER_NODE = "biped_replay_check"


@dataclass
class CheckReport:
    """The outcome of a check; ``to_json()`` is the ``--json`` output."""

    bag: str
    state: str = "not started"       # equal, differ, error, stopped
    parameters: dict[str, Any] = field(default_factory=dict)
    parameter_source: dict[str, str] = field(default_factory=dict)
    steps: int = 0
    torque_checked: int = 0
    impulse_checked: int = 0
    differences: int = 0
    first_difference: Optional[dict[str, Any]] = None
    notes: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    signal: Optional[str] = None

    @property
    def exit_code(self) -> int:
        if self.signal:
            return contract.signal_exit_code(self.signal)
        return 0 if self.state == "equal" else 1

    def to_json(self) -> dict[str, Any]:
        return dict(bag=self.bag, state=self.state, equal=self.state == "equal",
                    parameters=self.parameters, parameter_source=self.parameter_source,
                    steps=self.steps, torque_checked=self.torque_checked,
                    impulse_checked=self.impulse_checked, differences=self.differences,
                    first_difference=self.first_difference, notes=self.notes,
                    wall_s=self.wall_s, signal=self.signal)


def format_check(r: CheckReport) -> str:
    """The text summary of a check: the verdict, the first difference, overrides, notes."""
    law = r.parameters.get("torque_law", "?")
    head = {"equal": "equal", "differ": "DIFFERENT", "error": "ERROR",
            "stopped": "stopped"}.get(r.state, r.state)
    lines = [f"check-controller: {head}: {r.torque_checked} torque and {r.impulse_checked} "
             f"impulse commands compared over {r.steps} steps of {r.bag} (law {law}, "
             f"{r.wall_s:.2f} s)"]
    if r.differences:
        lines.append(f"  {r.differences} command(s) differ")
    fd = r.first_difference
    if fd:
        lines.append(f"  first difference: step {fd['step']} {fd['topic']} (stamp "
                     f"{fd['stamp_ns']} ns): recorded {fd['recorded']}, replayed "
                     f"{fd['replayed']}")
    overridden = [k for k, s in r.parameter_source.items() if s == "command line"]
    if overridden:
        lines.append("  overridden: " + ", ".join(f"{k}={r.parameters[k]}" for k in overridden))
    lines += [f"  note: {n}" for n in r.notes]
    return "\n".join(lines)


def describe_command(topic: str, data: Optional[bytes]) -> Any:
    """The value of a command for the report: the number, its float.hex, the stamp."""
    if data is None:
        return None
    from biped_sim.ros import node_support
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    try:
        if topic.endswith(contract.HIP_TORQUE_CMD):
            m = deserialize_message(data, JointState)
            v = float(m.effort[0]) if len(m.effort) else None
        else:
            m = deserialize_message(data, Vector3Stamped)
            v = float(m.vector.x)
    except Exception as exc:  # a damaged recorded message
        return {"undecodable": str(exc).splitlines()[0]}
    return {"value": v, "hex": v.hex() if v is not None else None,
            "stamp_ns": node_support.stamp_ns(m.header.stamp)}


def controller_parameters(bag: Bag, fields, overrides: dict[str, Any],
                          report: CheckReport) -> dict[str, Any]:
    """The controller's parameter values: command line, else the bag's record, else the
    table default (``report.parameter_source`` says which); ReplayError if one is bad."""
    from biped_sim.bag.walk import recorded_parameters   # numpy: only when a check runs
    recorded = recorded_parameters(bag)
    if not recorded:
        report.notes.append("the bag has no biped_walker/parameters record: table defaults")
    values: dict[str, Any] = {}
    for k in fields:
        if k in overrides:
            values[k], report.parameter_source[k] = overrides[k], "command line"
        elif k in recorded:
            values[k], report.parameter_source[k] = recorded[k], "bag"
        else:
            values[k], report.parameter_source[k] = spec(k)["default"], "default"
    try:
        for k, v in values.items():
            values[k] = coerce(k, v)
            check_value(k, values[k])
        WalkerParams.from_mapping({k: v for k, v in values.items()
                                   if k in contract.CONTROLLER_FIELDS})
    except ValueError as exc:
        raise ReplayError(f"controller parameters: {exc}") from None
    report.parameters = dict(values)
    return values


class Lockstep:
    """The driver node: plays the plant side to the controller, one request at a time."""

    def __init__(self, ctx, executor, bag: Bag, report: CheckReport, controls: Controls,
                 reply_timeout: float) -> None:
        from rclpy.node import Node
        self.bag, self.report, self.controls = bag, report, controls
        self.executor, self.reply_timeout = executor, reply_timeout
        self.recorded: dict[str, Iterator] = {t: iter_messages(bag, ["/" + t]) for t in REPLIES}
        self.recorded_ended = {t: False for t in REPLIES}
        self.node = Node(DRIVER_NODE, context=ctx)
        try:                 # the caller only learns of the node once it is complete
            self._create_endpoints()
            executor.add_node(self.node)
        except BaseException:
            self.node.destroy_node()
            raise

    def _create_endpoints(self) -> None:
        """The plant-side publishers and the two reply subscriptions (raw CDR bytes)."""
        from biped_sim.ros import node_support
        from geometry_msgs.msg import Vector3Stamped
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        qos = node_support.qos

        def writers(cls, key: str) -> list:
            # as the simulator: the public name (a foreign controller's) and, for the heel
            # strikes, the hidden copy our controller reads (contract.own_name)
            return [self.node.create_publisher(cls, name, qos(key), event_callbacks=node_support.NO_PUB_EVENTS)
                    for name in dict.fromkeys((contract.own_name(key), key))]
        # the step starts again on _biped/step_start, where our controller reads them
        self.step_start = self.node.create_publisher(JointState, contract.STEP_START,
                                                     qos(contract.STEP_START),
                                                     event_callbacks=node_support.NO_PUB_EVENTS)
        self.pub = {JOINT_STATES: writers(JointState, contract.JOINT_STATES),
                    HEEL_STRIKE: writers(JointState, contract.HEEL_STRIKE),
                    contract.CLOCK: writers(Clock, contract.CLOCK)}
        self.replies = {contract.HIP_TORQUE_CMD: deque(), contract.HEEL_IMPULSE_CMD: deque()}
        copies = contract.Copies()

        def reader(topic: str):
            # the first copy of each stamp: our controller publishes the walk's own copy
            # (hidden) and the public one, a foreign controller the public one only
            q = self.replies[topic]
            return lambda m: q.append(m) if copies.first(topic, copies.key(m)) else None
        self.subs = {t: [self.node.create_subscription(cls, name, reader(t), qos(t), raw=True,
                                                       event_callbacks=node_support.NO_SUB_EVENTS)
                         for name in dict.fromkeys((contract.own_name(t), t))]
                     for t, cls in ((contract.HIP_TORQUE_CMD, JointState),
                                    (contract.HEEL_IMPULSE_CMD, Vector3Stamped))}

    def discovered(self, discovery_timeout: float) -> bool:
        """Spin until the controller and the driver see each other (False: timeout, stop)."""
        from biped_sim.ros import node_support
        return node_support.spin_until(
            self.executor,
            lambda: any(p.get_subscription_count() >= 1 for p in (*self.pub[JOINT_STATES], self.step_start))
            and any(p.get_subscription_count() >= 1 for p in self.pub[HEEL_STRIKE])
            and all(node_support.hears_command_writer(self.node, *subs) for subs in self.subs.values()),
            self.controls, timeout=discovery_timeout, poll=0.02)

    def next_recorded(self, topic: str) -> Optional[bytes]:
        """The next recorded message of ``topic`` (None at its end)."""
        if self.recorded_ended[topic]:
            return None
        for _t, _ty, _log, _pub, data in self.recorded[topic]:
            return data
        self.recorded_ended[topic] = True
        return None

    def exchange(self, topic: str, step: int, stamp_ns: int) -> bool:
        """Wait for the reply on ``topic``, compare with the recorded one; False = stop."""
        from biped_sim.ros import node_support
        report, q = self.report, self.replies[topic]
        if not node_support.spin_until(self.executor, lambda: bool(q), self.controls,
                                       timeout=self.reply_timeout, poll=0.05):
            if self.controls:
                return False
            got = None
        else:
            got = bytes(q.popleft())
        rec = self.next_recorded(topic)
        if rec is None and got is not None:
            report.notes.append(f"step {step} {topic}: the bag has no recorded reply "
                                "(the run ended before it was recorded): not compared")
            return True
        if topic == contract.HIP_TORQUE_CMD:
            report.torque_checked += 1
        else:
            report.impulse_checked += 1
        if got == rec:
            return True
        report.differences += 1
        if report.first_difference is None:
            report.first_difference = dict(
                step=step, topic=topic, stamp_ns=stamp_ns,
                recorded=describe_command(topic, rec),
                replayed=(describe_command(topic, got) if got is not None else
                          f"no reply within {self.reply_timeout:g} s"))
        return got is not None

    def feed(self) -> bool:
        """Play the plant side in order, exchanging at every request; False if one failed."""
        from biped_sim.ros import node_support
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState
        step, ok = -1, True
        for topic, _ty, _log, _pub, data in iter_messages(self.bag, list(PLANT_TOPICS)):
            if self.controls:
                break
            for pub in self.pub[topic]:
                pub.publish(data)
            if topic == contract.CLOCK:
                continue
            m = deserialize_message(data, JointState)
            stamp = node_support.stamp_ns(m.header.stamp)
            if topic == JOINT_STATES:
                if len(m.effort) != 0:
                    continue                       # a swing sample: no reply expected
                self.step_start.publish(data)
                step += 1
                ok = self.exchange(contract.HIP_TORQUE_CMD, step, stamp)
            else:
                ok = self.exchange(contract.HEEL_IMPULSE_CMD, max(step, 0), stamp)
            if not ok:
                break
        self.report.steps = step + 1
        return ok

    def unanswered_note(self) -> None:
        """Note the recorded commands left over (no request for them in the bag)."""
        extra = {t: sum(1 for _ in self.recorded[t]) for t in REPLIES
                 if not self.recorded_ended[t]}
        extra = {t: n for t, n in extra.items() if n}
        if extra:
            self.report.notes.append("recorded commands with no request in the bag: "
                                     + ", ".join(f"{t} {n}" for t, n in extra.items()))


def _verdict(report: CheckReport, controls: Controls, ok: bool) -> None:
    report.signal = controls.signal
    if controls:
        report.state = "stopped"
    elif not ok or report.differences:
        report.state = "differ"
    elif report.torque_checked == 0:
        report.state = "error"
        report.notes.append("no step start in the bag: nothing was compared")
    else:
        report.state = "equal"


def _check_decodable(bag: Bag) -> None:
    """Every plant-side message decodes as its contract type, before anything is published:
    a recorded message with damaged CDR (its chunk's CRC intact) was an RMWError traceback in
    the middle of the check. ReplayError naming the first one."""
    from rclpy.serialization import deserialize_message
    from biped_sim.ros import node_support
    types = {"/" + t.name.lstrip("/"): t.type for t in contract.topics()}
    classes = {t: node_support.msg_class(types["/" + t.lstrip("/")]) for t in PLANT_TOPICS}
    counts: dict[str, int] = {}
    for topic, _ty, _log, _pub, data in iter_messages(bag, list(PLANT_TOPICS)):
        counts[topic] = counts.get(topic, 0) + 1
        try:
            deserialize_message(data, classes[topic])
        except Exception as exc:  # rclpy raises RMWError (and others) for bad bytes
            raise ReplayError(f"{bag.path}: message {counts[topic]} on {topic} cannot be decoded "
                              f"as {types['/' + topic.lstrip('/')]} "
                              f"({str(exc).splitlines()[0].split(', at ')[0]})") from None


def check_controller(path: str, overrides: dict[str, Any], *, domain_id: int = 0,
                     reply_timeout: float = 10.0, discovery_timeout: float = 15.0,
                     controls: Optional[Controls] = None) -> CheckReport:
    """Replay the plant side of ``path`` into a live ControllerNode in lockstep; compare.

    Parameters
    ----------
    path : str
        A bag of ``biped-walk run`` (it needs ``joint_states`` and ``heel_strike``).
    overrides : dict
        Table values given on the command line (they win over the bag's record).
    domain_id : int
        The ROS domain of the private Context.
    reply_timeout, discovery_timeout : float
        Wall seconds to wait for each command, and for the two nodes to see each other.
    controls : Controls, optional
        Stop requests (signal handlers installed by the CLI).

    Raises
    ------
    BagError, ReplayError
        Not a readable bag of a run, or a bad controller parameter.
    """
    bag = open_bag(path)
    check_chunks(bag)                    # a corrupt chunk is refused before the check starts
    missing = [t for t in PLANT_TOPICS if t not in bag.topics and t != contract.CLOCK]
    if missing:
        raise ReplayError(f"{path}: no {', '.join(missing)} topic: not a bag of `biped-walk run` "
                          "(--check-controller needs the plant side)")
    _check_decodable(bag)
    # rclpy: only for a readable bag of a run
    from biped_controller.controller_node import FIELDS, ControllerNode
    from biped_sim.ros import node_support
    from rclpy.parameter import Parameter
    report = CheckReport(bag=path)
    values = controller_parameters(bag, FIELDS, overrides, report)
    controls = controls if controls is not None else Controls()
    t0 = time.monotonic()
    ctx = node_support.init_context([], domain_id)
    nodes: list = []
    try:
        nodes.append(ControllerNode(context=ctx, parameter_overrides=(
            [Parameter(k, value=v) for k, v in values.items()])))    # as run(): no use_sim_time
        executor = node_support.make_executor(ctx)
        executor.add_node(nodes[0])
        driver = Lockstep(ctx, executor, bag, report, controls, reply_timeout)
        nodes.append(driver.node)
        if driver.discovered(discovery_timeout):
            ok = driver.feed()
            driver.unanswered_note()
            _verdict(report, controls, ok)
        else:
            report.signal = controls.signal
            report.state = "stopped" if controls else "error"
            if not controls:
                report.notes.append(f"the controller was not discovered in "
                                    f"{discovery_timeout:g} s")
    finally:
        report.wall_s = time.monotonic() - t0
        node_support.teardown(ctx, nodes)
    return report
