"""The live view: every topic of the contract from the ROS graph to Foxglove, on foxglove-sdk.

``biped-foxglove [--host H] [--port P]`` (and ``biped-walk run --foxglove [HOST:]PORT``) runs
the node ``biped_foxglove``: one raw subscription per recorded topic of
``msg_configs/topics.yaml`` (reliable keep_last at the contract's depth: a reader that never
blocks a writer), each forwarded unchanged, as the CDR bytes the middleware delivered, to a
Foxglove WebSocket server (foxglove-sdk, protocol ``foxglove.sdk.v1``) on a channel with the
``ros2msg`` schema the bags carry (:func:`biped_sim.bag.schema.schema_text`), so Foxglove
decodes it as it decodes a bag. Nothing is re-encoded.

- **Time**: the server has the Time capability; every ``/clock`` message is broadcast as the
  server time and stamps what follows (``log_time``), so Foxglove's timeline is sim time, live
  as in a replayed bag.
- **The hip frame**: the walk publishes no TF (no tf2 wheels), so the bridge adds a channel of
  its own, ``/walker_frames`` (``foxglove.FrameTransform`` world -> hip, the hip marker's
  position and stamp, on every forwarded ``walker_markers``), which the live layout's 3D panel
  follows.
- **Parameters**: the Parameters capability shows what the simulator and the controller say
  they run with (their ``walker_parameters`` events) as ``/<node>.<name>``; a change in
  Foxglove's parameter panel is sent to that node's ``set_parameters`` service, i.e. through
  the same validation as ``ros2 param set``: refused with the reason (a status message in
  Foxglove; the value stays) or applied from the next step.
- **Slow or dead browsers** never reach the walk: the SDK queues at most ``--backlog`` messages
  per client and drops the oldest (a client that fills its control queue is disconnected);
  this node's ROS callbacks only hand bytes over.

Default bind 127.0.0.1 (``--host 0.0.0.0`` exposes the walk to the network).
"""
from __future__ import annotations

import math
import struct
import sys
import threading
import time
from typing import Any, Optional

from rclpy.node import Node
from rclpy.parameter import Parameter as RosParameter, parameter_value_to_python
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import SetParameters

from biped_sim.bag import contract
from biped_sim.bag.schema import schema_text
from biped_sim.ros import node_support

DEFAULT_HOST, DEFAULT_PORT = contract.FOXGLOVE_HOST, contract.FOXGLOVE_PORT
#: messages queued per client before the oldest is dropped (the SDK's default is 1024: one
#: step's joint_states at 100 Hz can be 400; a live view should not drop in a burst)
BACKLOG = 16384
#: the topics whose rate follows the walk's speed (thousands per second unpaced): the live
#: view forwards each at most MAX_RATE_HZ per wall second (a screen shows 60 frames); the
#: per-step topics (heel_strike, step_summary, commands, diagnostics, parameters) all pass.
#: Measured (scripts/bench_foxglove.py, 1000 unpaced steps, one client on the same 2-core
#: machine): forwarding all 145,000 messages kept 61-75 % of the walk rate; dropping the extra
#: ones in the subscription callback 58-92 % (the executor's per-message callback cost, on the
#: walk's own executor in one process). They are therefore polled: subscriptions of depth 1,
#: best effort, that the executor never waits on, taken by a timer at MAX_RATE_HZ (the middleware
#: keeps the newest sample; the executor sees 100 timer calls a second, not every message)
THROTTLED = contract.SAMPLE_STREAMS
MAX_RATE_HZ = 100.0
#: wall seconds a parameter change from Foxglove may wait for the node's reply
SET_TIMEOUT_S = 5.0
CLOCK, CLOCK_BE = struct.Struct("<iI"), struct.Struct(">iI")
#: wall seconds the server's stop may wait for its clients to close
STOP_TIMEOUT_S = 2.0


class FoxgloveBridge(Node):
    """The bridge node (see the module docstring). ``port`` 0 picks a free port
    (:attr:`port` says which)."""

    def __init__(self, *, context=None, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 backlog: int = BACKLOG, max_rate: float = MAX_RATE_HZ,
                 name: str = contract.FOXGLOVE_NODE):
        import foxglove
        super().__init__(name, context=context)
        #: the high-rate topics are forwarded at most max_rate times per wall second each
        self.min_gap = 1.0 / max_rate if max_rate > 0 else 0.0
        self.throttled = {self.resolve_topic_name(t) for t in THROTTLED} if self.min_gap else set()
        #: topic -> a subscription the executor does not wait on (polled by _poll)
        self.polled: dict[str, Any] = {}
        self.fg = foxglove.Context()
        self.sim_ns: Optional[int] = None
        self.forwarded: dict[str, int] = {}
        #: "/node.name" -> (value, ROS type of the value) as the nodes last said
        self.values: dict[str, Any] = {}
        self._lock = threading.Lock()
        self.channels = {}
        for t in contract.recorded_topics():
            topic = self.resolve_topic_name(t.name)
            schema = foxglove.Schema(name=t.type, encoding="ros2msg",
                                     data=schema_text(t.type).encode("utf-8"))
            self.channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="cdr",
                                                    context=self.fg)
            self.forwarded[topic] = 0
            if topic in self.throttled:
                self.polled[topic] = self._polled_subscription(t)
            else:
                self.create_subscription(node_support.msg_class(t.type), t.name,
                                         self._forwarder(topic), node_support.qos(t.name), raw=True, event_callbacks=node_support.NO_SUB_EVENTS)
        from foxglove.channels import FrameTransformChannel
        self.frames = FrameTransformChannel(contract.FOXGLOVE_FRAMES, context=self.fg)
        self.markers_topic = self.resolve_topic_name(contract.MARKERS)
        if self.polled:                       # wall time, whatever use_sim_time says
            from rclpy.clock import Clock, ClockType
            self.create_timer(self.min_gap, self._poll, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_subscription(ParameterEvent, contract.WALKER_PARAMETERS, self._on_parameter_event,
                                 node_support.qos(contract.WALKER_PARAMETERS), event_callbacks=node_support.NO_SUB_EVENTS)
        self.setters = {n: self.create_client(SetParameters, f"/{n}/set_parameters")
                        for n in (contract.SIMULATOR_NODE, contract.CONTROLLER_NODE)}
        self.server = foxglove.start_server(
            name="biped_walker", host=host, port=port, context=self.fg,
            capabilities=[foxglove.Capability.Time, foxglove.Capability.Parameters],
            server_listener=_listener(self), supported_encodings=["cdr"],
            message_backlog_size=backlog)
        self.port = self.server.port
        self.finished = False
        self.get_logger().info(f"Foxglove WebSocket server on ws://{host}:{self.port} "
                               "(open it in Foxglove: Open connection > Foxglove WebSocket)")

    # -- ROS -> Foxglove ----------------------------------------------------------------
    def _forwarder(self, topic: str):
        def forward(data: bytes) -> None:     # one argument: rclpy counts them
            self._forward(topic, data)
        return forward

    def _polled_subscription(self, t) -> Any:
        """A raw subscription of depth 1, best effort (it matches the reliable writers and
        never acknowledges), taken out of the node's list so that no executor waits on it."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        qos = node_support.qos(t.name, depth=1)
        qos = QoSProfile(history=qos.history, depth=1, durability=qos.durability,
                         reliability=ReliabilityPolicy.BEST_EFFORT)
        sub = self.create_subscription(node_support.msg_class(t.type), t.name, _never, qos, raw=True, event_callbacks=node_support.NO_SUB_EVENTS)
        self._subscriptions.remove(sub)    # rclpy's executors wait on node._subscriptions only
        return sub

    def _poll(self) -> None:
        """Forward the newest sample of each polled topic, if one came since the last call."""
        for topic, sub in self.polled.items():
            newest = None
            with sub.handle:
                while (got := sub.handle.take_message(sub.msg_type, True)) is not None:
                    newest = got[0]
            if newest is not None:
                self._forward(topic, newest)

    def destroy_node(self) -> None:
        for sub in self.polled.values():
            sub.destroy()
        self.polled.clear()
        super().destroy_node()

    def _forward(self, topic: str, data: bytes) -> None:
        if topic == "/clock":
            # rosgraph_msgs/Clock in CDR: a 4-byte encapsulation header, then int32 sec and
            # uint32 nanosec (little-endian header 0x0001): read in place, no deserialisation
            big = data[1] == 0
            sec, nsec = CLOCK.unpack_from(data, 4) if not big else CLOCK_BE.unpack_from(data, 4)
            self.sim_ns = sec * 1_000_000_000 + nsec
            self.server.broadcast_time(self.sim_ns)
        log_time = self.sim_ns if self.sim_ns is not None else time.time_ns()
        self.channels[topic].log(data, log_time=log_time)
        self.forwarded[topic] += 1
        if topic == self.markers_topic:
            self.frames.log(hip_transform(data), log_time=log_time)

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        """A node's walker_parameters event: the cache and the subscribed clients."""
        node = event.node if event.node.startswith("/") else "/" + event.node
        changed = []
        with self._lock:
            for p in list(event.new_parameters) + list(event.changed_parameters):
                value = parameter_value_to_python(p.value)
                self.values[f"{node}.{p.name}"] = value
                changed.append((f"{node}.{p.name}", value))
        params = [_fg_parameter(n, v) for n, v in changed]
        if params:
            self.server.publish_parameter_values(params)

    # -- Foxglove -> ROS ----------------------------------------------------------------
    def get(self, names: list[str]) -> list:
        with self._lock:
            items = list(self.values.items())
        return [_fg_parameter(n, v) for n, v in items if not names or n in names]

    def set(self, parameters: list) -> list:
        """Each change through the node's set_parameters service; what is true afterwards."""
        out = []
        for p in parameters:
            node, _, name = p.name.lstrip("/").partition(".")
            why = self._set_one(node, name, p.get_value())
            if why:
                self.server.publish_status(f"{p.name}: refused: {why}", _status_error(), None)
            with self._lock:
                value = self.values.get(p.name)
            out.append(_fg_parameter(p.name, value))
        return out

    def _set_one(self, node: str, name: str, value: Any) -> Optional[str]:
        """None when the node took it, else the reason."""
        client = self.setters.get(node)
        if client is None:
            return (f"no node {node!r} here; accepted: /{contract.SIMULATOR_NODE}.<name>, "
                    f"/{contract.CONTROLLER_NODE}.<name>")
        with self._lock:
            old = self.values.get(f"/{node}.{name}")
        if isinstance(old, int) and not isinstance(old, bool) and isinstance(value, float) \
                and value.is_integer():
            value = int(value)                 # Foxglove's numbers are doubles
        done = threading.Event()
        future = client.call_async(SetParameters.Request(
            parameters=[RosParameter(name, value=value).to_parameter_msg()]))
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(SET_TIMEOUT_S):
            return f"{node} did not answer within {SET_TIMEOUT_S:g} s"
        result = future.result().results[0]
        if not result.successful:
            return result.reason
        with self._lock:                        # its walker_parameters event says so too
            self.values[f"/{node}.{name}"] = value
        return None

    def stop(self, reason: str = "") -> None:
        """Stop serving, bounded: the SDK's ``stop`` waits for every client to close, and a
        client that stopped reading never does (measured: the run hung in it after its last
        step). After :data:`STOP_TIMEOUT_S` the server is left to the process exit."""
        if self.finished:
            return
        self.finished = True
        t = threading.Thread(target=self.server.stop, name="foxglove-stop", daemon=True)
        t.start()
        t.join(STOP_TIMEOUT_S)
        if t.is_alive():
            self.get_logger().warn(f"a Foxglove client did not close within {STOP_TIMEOUT_S:g} s "
                                   "(it stopped reading?): not waiting for it")

    def flushed(self) -> bool:
        return True

    flush_timeout = 0.0


def hip_transform(markers_cdr: bytes):
    """``foxglove.FrameTransform`` world -> hip of a ``walker_markers`` message: the ``hip``
    marker's position, its stamp, no rotation (the hip is a point mass)."""
    from foxglove.messages import FrameTransform, Quaternion, Timestamp, Vector3
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray
    arr = deserialize_message(markers_cdr, MarkerArray)
    hip = next(m for m in arr.markers if m.ns == "hip")
    p, st = hip.pose.position, hip.header.stamp
    return FrameTransform(timestamp=Timestamp(sec=st.sec, nsec=st.nanosec),
                          parent_frame_id=contract.WORLD_FRAME, child_frame_id=contract.HIP_FRAME,
                          translation=Vector3(x=p.x, y=p.y, z=p.z),
                          rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def _never(_msg) -> None:
    """The callback of a polled subscription: never called (no executor waits on it)."""


def _fg_parameter(name: str, value: Any):
    import foxglove
    if isinstance(value, bool) or value is None or isinstance(value, (float, str, list)):
        return foxglove.Parameter(name, value=value)
    if isinstance(value, int):
        return foxglove.Parameter(name, value=float(value))
    return foxglove.Parameter(name, value=str(value))


def _status_error():
    import foxglove
    return foxglove.StatusLevel.Error


def _listener(bridge: FoxgloveBridge):
    """A foxglove.ServerListener (its other callbacks keep the SDK's defaults): parameters
    through the bridge (SDK threads call these)."""
    from foxglove import ServerListener

    class Listener(_ParameterListener, ServerListener):
        pass
    return Listener(bridge)


class _ParameterListener:
    def __init__(self, bridge: FoxgloveBridge):
        self.bridge = bridge

    def on_get_parameters(self, client, param_names, request_id=None):
        return self.bridge.get(list(param_names))

    def on_set_parameters(self, client, parameters, request_id=None):
        return self.bridge.set(list(parameters))


def _ranged(kind: type, low: float, high: float, accepted: str):
    """An argparse type: ``kind(text)`` finite and in [low, high], else one line naming
    ``accepted`` (exit 2). (app/cliutil.number is the CLI's; the ros layer cannot import it.)"""
    import argparse
    import math

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and low <= value <= high):
            raise argparse.ArgumentTypeError(f"{text!r} is not accepted: {accepted}")
        return value
    return parse


_port = _ranged(int, 0, 65535, "a port in 0..65535 (0: a free one)")
_rate = _ranged(float, 0.0, math.inf, "a rate in Hz >= 0 (0: every message)")
_positive_int = _ranged(int, 1, math.inf, "a whole number >= 1")


def main(args=None) -> int:
    """Console script ``biped-foxglove [--host H] [--port P] [--ros-args ...]``: bridge until
    SIGINT/SIGTERM (exit 128 + n)."""
    def make(ctx):
        try:
            return FoxgloveBridge(context=ctx, host=opts.host, port=opts.port, backlog=opts.backlog,
                                  max_rate=opts.max_rate)
        except (RuntimeError, OSError) as exc:          # the port taken, a bad address
            raise node_support.ParamError(f"cannot serve on {opts.host}:{opts.port}: {exc}") from None
    parser = node_support.node_cli("biped-foxglove", "Foxglove WebSocket live view of the "
                                   "biped_walker topics (foxglove-sdk)")
    parser.add_argument("--host", default=DEFAULT_HOST, help="bind address (default 127.0.0.1)")
    parser.usage = ("biped-foxglove [--host H] [--port P] [--max-rate HZ] [--backlog N] "
                    "[--discovery {localhost,subnet}] [--ros-args ...]")
    parser.add_argument("--port", type=_port, default=DEFAULT_PORT,
                        help="WebSocket port (default 8765; 0: a free one, logged)")
    parser.add_argument("--max-rate", type=_rate, default=MAX_RATE_HZ,
                        help=f"joint_states, /clock and walker_markers each forwarded at most this "
                        f"often per wall second (default {MAX_RATE_HZ:g}; 0: every message)")
    parser.add_argument("--backlog", type=_positive_int, default=BACKLOG,
                        help=f"messages queued per client before the oldest is dropped "
                        f"(default {BACKLOG})")
    ours, _ = node_support.split_ros_args(sys.argv if args is None else args)
    opts, _rest = parser.parse_known_args(ours)
    return node_support.run_node(make, args, "biped-foxglove", parser=parser)


if __name__ == "__main__":
    raise SystemExit(main())
