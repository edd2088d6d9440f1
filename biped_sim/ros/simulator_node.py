"""The simulator node: a thin ROS 2 adapter around the hybrid walker (:mod:`biped_sim.model.hybrid`).

Per step ``k`` (lockstep with a controller, see ``msg_configs/topics.yaml``):

1. publish the step-start state ``A_k`` on ``joint_states`` (and ``/clock``, markers) and wait
   for ``hip_torque_cmd`` stamped with the same sim time;
2. integrate the swing phase of the selected plant ((7), (25) or (1)) with that constant
   torque to heel strike ``2 theta + beta = 0``, located exactly
   (:func:`biped_sim.model.integrator.integrate_to_guard`), publishing ``joint_states`` on the
   global sim-time grid ``t = j / publish_rate`` and ``walker_markers`` on the ``marker_rate``
   grid (:func:`biped_sim.model.grid.swing_grid`);
3. publish the pre-impact state on ``heel_strike`` and wait for ``heel_impulse_cmd``;
4. apply the impact map (2)-(5) with that impulse, publish ``step_summary``, go to 1.

The sequence itself (phases, step count, sim time, state, footprints, impact, outcome) is the
pure :class:`biped_sim.model.sequencer.StepSequencer`; this node declares the parameters,
builds and publishes the messages, paces the swing samples against wall time and watches the
timeouts. The same parameters give the same message contents on every run (the stamps are
sim time).
A fall, a missing command (``command_timeout``) or a stop ends the run with a final
``diagnostics`` status naming the step and the reason, and the count published per topic.
"""
from __future__ import annotations

import math
import time
from typing import Any, Optional

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Int64MultiArray, MultiArrayDimension

from biped_sim.bag import contract
from biped_sim.model.hybrid import StepInfeasible, warm_up
from biped_sim.model.params import RunSettings, WalkerParams, specs
from biped_sim.model.sequencer import Phase, Sample, StepRecord, StepSequencer
from biped_sim.model.units import Units
from biped_sim.ros import node_support
from biped_sim.ros.ack_window import MIN_TIMEOUT_S as ACK_MIN_TIMEOUT_S, WINDOWED, AckWindow, parse_ack
from biped_sim.ros.bundle import BUNDLED, Bundle
from biped_sim.ros.discovery import missing_peers_message
from biped_sim.ros.cdr_patch import ClockBytes, JointStateBytes
from biped_sim.ros.markers import WalkerMarkers
from biped_sim.ros.relay import ForeignWriters, PublicRelay, RelayOwner

#: the RunSettings fields (the simulator declares all of them, besides contract.SIMULATOR_FIELDS)
RUN_FIELDS = tuple(s["name"] for s in specs(RunSettings))
#: every table field the simulator declares as a ROS parameter
DECLARED_FIELDS = contract.SIMULATOR_FIELDS + RUN_FIELDS
#: the topics the simulator publishes
PUBLISHED = (contract.JOINT_STATES, contract.CLOCK, contract.HEEL_STRIKE, contract.STEP_SUMMARY,
             contract.MARKERS, contract.DIAGNOSTICS)
#: the published topics with a public copy for foreign readers (:mod:`biped_sim.ros.relay`)
RELAYED = contract.relayed_topics(contract.SIMULATOR_NODE)
#: the walk's own writers: the bundles for the recorder, the heel strikes for our controller
#: (on the hidden name), the statuses (the step starts for our controller: step_start_pub)
OWN = (contract.RECORD_BUNDLE, contract.HEEL_STRIKE, contract.DIAGNOSTICS)

OK, WARN, ERROR = 0, 1, 2          # DiagnosticStatus levels (bytes on the wire)
#: wall seconds a peer may be late before the simulator warns (once per step)
LATE_S = 1.0


class SimulatorNode(RelayOwner, Node):
    """Integrates the plant, locates heel strike, applies the impact map; publishes sim time.

    Parameters (ROS): the plant-side fields of :class:`~biped_sim.model.params.WalkerParams`
    (``contract.SIMULATOR_FIELDS``) and every field of
    :class:`~biped_sim.model.params.RunSettings`, with descriptors from the table, plus
    ``wait_for`` (node names, e.g. ``[biped_recorder]``, that must subscribe to every published
    topic before step 0). Live updates are validated and apply from the next step.

    With ``biped_recorder`` in ``wait_for`` the walk follows the recorder's acknowledgement
    window (:class:`~biped_sim.ros.ack_window.AckWindow`): it pauses while the recorder is
    ``depth / 2`` behind on a stream (the bundles of ``_biped/record``, each command) and ends (timeout) when the recorder has not
    acknowledged for ``command_timeout``. No other reader can slow or stop it.
    """

    def __init__(self, *, context=None, parameter_overrides=None, name: str = contract.SIMULATOR_NODE):
        super().__init__(name, context=context, parameter_overrides=parameter_overrides or [])
        self._warn = self.get_logger().warn     # a publish over SLOW_PUBLISH_S (hot path)
        values = node_support.declare_table(self, DECLARED_FIELDS)
        params = node_support.table_values({k: values[k] for k in contract.SIMULATOR_FIELDS})
        try:
            settings = RunSettings.from_mapping({k: values[k] for k in RUN_FIELDS})
            self.seq = StepSequencer(params, settings)
        except ValueError as exc:
            raise node_support.ParamError(str(exc)) from None
        warm_up(params)        # the walk's compiled code (if any), before the graph sees us ready
        self.wait_for = [n for n in (self.declare_parameter("wait_for", [""]).value or []) if n]
        node_support.live_update_validator(self, DECLARED_FIELDS, self._apply_update)

        # the walk's own writers (hidden names; the public relay below)
        self.pubs = {t: self.create_publisher(node_support.msg_class(contract.topic(t).type),
                                              contract.own_name(t), node_support.qos(t),
                                              event_callbacks=node_support.NO_PUB_EVENTS) for t in OWN}
        self.published = {t: 0 for t in PUBLISHED}
        self.bundle = Bundle()
        # the step starts again, for our controller only (not counted: not recorded)
        self.step_start_pub = self.create_publisher(
            JointState, contract.STEP_START, node_support.qos(contract.STEP_START),
            event_callbacks=node_support.NO_PUB_EVENTS)
        self.window: Optional[AckWindow] = None
        if contract.RECORDER_NODE in self.wait_for:
            self.window = AckWindow({t: contract.topic(t).window for t in WINDOWED},
                                    max(settings.command_timeout, ACK_MIN_TIMEOUT_S))
            self.ack_sub = self.create_subscription(
                Int64MultiArray, contract.RECORDER_ACK, self.ack_callback,
                node_support.qos(contract.RECORDER_ACK), event_callbacks=node_support.NO_SUB_EVENTS)
        self.echo = node_support.ParameterEcho(self)
        self.flush_timeout = 5.0
        self.publish_error: Optional[str] = None
        self._late_warned = -1
        self.window_pauses = 0          # times the walk paused for the recorder
        # the commands on both names: our controller's own copy (hidden) and the public one (a
        # foreign controller's, and our controller's relayed copy: dropped as a copy)
        self.copies = contract.Copies()
        self.command_subs = [self.create_subscription(
            cls, name, callback, node_support.qos(t), event_callbacks=node_support.NO_SUB_EVENTS)
            for t, cls, callback in ((contract.HIP_TORQUE_CMD, JointState, self.torque_callback),
                                     (contract.HEEL_IMPULSE_CMD, Vector3Stamped, self.impulse_callback))
            for name in dict.fromkeys((contract.own_name(t), t))]
        # a foreign controller's hip torques, on the public name
        self.foreign_commands = ForeignWriters(self, next(
            s for s in self.command_subs
            if s.topic_name == self.resolve_topic_name(contract.HIP_TORQUE_CMD)))
        self.diag_sub = self.create_subscription(
            DiagnosticArray, contract.DIAGNOSTICS, self.diagnostics_callback, node_support.qos(contract.DIAGNOSTICS), event_callbacks=node_support.NO_SUB_EVENTS)
        self.tick_timer = self.create_timer(0.01, self.tick_callback,
                                            clock=RosClock(clock_type=ClockType.STEADY_TIME))

        self.deadline = time.monotonic() + settings.startup_timeout    # wall time, s
        self.pace_origin: Optional[tuple[float, float]] = None          # (wall s, sim s)
        self.controller_reasons: dict[int, str] = {}                    # stamp ns -> why
        self.finished = False
        self.succeeded = False
        self.outcome: dict[str, Any] = {}
        # joint_states, heel_strike and /clock as CDR bytes patched per sample (cdr_patch)
        self.js_bytes = JointStateBytes(contract.JOINT_NAMES)
        self.clock_bytes = ClockBytes()
        self.clock_ns = 0
        self.walker_markers = WalkerMarkers()
        # last of what can fail: a failure above leaves no relay participant or thread behind
        self.relay = PublicRelay(self, RELAYED, rate=settings.relay_rate,
                                 limited=[t for t in contract.SAMPLE_STREAMS if t in RELAYED])
        self.publish_status(OK, "waiting", "waiting for the controller"
                            + (f" and {', '.join(self.wait_for)}" if self.wait_for else ""))
        self.echo.all(values, self._publish_failed)
        self.get_logger().info(
            f"plant {params.plant}, {settings.steps} steps, joint_states at "
            f"{settings.publish_rate:g} Hz sim time, x0 = {params.x0:g} rad/t_n")

    # -- the sequence's state, for the composition roots --------------------------------
    @property
    def k(self) -> int:
        """Steps walked so far (the index of the current step)."""
        return self.seq.k

    @property
    def t_n(self) -> float:
        """Normalised sim time of the current step start."""
        return self.seq.t_n

    @property
    def units(self) -> Units:
        return self.seq.units

    @property
    def phase(self) -> Phase:
        return self.seq.phase

    @property
    def markers(self) -> list:
        """The ``walker_markers`` messages (one MarkerArray's markers, updated in place)."""
        return self.walker_markers.markers

    # -- parameters ------------------------------------------------------------------
    def _apply_update(self, values: dict[str, Any]) -> None:
        params = WalkerParams.from_mapping({k: values[k] for k in contract.SIMULATOR_FIELDS})
        warm_up(params)        # a kernel this update needs first: 0.4-0.7 s, once
        settings = RunSettings.from_mapping({k: values[k] for k in RUN_FIELDS})
        self.seq.request_update(params, settings)
        changed = {k: v for k, v in values.items() if v != self.get_parameter(k).value}
        if changed:
            self.echo.changed(changed, self.seq.stamp_ns(self.seq.t_n), self._publish_failed)
        if self.relay is not None and settings.relay_rate != self.relay.rate:
            self.relay.set_rate(settings.relay_rate)        # at once, not from the next step

    # -- publishing --------------------------------------------------------------------
    def _pub(self, topic: str, msg) -> None:
        """Publish ``topic``. A bundled one (``msg`` is CDR bytes) goes into the recorder's
        bundle (the bundle first, when it is full), and to the public relay only once the bundle
        that holds it is sent, so that no controller, ours or a foreign one, can answer a
        question the recorder has not got first; the heel strike then goes to our controller
        on its own writer. Another topic goes out on the walk's own writer at once."""
        self.published[topic] += 1
        if topic in BUNDLED:
            self._send_bundle(self.bundle.add(topic, msg, time.time_ns()))
            if topic in self.pubs:          # the heel strike, for our controller
                self._ask(self.pubs[topic], msg, topic)
            return
        node_support.publish_or_report(self.pubs[topic], msg, self._publish_failed, self._warn)
        if topic in RELAYED:
            self.relay.offer(topic, msg)

    def _ask(self, pub, msg, topic: str) -> None:
        """Send our controller a question (a step start, a heel strike) once the recorder has
        it: the open bundle first, so the bag never logs the answer before the question. The
        question (a message of ``topic``) is the bundle's last record, and the public relay
        sends it whatever its rate, for a foreign controller."""
        self._send_bundle(self.bundle.take(), question=topic)
        node_support.publish_or_report(pub, msg, self._publish_failed, self._warn)

    def flush_bundle(self) -> None:
        """Send the bundle of what was published since the last one (nothing if empty)."""
        self._send_bundle(self.bundle.take())

    def _send_bundle(self, data: Optional[bytes], question: Optional[str] = None) -> None:
        """Send a bundle to the recorder, then its messages' public copies to the relay (its
        last record a ``question``: :meth:`_ask`)."""
        if data is None:
            return
        if node_support.publish_or_report(self.pubs[contract.RECORD_BUNDLE], data,
                                          self._publish_failed, self._warn) and self.window is not None:
            self.window.count(contract.RECORD_BUNDLE)
        self.relay.offer_bundle(data, question)

    def _publish_failed(self, why: str) -> None:
        """A publish failed (never expected with keep_last writers): the run ends with the reason."""
        self.get_logger().error(why)
        if self.publish_error is None:
            self.publish_error = why
            if not self.finished:
                self.finish(ERROR, "error", f"step {self.seq.k}: {why}")

    def _pub_clock(self, ns: int) -> None:
        self.clock_ns = max(self.clock_ns, ns)
        self._pub(contract.CLOCK, self.clock_bytes.encode(ns))

    def _joint_state(self, topic: str, ns: int, state, torque_nm: Optional[float]) -> bytes:
        pos, vel = self.seq.units.state_si(state)
        data = self.js_bytes.encode(ns, pos, vel, None if torque_nm is None else (0.0, torque_nm))
        self._pub(topic, data)
        return data

    def _markers(self, ns: int, state) -> None:
        seq = self.seq
        self._pub(contract.MARKERS, self.walker_markers.update(
            ns, state, k=seq.k, foot_x=seq.foot_x, foot_world=seq.foot_world,
            footprints=seq.footprints, leg_length=seq.params.leg_length, slope=seq.ground))

    def _summary(self, record: StepRecord) -> None:
        msg = Float64MultiArray()
        n = len(contract.SUMMARY_FIELDS)
        msg.layout.dim = [MultiArrayDimension(label=",".join(contract.SUMMARY_FIELDS), size=n, stride=n)]
        msg.data = record.summary(self.seq.units, self.seq.params)
        self._pub(contract.STEP_SUMMARY, serialize_message(msg))     # bytes: also relayed

    def publish_status(self, level: int, state: str, message: str,
                       extra: Optional[dict[str, Any]] = None) -> None:
        values = [KeyValue(key="state", value=state), KeyValue(key="step", value=str(self.seq.k))]
        for key, val in (extra or {}).items():
            values.append(KeyValue(key=key, value=str(val)))
        self.flush_bundle()                 # a status follows what it reports on
        arr = DiagnosticArray()
        # sim time: the latest /clock published (a status never goes back in time)
        node_support.set_stamp(arr.header.stamp, max(self.clock_ns, self.seq.stamp_ns(self.seq.t_n)))
        arr.status = [DiagnosticStatus(level=bytes([level]), name=self.get_name(), message=message,
                                       hardware_id="biped_walker", values=values)]
        self._pub(contract.DIAGNOSTICS, arr)

    # -- the walk ----------------------------------------------------------------------
    def _peers_ready(self) -> bool:
        """Before step 0: a controller (every node publishing both command topics) subscribes to
        heel_strike and to the step starts (``_biped/step_start``, or joint_states), every ``wait_for`` node to every published topic, and each
        publisher has matched every compatible subscription the graph shows (a foreign reader
        counts too, so it cannot stand in for one of ours), and, with a recorder to wait for,
        an acknowledgement has come that says the recorder hears every publisher
        (:mod:`~biped_sim.ros.ack_window`: each side's graph shows only its half of a match;
        CI lost step 0's acknowledgements while the recorder's writer had not yet matched)."""
        commanders = self._commanders()
        if not commanders:
            return False
        if self.window is not None and not self.window.hearing:
            return False
        if not all(node_support.matched_by(self, pub, ()) for pub in (*self.pubs.values(), self.step_start_pub)):
            return False
        # each reads a relayed topic on the walk's own copy (the recorder, our controller) or on
        # the public one (the Foxglove bridge, a foreign controller); a public writer is not
        # held to every reader the graph shows (a foreign one must not hold step 0). A
        # controller takes its step starts from _biped/step_start (ours) or joint_states.
        needs = {t: set(self.wait_for) | (commanders if t == contract.HEEL_STRIKE else set())
                 for t in PUBLISHED}
        return all(self._subscribed(name, self._writers(topic))
                   for topic, names in needs.items() for name in names) and \
            all(self._subscribed(name, [self.step_start_pub, *self._writers(contract.JOINT_STATES)])
                for name in commanders)

    def _subscribed(self, name: str, writers) -> bool:
        """Node ``name`` subscribes to one of ``writers``, and that writer has matched a reader."""
        return any(name in node_support.subscriber_names(self, pub.topic_name)
                   and pub.get_subscription_count() >= 1 for pub in writers)

    def _writers(self, topic: str) -> list:
        """Every writer that carries ``topic``: the bundles (a bundled topic), the walk's own,
        and, for a relayed topic, the public one."""
        writers = [self.pubs[contract.RECORD_BUNDLE]] if topic in BUNDLED else []
        if topic in self.pubs:
            writers.append(self.pubs[topic])
        if topic in RELAYED:
            writers.append(self.relay.pubs[topic])
        return writers

    def _commanders(self) -> set[str]:
        """The nodes publishing both commands, on the walk's own names or the public ones (a
        foreign controller), but not a relay of one of the former."""
        own = self._publishing_nodes(contract.own_name(contract.HIP_TORQUE_CMD)) & \
            self._publishing_nodes(contract.own_name(contract.HEEL_IMPULSE_CMD))
        public = self._publishing_nodes(contract.HIP_TORQUE_CMD) & \
            self._publishing_nodes(contract.HEEL_IMPULSE_CMD)
        return own | (public - contract.RELAY_NODES - {node_support.UNKNOWN_NODE}
                      - {contract.relay_node(n) for n in own})

    def _publishing_nodes(self, topic: str) -> set[str]:
        return {i.node_name for i in self.get_publishers_info_by_topic(self.resolve_topic_name(topic))}

    def _begin_step(self) -> None:
        """Publish the step-start state A_k and wait for the torque command."""
        seq = self.seq
        if seq.take_update():
            self.get_logger().info(f"parameters updated from step {seq.k}")
        if seq.walked_all:
            # the state after the last impact is not a step start (no step follows, and no
            # command is asked for); it is x_N = (3) of the last heel_strike and impulse
            self.finish(OK, "done", f"walked {seq.k} steps")
            return
        ns = seq.start_step()            # the state in the step's frame, then published
        self.relay.refresh()             # who reads the public copies, for this step
        self.relay.prompt = self.foreign_commands.refresh()
        self._pub_clock(ns)
        self._markers(ns, seq.state)
        # the step start last, right before the question: the bundle's last record (_ask)
        data = self._joint_state(contract.JOINT_STATES, ns, seq.state, None)
        self._ask(self.step_start_pub, data, contract.JOINT_STATES)
        self._restart_deadline()

    def _restart_deadline(self) -> None:
        self.deadline = time.monotonic() + self.seq.settings.command_timeout

    def _accepts(self, phase: Phase, what: str, stamp: Time) -> bool:
        """The command ``what`` stamped ``stamp`` is the one awaited (else a warning)."""
        ns = node_support.stamp_ns(stamp)
        if self.seq.accepts(phase, ns):
            return True
        self.get_logger().warn(f"ignored a {what} command stamped {ns} ns (phase {self.seq.phase})")
        return False

    def _received(self, topic: str, stamp: Time) -> bool:
        """Count a command for the acknowledgement window; False for a second copy of a
        stamp (dropped: :class:`~biped_sim.bag.contract.Copies`)."""
        if not self.copies.first(topic, node_support.stamp_ns(stamp)):
            return False
        if self.window is not None:
            self.window.count(topic)
        return True

    def torque_callback(self, msg: JointState) -> None:
        if not self._received(contract.HIP_TORQUE_CMD, msg.header.stamp):
            return
        if self.finished or not self._accepts(Phase.TORQUE, "hip torque", msg.header.stamp):
            return
        torque = float(msg.effort[0]) if len(msg.effort) == 1 else math.nan
        u = self.seq.units.u_from_torque(torque)
        if not math.isfinite(u):
            why = self.controller_reasons.pop(self.seq.awaited_ns, None)
            self.fall(why or f"the controller sent a non-finite hip torque {torque!r} N m")
            return
        self.seq.start_swing(u)
        if self.seq.settings.real_time_factor > 0.0:
            self.pace_origin = (time.monotonic(), self.seq.step_start_s)
            self.tick_callback()
        else:
            self._flush_queue(None)

    def _publish_sample(self, sample: Sample, torque_nm: float) -> None:
        if sample.joint:
            self._pub_clock(sample.ns)
            self._joint_state(contract.JOINT_STATES, sample.ns, sample.state, torque_nm)
        else:
            self._markers(sample.ns, sample.state)

    def _flush_queue(self, until_s: Optional[float]) -> None:
        """Publish the swing samples due by sim time ``until_s`` [s] (None: all), then the
        heel strike once it is due."""
        seq = self.seq
        torque_nm = seq.swing.u * seq.units.torque
        while self._room() and (sample := seq.next_sample(until_s)) is not None:
            self._publish_sample(sample, torque_nm)
        if not self.finished and seq.phase == Phase.PACING and self._room() and seq.swing_due(until_s):
            self._after_swing()
        self.flush_bundle()                 # the burst's samples (paced: this tick's)

    def _room(self) -> bool:
        """The recorder's window has room (always, without a recorder to wait for)."""
        if self.window is None or self.window.open():
            if self.window is not None:
                self.window.blocked_since = None
            return True
        if self.window.blocked_since is None:
            self.window.blocked_since = time.monotonic()
            self.window_pauses += 1
        return False

    def ack_callback(self, msg: Int64MultiArray) -> None:
        """``recorder_ack``: the recorder's counts; resume a paused swing, or stop if it closed."""
        if self.window is None:
            return
        ack = parse_ack(msg)
        self.window.ack(ack, time.monotonic())
        if self.finished:
            return
        unknown = sorted(set(self.window.windows) - set(ack.counts))
        if unknown:                         # its counts would never open the window
            self.finish(ERROR, "error", f"{contract.RECORDER_NODE} acknowledges "
                        f"{', '.join(sorted(ack.counts)) or 'nothing'}, not {', '.join(unknown)}: "
                        "a recorder of another version of the stack; run the same version on every host")
            return
        if ack.closed and self.seq.phase != Phase.WAITING:
            self.stop(f"{contract.RECORDER_NODE} closed its bag")
        elif self.seq.phase == Phase.PACING and self.window.blocked_since is not None \
                and self.seq.settings.real_time_factor <= 0.0:
            self._flush_queue(None)

    def _after_swing(self) -> None:
        seq = self.seq
        ns = seq.end_swing()
        if ns is None:
            self.fall(seq.swing.reason())
            return
        self._pub_clock(ns)
        self._joint_state(contract.HEEL_STRIKE, ns, seq.swing.strike, seq.swing.u * seq.units.torque)
        self._restart_deadline()

    def impulse_callback(self, msg: Vector3Stamped) -> None:
        if not self._received(contract.HEEL_IMPULSE_CMD, msg.header.stamp):
            return
        if self.finished or not self._accepts(Phase.IMPULSE, "heel impulse", msg.header.stamp):
            return
        try:
            record = self.seq.impact(self.seq.units.p_from_impulse(float(msg.vector.x)))
        except StepInfeasible as exc:
            self.fall(str(exc))
            return
        self._summary(record)
        self.seq.advance(record)
        self._begin_step()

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
        phase = self.seq.phase
        if phase == Phase.WAITING:
            self._wait_for_peers(now)
        elif phase == Phase.PACING and self.pace_origin is not None:
            w0, s0 = self.pace_origin
            self._flush_queue(s0 + (now - w0) * self.seq.settings.real_time_factor)
        elif phase in (Phase.TORQUE, Phase.IMPULSE) and now > self.deadline:
            what = contract.HIP_TORQUE_CMD if phase == Phase.TORQUE else contract.HEEL_IMPULSE_CMD
            self.finish(ERROR, "timeout", f"step {self.seq.k}: no {what} from "
                        f"{contract.CONTROLLER_NODE} within command_timeout="
                        f"{self.seq.settings.command_timeout:g} s (the controller died, stalled or "
                        "cannot be reached)")
        self._warn_if_late(now, phase)
        if not self.finished and self.window is not None and self.window.stale(now):
            self.flush_timeout = 0.5            # nobody left to deliver the rest to
            self.finish(ERROR, "timeout", f"step {self.seq.k}: no acknowledgement from "
                        f"{contract.RECORDER_NODE} within {self.window.timeout:g} s "
                        f"(command_timeout, at least {ACK_MIN_TIMEOUT_S:g} s) with "
                        f"{self.window.outstanding()} outstanding (bundles, commands; the "
                        "recorder died, stalled or cannot be reached)")

    def _warn_if_late(self, now: float, phase: Phase) -> None:
        """A peer late by more than LATE_S (shorter than the timeout): say so once per step."""
        if self.finished or self._late_warned == self.seq.k:
            return
        settings = self.seq.settings
        late_cmd = phase in (Phase.TORQUE, Phase.IMPULSE) and \
            now > self.deadline - settings.command_timeout + LATE_S
        blocked = self.window.blocked_since if self.window is not None else None
        if late_cmd:
            what = contract.HIP_TORQUE_CMD if phase == Phase.TORQUE else contract.HEEL_IMPULSE_CMD
            self.get_logger().warn(f"step {self.seq.k}: waiting for {what} for {LATE_S:g} s "
                                   f"(the run ends after command_timeout={settings.command_timeout:g} s)")
        elif blocked is not None and now - blocked > LATE_S:
            self.get_logger().warn(f"step {self.seq.k}: paused {LATE_S:g} s for {contract.RECORDER_NODE} "
                                   f"(outstanding {self.window.outstanding()})")
        else:
            return
        self._late_warned = self.seq.k

    def _wait_for_peers(self, now: float) -> None:
        """Before step 0: start walking once the peers are matched, or time out."""
        peers = f" and {', '.join(self.wait_for)}" if self.wait_for else ""
        if self._peers_ready():
            self.get_logger().info(f"controller{peers} matched: walking")
            if self.window is not None:
                self.window.start(now)
            self.publish_status(OK, "walking", f"walking {self.seq.settings.steps} steps")
            self._begin_step()
        elif now > self.deadline:
            self.finish(ERROR, "timeout", missing_peers_message(
                self._missing_peers(), self.seq.settings.startup_timeout,
                node_support.env_domain_id()))

    def _missing_peers(self) -> list[str]:
        """Who the start waits for, named with what they must do."""
        missing = []
        if not self._commanders():
            missing.append(f"{contract.CONTROLLER_NODE} (publishing {contract.HIP_TORQUE_CMD} and "
                           f"{contract.HEEL_IMPULSE_CMD})")
        for name in self.wait_for:
            subscribed = all(any(name in node_support.subscriber_names(self, p.topic_name)
                                 for p in self._writers(t)) for t in PUBLISHED)
            if not subscribed:
                missing.append(f"{name} (subscribing to every topic of this node)")
        if self.window is not None and not self.window.hearing:
            missing.append(f"{contract.RECORDER_NODE} (acknowledging on {contract.RECORDER_ACK} "
                           "that it hears every topic it records)")
        return missing or ["controller subscribing to joint_states (or _biped/step_start) and heel_strike"]

    # -- ending ------------------------------------------------------------------------
    def fall(self, reason: str) -> None:
        self.finish(ERROR, "fell", f"step {self.seq.k}: {reason}")

    def stop(self, why: str) -> None:
        """End the run early (SIGINT, SIGTERM, a peer gone): final status, then finished."""
        if not self.finished:
            self.finish(WARN, "stopped", f"step {self.seq.k}: {why}")

    def finish(self, level: int, state: str, message: str) -> None:
        if self.finished:
            return
        self.finished = True
        self.published[contract.DIAGNOSTICS] += 1      # the final status counts itself
        counts = dict(self.published, **{contract.WALKER_PARAMETERS: self.echo.published})
        self.published[contract.DIAGNOSTICS] -= 1
        self.outcome = dict(self.seq.finish(state, message), published=counts)
        extra = {"steps_walked": self.seq.k, "reason": message, "recorder_pauses": self.window_pauses,
                 **self.relay_stats()}
        extra.update({f"published {t}": n for t, n in counts.items()})
        self.publish_status(level, state, message, extra)
        self.succeeded = state == "done"
        log = self.get_logger().info if state == "done" else self.get_logger().error
        log(message)

    def flushed(self) -> bool:
        """After the end: everything reached the recorder (it closed its bag), or, without one
        to wait for, every reliable subscriber acknowledged (a foreign reader that never does
        costs ``flush_timeout``, no more)."""
        if self.window is not None:
            return self.window.closed or (self.window.all_taken() and not self._recorder_listening())
        return node_support.wait_acked(self.pubs.values(), 0.0)

    def _recorder_listening(self) -> bool:
        return contract.RECORDER_NODE in node_support.subscriber_names(self, contract.DIAGNOSTICS)


def main(args=None) -> int:
    """Console script ``biped-sim`` (``ros2 run biped_walker biped-sim --ros-args ...``)."""
    return node_support.run_node(lambda ctx: SimulatorNode(context=ctx), args, "biped-sim")


def entry() -> None:
    # not os._exit after shutdown (tried, 0.5 s faster): a node's DDS participant may still be
    # alive then, and a peer writing into its shared-memory port hung (Fast DDS 2.14)
    raise SystemExit(main())


if __name__ == "__main__":
    entry()
