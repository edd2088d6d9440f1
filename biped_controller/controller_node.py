"""The controller node: a thin ROS 2 adapter around :mod:`biped_controller.laws`.

It sees what a real controller would see: ``joint_states`` and ``heel_strike`` events.
The measured start state of a step is the ``joint_states`` message stamped with the last
heel strike's stamp (the post-impact state; for step 0, the first message received): a
swing sample still queued from before the strike is older and is not taken for it. It answers

- a step start with ``hip_torque_cmd``: the constant hip torque ``u`` of the selected law
  (``paper`` = (11)-(12) as printed, ``measured``, or ``exact``, which holds its own copy of
  the plant model: the ``plant`` and ``integrator_step`` parameters),
- a heel strike with ``heel_impulse_cmd``: ``p = a (theta_dot^-)^2 + c`` (6),

each stamped with the stamp of the message it answers. A law that cannot give a torque
(:class:`~biped_sim.model.hybrid.StepInfeasible`) is reported on ``diagnostics`` with the reason
and answered with a NaN torque, which the simulator reports as the fall.
"""
from __future__ import annotations

import math
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from biped_controller import laws
from biped_sim.bag import contract
from biped_sim.model.hybrid import StepInfeasible
from biped_sim.model.units import Units
from biped_sim.ros import node_support

#: Every table field the controller declares as a ROS parameter: the laws' gains and the model
#: it holds for them (``contract.CONTROLLER_FIELDS``), and the integrator step of that model.
FIELDS = contract.CONTROLLER_FIELDS + ("integrator_step",)


class ControllerNode(Node):
    """Hip torque (12) per step and heel impulse (6) per strike, from measured states."""

    def __init__(self, *, context=None, parameter_overrides=None, name: str = contract.CONTROLLER_NODE):
        super().__init__(name, context=context, parameter_overrides=parameter_overrides or [])
        values = node_support.declare_table(self, FIELDS)
        self._configure(values)
        node_support.live_update_validator(self, FIELDS, self._configure)
        self.torque_pub = self.create_publisher(JointState, contract.HIP_TORQUE_CMD, node_support.qos(contract.HIP_TORQUE_CMD))
        self.impulse_pub = self.create_publisher(Vector3Stamped, contract.HEEL_IMPULSE_CMD,
                                                 node_support.qos(contract.HEEL_IMPULSE_CMD))
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, node_support.qos(contract.DIAGNOSTICS))
        self.diag_sub = self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS,
                                                 self.diagnostics_callback, node_support.qos(contract.DIAGNOSTICS))
        # ``wait_for`` (e.g. [biped_recorder]): listen to the simulator only once those nodes'
        # subscriptions are matched by our publishers (the writer side), so that over DDS no
        # command is sent before a recorder can receive it; the simulator in turn waits for
        # these subscriptions before step 0.
        self.wait_for = [n for n in (self.declare_parameter("wait_for", [""]).value or []) if n]
        self.joint_sub = self.strike_sub = None
        if self.wait_for:
            self._ready_timer = self.create_timer(0.01, self._listen_when_ready,
                                                  clock=RosClock(clock_type=ClockType.STEADY_TIME))
        else:
            self._listen()
        self.torque_cmd = JointState(name=["hip"])
        self.impulse_cmd = Vector3Stamped()
        self.impulse_cmd.header.frame_id = "trailing_leg"
        self.expect_step_start = True
        self.steps_commanded = 0
        self.published = {contract.HIP_TORQUE_CMD: 0, contract.HEEL_IMPULSE_CMD: 0, contract.DIAGNOSTICS: 0}
        self.impulses_commanded = 0
        self.strike_ns = None
        self.finished = False
        self.succeeded = True
        self._saw_simulator = False
        self.get_logger().info(f"torque law {self.params.torque_law} on the "
                               f"{self.params.plant} model, a = {self.params.impulse_gain_a:g}, "
                               f"c = {self.params.impulse_offset_c:g}")

    def _listen(self) -> None:
        self.joint_sub = self.create_subscription(JointState, contract.JOINT_STATES,
                                                  self.joint_states_callback, node_support.qos(contract.JOINT_STATES))
        self.strike_sub = self.create_subscription(JointState, contract.HEEL_STRIKE,
                                                   self.heel_strike_callback, node_support.qos(contract.HEEL_STRIKE))

    def _listen_when_ready(self) -> None:
        n = 1 + len(self.wait_for)                 # the simulator and the wait_for nodes
        if all(p.get_subscription_count() >= n for p in (self.torque_pub, self.impulse_pub)):
            self._ready_timer.cancel()
            self.get_logger().debug(f"publishers matched by {', '.join(self.wait_for)}: listening")
            self._listen()

    def _configure(self, values: dict[str, Any]) -> None:
        self.params = node_support.table_values({k: values[k] for k in contract.CONTROLLER_FIELDS})
        self.step = float(values["integrator_step"])
        self.units = Units.of(self.params)
        law = laws.torque_law(self.params.torque_law)
        if self.params.torque_law == "exact":
            self.law = lambda s, prm: laws.exact_torque(s, prm, step=self.step)
        else:
            self.law = law

    # -- callbacks ---------------------------------------------------------------------
    def joint_states_callback(self, msg: JointState) -> None:
        if not self.expect_step_start or self.finished:
            return
        ns = node_support.stamp_ns(msg.header.stamp)
        if self.strike_ns is not None and ns != self.strike_ns:
            return
        self.expect_step_start = False
        self._saw_simulator = True
        state = self.units.state_model(msg.position, msg.velocity)
        try:
            u = float(self.law(state, self.params))
            if not math.isfinite(u):
                raise StepInfeasible(f"gave a non-finite torque u={u!r}")
        except StepInfeasible as exc:
            reason = f"torque law {self.params.torque_law}: {exc}"
            self.get_logger().error(reason)
            self._report(reason, ns)
            u = math.nan
        self.torque_cmd.header.stamp = msg.header.stamp
        self.torque_cmd.effort = [u * self.units.torque]
        self.torque_pub.publish(self.torque_cmd)
        self.steps_commanded += 1
        self.published[contract.HIP_TORQUE_CMD] += 1

    def heel_strike_callback(self, msg: JointState) -> None:
        theta_dot_minus = float(msg.velocity[0]) * self.units.time
        p = laws.impulse(theta_dot_minus, self.params)                  # (6)
        self.impulse_cmd.header.stamp = msg.header.stamp
        self.impulse_cmd.vector.x = p * self.units.impulse
        self.impulse_pub.publish(self.impulse_cmd)
        self.impulses_commanded += 1
        self.published[contract.HEEL_IMPULSE_CMD] += 1
        self.strike_ns = node_support.stamp_ns(msg.header.stamp)
        self.expect_step_start = True

    def diagnostics_callback(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == contract.SIMULATOR_NODE and any(kv.key == "state" and kv.value in contract.FINAL_STATES
                                                   for kv in st.values):
                self.finish("done", "the simulator finished")

    def _report(self, reason: str, ns: int) -> None:
        arr = DiagnosticArray()
        node_support.set_stamp(arr.header.stamp, ns)
        arr.status = [DiagnosticStatus(level=DiagnosticStatus.ERROR, name=self.get_name(),
                                       message=reason, hardware_id="biped_walker",
                                       values=[KeyValue(key="stamp_ns", value=str(ns))])]
        self.diag_pub.publish(arr)
        self.published[contract.DIAGNOSTICS] += 1

    # -- ending ------------------------------------------------------------------------
    def stop(self, why: str) -> None:
        self.finish("stopped", why)

    def finish(self, state: str, message: str) -> None:
        """Final status with the count published per topic (a recorder waits for it)."""
        if self.finished:
            return
        self.finished = True
        self.published[contract.DIAGNOSTICS] += 1          # the final status counts itself
        arr = DiagnosticArray()
        values = [KeyValue(key="state", value=state)]
        values += [KeyValue(key=f"published {t}", value=str(n)) for t, n in self.published.items()]
        arr.status = [DiagnosticStatus(level=DiagnosticStatus.OK, name=self.get_name(),
                                       message=message, hardware_id="biped_walker", values=values)]
        self.diag_pub.publish(arr)

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait (one deadline, :func:`~biped_sim.ros.node_support.wait_acked`) until every
        subscriber acknowledged what was published."""
        return node_support.wait_acked((self.torque_pub, self.impulse_pub, self.diag_pub), timeout)

    def peer_gone(self) -> bool:
        """The simulator was seen and no longer publishes (it died): time to end."""
        return self._saw_simulator and self.joint_sub is not None and \
            self.joint_sub.get_publisher_count() == 0


def main(args=None) -> int:
    """Console script ``biped-controller`` (``ros2 run``-style, accepts ``--ros-args``)."""
    return node_support.run_node(lambda ctx: ControllerNode(context=ctx), args, "biped-controller")


def entry() -> None:
    raise SystemExit(main())


if __name__ == "__main__":
    entry()
