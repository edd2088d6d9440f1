"""The simulator node: a thin ROS 2 adapter around the hybrid walker (:mod:`biped_sim.model.hybrid`).

Per step ``k`` (lockstep with a controller, see ``msg_configs/topics.yaml``):

1. publish the step-start state ``A_k`` on ``joint_states`` (and ``/clock``, markers) and wait
   for ``hip_torque_cmd`` stamped with the same sim time;
2. integrate the swing phase of the selected plant ((7), (25) or (1)) with that constant
   torque to heel strike ``2 theta + beta = 0``, located exactly
   (:func:`biped_sim.model.integrator.strike`), publishing ``joint_states`` on the global sim-time
   grid ``t = j / publish_rate`` and ``walker_markers`` on the ``marker_rate`` grid;
3. publish the pre-impact state on ``heel_strike`` and wait for ``heel_impulse_cmd``;
4. apply the impact map (2)-(5) with that impulse, publish ``step_summary``, go to 1.

The same parameters give the same message contents on every run (the stamps are sim time).
A fall, a missing command (``command_timeout``) or a stop ends the run with a final
``diagnostics`` status naming the step and the reason, and the count published per topic.
"""
from __future__ import annotations

import math
import time
from array import array
from typing import Any, Optional

import numpy as np

from biped_sim.bag import contract
from biped_sim.model import integrator, kinematics
from biped_sim.model.params import RunSettings, WalkerParams, specs
from biped_sim.ros import node_support
from biped_sim.model.hybrid import Swing, impact, initial_state
from biped_sim.model.plants import plant_id
from biped_sim.model.units import Units

from rclpy.node import Node  # noqa: E402  (ros_common set up the environment first)
from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import Point, Vector3Stamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import ColorRGBA, Float64MultiArray, MultiArrayDimension  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

#: The table fields the simulator owns (the plant side; the laws belong to the controller).
WALKER_FIELDS = ("hip_mass", "foot_mass", "leg_length", "gravity", "strike_angle", "plant", "x0")
RUN_FIELDS = tuple(s["name"] for s in specs(RunSettings))
FOOTPRINTS = 8
_NO_EFFORT = array("d")

OK, WARN, ERROR = 0, 1, 2          # DiagnosticStatus levels (bytes on the wire)


class SimulatorNode(Node):
    """Integrates the plant, locates heel strike, applies the impact map; publishes sim time.

    Parameters (ROS): the plant-side fields of :class:`~biped_sim.model.params.WalkerParams` and
    every field of :class:`~biped_sim.model.params.RunSettings`, with descriptors from the table,
    plus ``wait_for`` (node names, e.g. ``[biped_recorder]``, that must subscribe to every
    published topic before step 0). Live updates are validated and apply from the next step.
    """

    def __init__(self, *, context=None, parameter_overrides=None, name: str = contract.SIMULATOR_NODE):
        super().__init__(name, context=context, parameter_overrides=parameter_overrides or [])
        values = node_support.declare_table(self, WALKER_FIELDS + RUN_FIELDS)
        self.params = node_support.table_values({k: values[k] for k in WALKER_FIELDS})
        try:
            self.settings = RunSettings.from_mapping({k: values[k] for k in RUN_FIELDS})
        except ValueError as exc:
            raise node_support.ParamError(str(exc)) from None
        self.wait_for = list(self.declare_parameter("wait_for", [""]).value or [])
        self.wait_for = [n for n in self.wait_for if n]
        node_support.live_update_validator(self, WALKER_FIELDS + RUN_FIELDS, self._apply_update)
        self._pending_update: Optional[dict[str, Any]] = None

        self.pubs = {}
        for t in (contract.JOINT_STATES, contract.CLOCK, contract.HEEL_STRIKE, contract.STEP_SUMMARY, contract.MARKERS, contract.DIAGNOSTICS):
            self.pubs[t] = self.create_publisher(node_support.msg_class(contract.topic(t).type), t, node_support.qos(t))
        self.published = {t: 0 for t in self.pubs}
        self.torque_sub = self.create_subscription(
            JointState, contract.HIP_TORQUE_CMD, self.torque_callback, node_support.qos(contract.HIP_TORQUE_CMD))
        self.impulse_sub = self.create_subscription(
            Vector3Stamped, contract.HEEL_IMPULSE_CMD, self.impulse_callback, node_support.qos(contract.HEEL_IMPULSE_CMD))
        self.diag_sub = self.create_subscription(
            DiagnosticArray, contract.DIAGNOSTICS, self.diagnostics_callback, node_support.qos(contract.DIAGNOSTICS))
        from rclpy.clock import Clock as RosClock, ClockType
        self.tick_timer = self.create_timer(0.01, self.tick_callback,
                                            clock=RosClock(clock_type=ClockType.STEADY_TIME))

        # walk state
        self._set_model()
        self.k = 0
        self.t_n = 0.0                     # sim time of the step start, normalised
        self.state = initial_state(self.params)
        self.foot_x = 0.0
        self.footprints: list[float] = [0.0]
        self.phase = "waiting"             # waiting, torque, pacing, impulse, done
        self.awaited_ns: Optional[int] = None
        self.deadline = time.monotonic() + self.settings.startup_timeout
        self.swing_result: Optional[tuple[int, float, np.ndarray, float, float]] = None
        self.queue: list[tuple[float, int, Optional[np.ndarray], bool, bool]] = []
        self.pace_origin: Optional[tuple[float, float]] = None
        self.controller_reasons: dict[int, str] = {}
        self.finished = False
        self.succeeded = False
        self.outcome: dict[str, Any] = {}
        self._templates()
        self.publish_status(OK, "waiting", "waiting for the controller"
                            + (f" and {', '.join(self.wait_for)}" if self.wait_for else ""))
        self.get_logger().info(
            f"plant {self.params.plant}, {self.settings.steps} steps, joint_states at "
            f"{self.settings.publish_rate:g} Hz sim time, x0 = {self.params.x0:g} rad/t_n")

    # -- parameters ------------------------------------------------------------------
    def _set_model(self) -> None:
        self.units = Units.of(self.params)
        self.pid = plant_id(self.params.plant)

    def _apply_update(self, values: dict[str, Any]) -> None:
        params = WalkerParams.from_mapping({k: values[k] for k in WALKER_FIELDS})
        settings = RunSettings.from_mapping({k: values[k] for k in RUN_FIELDS})
        self._pending_update = dict(params=params, settings=settings)

    def _take_update(self) -> None:
        if self._pending_update is not None:
            upd, self._pending_update = self._pending_update, None
            self.params, self.settings = upd["params"], upd["settings"]
            self._set_model()
            self.get_logger().info(f"parameters updated from step {self.k}")

    # -- publishing --------------------------------------------------------------------
    def _templates(self) -> None:
        self.js = JointState()
        self.js.name = list(contract.JOINT_NAMES)
        self.clock_msg = Clock()
        leg_colors = (ColorRGBA(r=0.15, g=0.45, b=0.85, a=1.0), ColorRGBA(r=0.9, g=0.45, b=0.1, a=1.0))
        self.leg_colors = leg_colors
        m_ground = Marker(ns="ground", id=0, type=Marker.LINE_LIST, action=Marker.ADD)
        m_ground.scale.x = 0.01
        m_ground.color = ColorRGBA(r=0.3, g=0.3, b=0.3, a=1.0)
        m_ground.pose.orientation.w = 1.0
        m_legs = Marker(ns="legs", id=1, type=Marker.LINE_LIST, action=Marker.ADD)
        m_legs.scale.x = 0.03
        m_legs.pose.orientation.w = 1.0
        m_hip = Marker(ns="hip", id=2, type=Marker.SPHERE, action=Marker.ADD)
        m_hip.scale.x = m_hip.scale.y = m_hip.scale.z = 0.12
        m_hip.color = ColorRGBA(r=0.2, g=0.2, b=0.2, a=1.0)
        m_hip.pose.orientation.w = 1.0
        m_feet = Marker(ns="footprints", id=3, type=Marker.CUBE_LIST, action=Marker.ADD)
        m_feet.scale.x, m_feet.scale.y, m_feet.scale.z = 0.08, 0.04, 0.01
        m_feet.color = ColorRGBA(r=0.1, g=0.6, b=0.2, a=1.0)
        m_feet.pose.orientation.w = 1.0
        self.markers = [m_ground, m_legs, m_hip, m_feet]
        for m in self.markers:
            m.header.frame_id = "world"
            m.frame_locked = False
        m_ground.points = [Point(), Point()]
        m_legs.points = [Point(), Point(), Point(), Point()]
        self._colored_step = -1
        self.marker_array = MarkerArray(markers=self.markers)

    def _pub(self, topic: str, msg) -> None:
        self.pubs[topic].publish(msg)
        self.published[topic] += 1

    def _pub_clock(self, ns: int) -> None:
        node_support.set_stamp(self.clock_msg.clock, ns)
        self._pub(contract.CLOCK, self.clock_msg)

    def _joint_state(self, topic: str, ns: int, state, torque_nm: Optional[float]) -> None:
        js = self.js
        node_support.set_stamp(js.header.stamp, ns)
        pos, vel = self.units.state_si(state)
        # array.array: the generated setters take it as is (a list is checked element-wise)
        js.position, js.velocity = array("d", pos), array("d", vel)
        js.effort = _NO_EFFORT if torque_nm is None else array("d", (0.0, torque_nm))
        self._pub(topic, js)

    def _markers(self, ns: int, state) -> None:
        """The walker in the world frame (kinematics.py); messages reused, mutated in place."""
        l = self.params.leg_length
        th, ga = float(state[0]), float(state[2])
        hx, hz = kinematics.hip(th, self.foot_x, l)
        sx, sz = kinematics.swing_foot(th, ga, self.foot_x, l)
        ground, legs, hip, feet = self.markers
        for m in self.markers:
            node_support.set_stamp(m.header.stamp, ns)
        g0, g1 = ground.points
        g0.x, g1.x = hx - 3.0, hx + 3.0
        p0, p1, p2, p3 = legs.points
        p0.x = self.foot_x
        p1.x, p1.z, p2.x, p2.z = hx, hz, hx, hz
        p3.x, p3.z = sx, sz
        if self._colored_step != self.k:
            stance, swing = self.leg_colors[self.k % 2], self.leg_colors[(self.k + 1) % 2]
            legs.colors = [stance, stance, swing, swing]
            feet.points = [Point(x=x, z=0.005) for x in self.footprints[-FOOTPRINTS:]]
            self._colored_step = self.k
        hip.pose.position.x, hip.pose.position.z = hx, hz
        self._pub(contract.MARKERS, self.marker_array)

    def publish_status(self, level: int, state: str, message: str,
                       extra: Optional[dict[str, Any]] = None) -> None:
        values = [KeyValue(key="state", value=state), KeyValue(key="step", value=str(self.k))]
        for key, val in (extra or {}).items():
            values.append(KeyValue(key=key, value=str(val)))
        arr = DiagnosticArray()
        node_support.set_stamp(arr.header.stamp, self.units.stamp_ns(self.t_n))
        arr.status = [DiagnosticStatus(level=bytes([level]), name=self.get_name(), message=message,
                                       hardware_id="biped_walker", values=values)]
        self._pub(contract.DIAGNOSTICS, arr)

    # -- the walk ----------------------------------------------------------------------
    def _peers_ready(self) -> bool:
        need = len(self.wait_for)
        for topic, pub in self.pubs.items():
            required = need + (1 if topic in (contract.JOINT_STATES, contract.HEEL_STRIKE) else 0)
            if pub.get_subscription_count() < required:
                return False
        for name in self.wait_for:
            for topic in self.pubs:
                if not any(i.node_name == name for i in self.get_subscriptions_info_by_topic(
                        self.resolve_topic_name(topic))):
                    return False
        return self.torque_sub.get_publisher_count() >= 1 and \
            self.impulse_sub.get_publisher_count() >= 1

    def _begin_step(self) -> None:
        """Publish the step-start state A_k and wait for the torque command."""
        self._take_update()
        if self.k >= self.settings.steps:
            # the state after the last impact is not a step start (no step follows, and no
            # command is asked for); it is x_N = (3) of the last heel_strike and impulse
            self.finish(OK, "done", f"walked {self.k} steps")
            return
        ns = self.units.stamp_ns(self.t_n)
        self._pub_clock(ns)
        self._joint_state(contract.JOINT_STATES, ns, self.state, None)
        self._markers(ns, self.state)
        self._await("torque", ns)

    def _await(self, phase: str, ns: int) -> None:
        self.phase = phase
        self.awaited_ns = ns
        self.deadline = time.monotonic() + self.settings.command_timeout

    def torque_callback(self, msg: JointState) -> None:
        if self.finished:
            return
        if self.phase != "torque" or node_support.stamp_ns(msg.header.stamp) != self.awaited_ns:
            self.get_logger().warn(f"ignored a hip torque command stamped "
                                   f"{node_support.stamp_ns(msg.header.stamp)} ns (phase {self.phase})")
            return
        torque = float(msg.effort[0]) if len(msg.effort) == 1 else math.nan
        u = self.units.u_from_torque(torque)
        if not math.isfinite(u):
            why = self.controller_reasons.pop(self.awaited_ns, None)
            self.fall(why or f"the controller sent a non-finite hip torque {torque!r} N m")
            return
        self._swing(u)

    def _swing(self, u: float) -> None:
        """Integrate to the strike, queue the grid samples of the swing, publish or pace them."""
        status, tau, y = integrator.strike(self.pid, self.state, u, self.params.strike_angle,
                                           step=self.settings.integrator_step)
        y = np.asarray(y[:4], dtype=float)
        self.swing_result = (int(status), float(tau), y, u)
        T = self.units.time
        t0 = self.t_n * T
        t1 = (self.t_n + float(tau)) * T
        torque_nm = u * self.units.torque
        events: list[tuple[float, int, bool, bool]] = []   # (t_rel_n, ns, joint, marker)

        def grid(rate: float, joint: bool) -> None:
            if rate <= 0.0:
                return
            j = math.floor(t0 * rate) + 1
            while True:
                ts = j / rate
                if ts >= t1:
                    break
                if ts > t0:
                    events.append((ts / T - self.t_n, int(round(j * 1e9 / rate)), joint, not joint))
                j += 1

        grid(self.settings.publish_rate, True)
        grid(self.settings.marker_rate, False)
        events.sort(key=lambda e: (e[1], not e[2]))
        if events:
            states = integrator.sample(self.pid, self.state, u,
                                       np.array([e[0] for e in events]),
                                       step=self.settings.integrator_step)
        rows = states.tolist() if events else []
        self.queue = [(e[0], e[1], rows[i], e[2], torque_nm) for i, e in enumerate(events)]
        self.queue.reverse()   # pop() from the end
        self.phase = "pacing"
        if self.settings.real_time_factor > 0.0:
            self.pace_origin = (time.monotonic(), t0)
            self.tick_callback()
        else:
            self._flush_queue(None)

    def _flush_queue(self, until_s: Optional[float]) -> None:
        T = self.units.time
        while self.queue:
            t_rel, ns, state, joint, torque_nm = self.queue[-1]
            if until_s is not None and ns * 1e-9 > until_s:
                return
            self.queue.pop()
            if joint:
                self._pub_clock(ns)
                self._joint_state(contract.JOINT_STATES, ns, state, torque_nm)
            else:
                self._markers(ns, state)
        status, tau, y, u = self.swing_result
        if until_s is not None and (self.t_n + tau) * T > until_s:
            return
        self._after_swing()

    def _after_swing(self) -> None:
        status, tau, y, u = self.swing_result
        if status != integrator.STRIKE:
            self.fall(Swing(status, tau, y).reason())
            return
        ns = self.units.stamp_ns(self.t_n + tau)
        self._pub_clock(ns)
        self._joint_state(contract.HEEL_STRIKE, ns, y, u * self.units.torque)
        self._await("impulse", ns)

    def impulse_callback(self, msg: Vector3Stamped) -> None:
        if self.finished:
            return
        if self.phase != "impulse" or node_support.stamp_ns(msg.header.stamp) != self.awaited_ns:
            self.get_logger().warn(f"ignored a heel impulse command stamped "
                                   f"{node_support.stamp_ns(msg.header.stamp)} ns (phase {self.phase})")
            return
        p = self.units.p_from_impulse(float(msg.vector.x))
        if not math.isfinite(p):
            self.fall(f"impulse law gave a non-finite impulse p={p!r}")
            return
        status, tau, y, u = self.swing_result
        nxt = impact(y, p, self.params)
        if not np.all(np.isfinite(nxt)):
            self.fall("the impact map gave a non-finite state")
            return
        self._summary(tau, u, p)
        self.foot_x = kinematics.next_stance_foot(float(y[0]), float(y[2]), self.foot_x,
                                                  self.params.leg_length)
        self.footprints = (self.footprints + [self.foot_x])[-FOOTPRINTS:]
        self.k += 1
        self.t_n += tau
        self.state = nxt
        self._begin_step()

    def _summary(self, tau: float, u: float, p: float) -> None:
        T = self.units.time
        s = self.state
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=",".join(contract.SUMMARY_FIELDS),
                                              size=len(contract.SUMMARY_FIELDS), stride=len(contract.SUMMARY_FIELDS))]
        msg.data = [float(self.k), self.t_n * T, s[1] / T, s[3] / T, tau * T,
                    u * self.units.torque, p * self.units.impulse, float(s[0]), float(s[2])]
        self._pub(contract.STEP_SUMMARY, msg)

    def diagnostics_callback(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == self.get_name():
                continue
            vals = {kv.key: kv.value for kv in st.values}
            if st.level == bytes([ERROR]) and "stamp_ns" in vals:
                self.controller_reasons[int(vals["stamp_ns"])] = st.message
            elif vals.get("state") == "stopped" and not self.finished:
                self.stop(f"{st.name} stopped ({st.message})")      # e.g. SIGTERM to it

    def tick_callback(self) -> None:
        if self.finished:
            return
        now = time.monotonic()
        if self.phase == "waiting":
            if self._peers_ready():
                self.get_logger().info("controller" + (f" and {', '.join(self.wait_for)}"
                                                       if self.wait_for else "")
                                       + " matched: walking")
                self.publish_status(OK, "walking", f"walking {self.settings.steps} steps")
                self._begin_step()
            elif now > self.deadline:
                self.finish(ERROR, "timeout", f"no controller (publishing {contract.HIP_TORQUE_CMD} and "
                            f"{contract.HEEL_IMPULSE_CMD}"
                            + (f") or no {', '.join(self.wait_for)}" if self.wait_for else ")")
                            + f" within startup_timeout={self.settings.startup_timeout:g} s")
        elif self.phase == "pacing" and self.pace_origin is not None:
            w0, s0 = self.pace_origin
            self._flush_queue(s0 + (now - w0) * self.settings.real_time_factor)
        elif self.phase in ("torque", "impulse") and now > self.deadline:
            what = contract.HIP_TORQUE_CMD if self.phase == "torque" else contract.HEEL_IMPULSE_CMD
            self.finish(ERROR, "timeout", f"step {self.k}: no {what} within command_timeout="
                        f"{self.settings.command_timeout:g} s (the controller died or never came)")

    # -- ending ------------------------------------------------------------------------
    def fall(self, reason: str) -> None:
        self.finish(ERROR, "fell", f"step {self.k}: {reason}")

    def stop(self, why: str) -> None:
        """End the run early (SIGINT, SIGTERM, a peer gone): final status, then finished."""
        if not self.finished:
            self.finish(WARN, "stopped", f"step {self.k}: {why}")

    def finish(self, level: int, state: str, message: str) -> None:
        if self.finished:
            return
        self.phase = "done"
        self.queue = []
        fell = state == "fell"
        self.published[contract.DIAGNOSTICS] += 1      # the final status counts itself
        counts = dict(self.published)
        self.published[contract.DIAGNOSTICS] -= 1
        self.outcome = dict(state=state, message=message, steps_walked=self.k, fell=fell,
                            fall_step=self.k if fell else None,
                            fall_reason=message if fell else None, published=counts)
        extra = {"steps_walked": self.k, "reason": message}
        extra.update({f"published {t}": n for t, n in counts.items()})
        self.publish_status(level, state, message, extra)
        self.finished = True
        self.succeeded = state == "done"
        log = self.get_logger().info if state == "done" else self.get_logger().error
        log(message)

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait until every reliable subscriber acknowledged what was published."""
        from rclpy.duration import Duration
        ok = True
        for topic, pub in self.pubs.items():
            if contract.topic(topic).reliability == "reliable":
                ok &= bool(pub.wait_for_all_acked(Duration(seconds=timeout)))
        return ok


def main(args=None) -> int:
    """Console script ``biped-sim`` (``ros2 run biped_walker biped-sim --ros-args ...``)."""
    return node_support.run_node(lambda ctx: SimulatorNode(context=ctx), args, "biped-sim")


def entry() -> None:
    raise SystemExit(main())


if __name__ == "__main__":
    entry()
