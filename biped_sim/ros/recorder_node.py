"""The recorder node: every topic of the contract into one MCAP file, the way rosbag2 does.

The recorder is not spun by an executor: :meth:`drain` takes every waiting message
(serialized CDR, with its ``MessageInfo``) from each subscription directly, sorts the batch
by receive time and writes it; the entrypoint calls it between spins, a standalone recorder
in its own loop. (rclpy's EventsExecutor cannot deliver ``MessageInfo`` to a callback; this
way receive and source times are exact, and the subscriptions' keep_all history holds a burst.)

Serialized CDR bytes go to :class:`biped_sim.bag.writer.BagWriter` with
``log_time`` = receive time and ``publish_time`` = the publisher's source time; each channel
carries the publisher's offered QoS and ``topic_type_hash`` (from the graph, at the first
message). The run's parameters are a metadata record ``biped_walker/parameters``; how the
run ended (and the counts the simulator published against the counts recorded) is the
record ``biped_walker/run``.

The bag is finalized on every exit path: the simulator's final status (after the recorded
counts caught up with the published ones, or a drain timeout), a simulator that disappears,
SIGINT/SIGTERM (through :meth:`close`), an exception (the entrypoint's ``finally``).
"""
from __future__ import annotations

import argparse
import heapq
import sys
import time
from typing import Any, Optional

from rclpy.duration import Duration
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rcl_interfaces.msg import ParameterEvent
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray, Int64MultiArray, MultiArrayDimension

from biped_sim.bag import contract
from biped_sim.bag.format import BagError
from biped_sim.bag.qos import qos_profiles_yaml
from biped_sim.bag.writer import BagWriter, check_bag_path
from biped_sim.model.params import RunSettings, specs
from biped_sim.model.params_file import read_params_file, split_values
from biped_sim.ros import node_support
from biped_sim.ros.ack_window import WINDOWED, ack_labels
from biped_sim.ros.bundle import BUNDLED, BundleError, records
from biped_sim.ros.discovery import missing_peers_message
from biped_sim.ros.recorded_parameters import RecordedParameters

_DEFAULTS = {s["name"]: s["default"] for s in specs(RunSettings)}


def _never_called(_msg) -> None:  # pragma: no cover - messages are taken by drain()
    raise AssertionError("the recorder is not spun by an executor")


#: wall seconds a message waits before it is written, so that the bag is in log-time order
#: across topics (a message may become takeable a little after a later one on another topic)
HOLDBACK_NS = 100_000_000
#: wall seconds between two acknowledgements when nothing new was taken
ACK_PERIOD_S = 0.5
#: what the recorder acknowledges (the simulator's window, see ack_window)
ACKED = WINDOWED
#: the topics the recorder subscribes to: the recorded ones it reads one by one, and the
#: simulator's bundles (which carry the bundled ones)
SUBSCRIBED = tuple(t.name for t in contract.recorded_topics() if not t.bundled) + (contract.RECORD_BUNDLE,)
#: the controller's commands: read on both names, the first copy of a stamp stored
COMMANDS = contract.relayed_topics(contract.CONTROLLER_NODE)


def silence_timeout_for(command_timeout: float) -> float:
    """The recorder's own bound on a silent simulator, mid-walk: twice the nodes'
    command_timeout (the simulator ends a stall itself after one)."""
    return 2 * float(command_timeout)


class RecorderNode(Node):
    """Records the contract's topics to ``path``; acknowledges what it took on ``_biped/recorder_ack``.

    ``parameters`` (the composition root's or a params file's) are a fallback and extra keys
    (mode, domain, command): the bag's ``biped_walker/parameters`` record holds what the
    simulator and the controller say they run with (``walker_parameters``).
    ``startup_timeout``: wall seconds to wait for the simulator and the controller;
    ``silence_timeout``: wall seconds without a message from them, mid-walk, after which the
    recording ends (the simulator ends a stall itself after its command_timeout, this is the
    recorder's own bound when the simulator died or cannot be reached); ``drain_timeout``:
    wall seconds after the simulator's final status to wait for the controller's final status
    and the last messages (then the bag is closed with a note saying what is missing);
    ``overwrite``: replace an existing file at ``path`` (else BagError).
    """

    def __init__(self, path: str, *, context=None, parameters: Optional[dict[str, Any]] = None,
                 compression: str = "zstd", drain_timeout: float = 2.0,
                 startup_timeout: float = _DEFAULTS["startup_timeout"],
                 silence_timeout: float = silence_timeout_for(_DEFAULTS["command_timeout"]),
                 name: str = contract.RECORDER_NODE, parameter_overrides=None,
                 overwrite: bool = False):
        super().__init__(name, context=context, parameter_overrides=parameter_overrides or [])
        self._warn = self.get_logger().warn     # every acknowledgement (hot path)
        self.writer = BagWriter(path, compression=compression, overwrite=overwrite,
                                custom_data={"recorded_by": "biped_walker recorder_node"})
        self.path = path
        self.params = RecordedParameters(parameters or {})
        self.channels: dict[str, int] = {}
        self.counts: dict[str, int] = {t.name: 0 for t in contract.recorded_topics()}
        # Two phases, so nothing the controller publishes is missed over DDS: the controller's
        # topics first; the simulator's once the controller's publishers are matched. The
        # simulator waits for this node on its own topics (its ``wait_for``) before step 0.
        self.subs = []
        self.copies = contract.Copies()
        rec = [contract.topic(t) for t in SUBSCRIBED]
        self.bundles = 0                       # taken, for the acknowledgements
        self.bad_bundles = 0
        first = [t for t in rec if t.publishers == (contract.CONTROLLER_NODE,)]
        self._later = [t for t in rec if t not in first]
        for t in first:
            self._subscribe(t)
        self.ack_pub = self.create_publisher(Int64MultiArray, contract.RECORDER_ACK,
                                             node_support.qos(contract.RECORDER_ACK), event_callbacks=node_support.NO_PUB_EVENTS)
        self._ack = Int64MultiArray()
        labels = ack_labels(ACKED)
        self._ack.layout.dim = [MultiArrayDimension(label=",".join(labels), size=len(labels),
                                                    stride=len(labels))]
        #: every publisher of every recorded topic matched (latched; ack_window's ``hearing``)
        self.hearing = False
        self._last_ack = 0.0
        self._held: list = []                  # heap of (recv, seq, src, topic, data)
        self._seq = 0
        self._last_written = 0
        self.out_of_order = 0
        self._last_drain = 0.0
        self.started = time.monotonic()
        self.last_message: Optional[float] = None
        self.startup_timeout = float(startup_timeout)
        self.silence_timeout = float(silence_timeout)
        self.final: Optional[dict[str, str]] = None
        self.final_at: Optional[float] = None
        self.drain_timeout = drain_timeout
        self.saw_simulator = False
        self.end_note: Optional[str] = None
        self.closed = False
        self._closing = False
        #: why the bag could not be written (disk full, I/O error): the recording ends with it
        self.write_error: Optional[str] = None
        self.finished = False
        self.succeeded = False
        self.steps_recorded = 0
        self.peer_finals: dict[str, dict[str, str]] = {}   # the controller's final status
        self.expect_controller = True
        self.sim_s = 0.0

    def _subscribe(self, t) -> None:
        # a command on its hidden copy (_biped/..., our controller's) and its public name (a
        # foreign controller's; our controller's relayed copy of a stamp already taken is
        # dropped in _take); any other topic on its own name (the bundles, the statuses)
        names = (contract.own_name(t.name), t.name) if t.name in COMMANDS else (contract.own_name(t.name),)
        for name in names:
            self.subs.append((t.name, self.create_subscription(
                node_support.msg_class(t.type), name, _never_called,
                node_support.qos(t.name, keep_all=True),
                raw=True, event_callbacks=node_support.NO_SUB_EVENTS)))

    def _has_publishers(self, topic: str) -> bool:
        """A writer of ``topic`` is matched on the walk's own name, or, for a command, a
        foreign controller's on the public one (:func:`node_support.hears_command_writer`)."""
        own, *public = self._subs_of(topic)
        if not public:
            return own.get_publisher_count() > 0
        return node_support.hears_command_writer(self, own, public[0])

    def _our_controller(self) -> bool:
        """Our controller's own copies of the commands are matched (a foreign controller
        publishes the public names only, and sends no final status to wait for)."""
        return any(self._subs_of(t)[0].get_publisher_count() > 0 for t in COMMANDS)

    def _subs_of(self, topic: str) -> list:
        """The subscriptions of ``topic``: the walk's own name first, then the public one."""
        return [sub for t, sub in self.subs if t == topic]

    # -- taking, acknowledging, writing ------------------------------------------------
    def drain(self, min_interval: float = 0.0) -> int:
        """Take every waiting message, acknowledge, write what is older than the holdback;
        returns how many were taken (0 if called too soon)."""
        if self._later and all(self._has_publishers(t) for t, _ in self.subs):
            for t in self._later:
                self._subscribe(t)
            self._later = []
            self.get_logger().debug("the controller's publishers matched: recording every topic")
        now = time.monotonic()
        if not self.hearing and self._hears_everyone():
            self.hearing = True
            self.expect_controller = self._our_controller()
            self._acknowledge(now)              # the simulator's start waits for this one
        elif not self.expect_controller and self.final is None and self._our_controller():
            self.expect_controller = True       # ours matched late: wait for it after all
        if self.closed or now - self._last_drain < min_interval:
            return 0
        self._last_drain = now
        taken = 0
        for topic, sub in self.subs:
            with sub.handle:
                take = sub.handle.take_message
                while (r := take(sub.msg_type, True)) is not None:
                    data, info = r
                    self._take(topic, data, info["received_timestamp"], info["source_timestamp"])
                    taken += 1
        if taken:
            self.last_message = now
        if taken or now - self._last_ack > ACK_PERIOD_S:
            self._acknowledge(now)
        self._write_held(time.time_ns() - HOLDBACK_NS)
        if self.write_error and not self._closing:
            self.close(self.write_error)
        return taken

    def _hears_everyone(self) -> bool:
        """Every topic subscribed, each subscription has matched every compatible publisher
        the graph shows, at least one, and the simulator on each topic it publishes."""
        if self._later:
            return False
        for topic, sub in self.subs:
            pubs = contract.topic(topic).publishers
            needed = [contract.SIMULATOR_NODE] if contract.SIMULATOR_NODE in pubs else []
            if not self._has_publishers(topic) or not node_support.hears(self, sub, needed):
                return False
        # the public writers whose QoS and type hash the bag's bundled channels take (_channel)
        return all(self._bundled_writers(t) for t in BUNDLED)

    def _bundled_writers(self, topic: str) -> list:
        """The simulator's public writer of a bundled topic (its relay's: the bytes the bundles
        carry, with that writer's QoS and type hash), not any other node's on the name."""
        relay = contract.relay_node(contract.SIMULATOR_NODE)
        return [i for i in self.get_publishers_info_by_topic(self.resolve_topic_name(topic))
                if i.node_name == relay]

    def _acknowledge(self, now: float, closed: bool = False) -> None:
        self._ack.data = [self.bundles if t == contract.RECORD_BUNDLE else self.counts[t] for t in ACKED] + \
            [int(closed), int(self.hearing)]
        node_support.publish_or_report(self.ack_pub, self._ack, self._warn, self._warn)
        self._last_ack = now

    def _take(self, topic: str, data, recv: int, src: int) -> None:
        if topic == contract.RECORD_BUNDLE:
            self._take_bundle(data, recv)
            return
        if topic in COMMANDS and not self.copies.first(topic, contract.Copies.key(data)):
            return                          # the second copy of a command (contract.Copies)
        recv = int(recv) if recv else time.time_ns()
        src = int(src) if src else recv
        data = bytes(data)
        heapq.heappush(self._held, (recv, self._seq, src, topic, data))
        self._seq += 1
        self.counts[topic] += 1
        if topic != contract.WALKER_PARAMETERS:
            self.saw_simulator = True
        if topic == contract.STEP_SUMMARY:
            self.steps_recorded += 1
            d = deserialize_message(data, Float64MultiArray).data
            self.sim_s = float(d[1] + d[4])          # t_start + tau of the step, s
        elif topic == contract.DIAGNOSTICS:
            self._diagnostics(deserialize_message(data, DiagnosticArray))
        elif topic == contract.WALKER_PARAMETERS:
            self.params.take(deserialize_message(data, ParameterEvent))
            if self.params.complete(self.expect_controller) and not self.params.written:
                self._write_parameters()

    def _take_bundle(self, data, recv: int) -> None:
        """The simulator's bundle (:mod:`biped_sim.ros.bundle`): each record under its topic,
        received when the bundle was, published at its own source time."""
        self.bundles += 1
        recv = int(recv) if recv else time.time_ns()
        try:
            for topic, payload, src in records(data):
                self._take(topic, payload, recv, src)
        except BundleError as exc:           # never from our simulator: counted, in the run record
            self.bad_bundles += 1
            self._warn(f"dropped the rest of a {contract.RECORD_BUNDLE} message: {exc}")

    def _diagnostics(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            vals = {kv.key: kv.value for kv in st.values}
            if vals.get("state") not in contract.FINAL_STATES:
                continue
            if st.name == contract.SIMULATOR_NODE:
                self.final = dict(vals, message=st.message)
                self.final_at = time.monotonic()
            elif st.name == contract.CONTROLLER_NODE:
                self.peer_finals[st.name] = vals

    def _write_held(self, until_ns: Optional[int]) -> None:
        held, due = self._held, []
        while held and (until_ns is None or held[0][0] <= until_ns):
            recv, _, src, topic, data = heapq.heappop(held)
            if recv < self._last_written:
                # taken later than the holdback (a loaded machine): its log time is raised
                # to the last one written, so the bag stays in log-time order (counted)
                self.out_of_order += 1
                recv = self._last_written
            self._last_written = recv
            due.append((topic, data, recv, src))
        if due and self.write_error is None:
            self._io(self._write_all, due)

    def _write_all(self, due: list) -> None:
        """Write ``(topic, data, log ns, publish ns)`` in order (one :meth:`_io`: a failure
        stops the batch and the recording). What a failure leaves unwritten goes back to the
        hold-back heap, as if it had not been due yet."""
        write, channel = self.writer.write, self._channel
        for i, (topic, data, recv, src) in enumerate(due):
            try:
                write(channel(topic), data, recv, src)
            except BaseException:
                for topic_, data_, recv_, src_ in due[i:]:
                    heapq.heappush(self._held, (recv_, self._seq, src_, topic_, data_))
                    self._seq += 1
                raise

    def _io(self, write, *args) -> None:
        """One write to the bag; a failure (BagError: ENOSPC, EIO, ...) ends the recording
        with its reason, once (:meth:`drain` closes), instead of a traceback."""
        try:
            write(*args)
        except BagError as exc:
            if self.write_error is None:
                self.write_error = str(exc)
                self.get_logger().error(self.write_error)

    def _write_parameters(self) -> None:
        record, mismatch = self.params.record()
        for line in mismatch:
            self.get_logger().warn(line)
        self._io(self.writer.add_metadata, contract.PARAMETERS_RECORD,
                 contract.encode_parameters(record))
        self.params.written = True

    def _channel(self, topic: str) -> int:
        ch = self.channels.get(topic)
        if ch is None:
            t = contract.topic(topic)
            # the offered QoS of the walk's own writer, else of the public one (a bundled
            # topic's: the relay's; a foreign controller's)
            infos = self._bundled_writers(topic) if topic in BUNDLED else \
                self.get_publishers_info_by_topic(self.resolve_topic_name(contract.own_name(topic))) \
                or self.get_publishers_info_by_topic(self.resolve_topic_name(topic))
            profiles = [node_support.qos_dict(i.qos_profile) for i in infos] or [node_support.qos_dict(node_support.qos(topic))]
            type_hash = str(infos[0].topic_type_hash) if infos else ""
            ch = self.writer.add_topic(self.resolve_topic_name(topic), t.type,
                                       offered_qos_profiles=qos_profiles_yaml(profiles),
                                       type_hash=type_hash)
            self.channels[topic] = ch
        return ch

    # -- ending ------------------------------------------------------------------------
    def published_counts(self) -> dict[str, int]:
        """What the simulator and the controller say they published (their final statuses)."""
        if not self.final:
            return {}
        pre = "published "
        out: dict[str, int] = {}
        for vals in [self.final] + list(self.peer_finals.values()):
            for k, v in vals.items():
                if k.startswith(pre):
                    out[k[len(pre):]] = out.get(k[len(pre):], 0) + int(v)
        return out

    def caught_up(self) -> bool:
        """Every message the simulator and the controller published is recorded."""
        if not self.final or (self.expect_controller and contract.CONTROLLER_NODE not in self.peer_finals):
            return False
        pub = self.published_counts()
        return all(self.counts.get(t, 0) >= n for t, n in pub.items())

    def simulator_gone(self) -> bool:
        return self.saw_simulator and self.count_publishers(contract.RECORD_BUNDLE) == 0

    def poll(self) -> bool:
        """True when the recording is complete (and then it is closed): call between spins."""
        if self.closed:
            return True
        self.drain(0.01)
        if self.write_error is None:
            self._io(self.writer.tick)
        now = time.monotonic()
        if self.final is not None:
            if self.caught_up():
                self.close()
            elif now - self.final_at > self.drain_timeout:
                self.close(f"drain timeout: recorded {self.counts} of {self.published_counts()}")
        elif self.simulator_gone():
            self.close("the simulator disappeared before its final status")
        elif not self.saw_simulator and now - self.started > self.startup_timeout:
            self.close(missing_peers_message(self._missing(), self.startup_timeout,
                                             node_support.env_domain_id()))
        elif self.saw_simulator and now - (self.last_message or now) > self.silence_timeout:
            self.close(f"no message from {contract.SIMULATOR_NODE} for {self.silence_timeout:g} s "
                       "and no final status (it died, or its host cannot be reached)")
        return self.closed

    def _missing(self) -> list[str]:
        missing = []
        if self.count_publishers(contract.RECORD_BUNDLE) == 0:
            missing.append(f"{contract.SIMULATOR_NODE} (publishing {contract.RECORD_BUNDLE})")
        if self.expect_controller and not self._has_publishers(contract.HIP_TORQUE_CMD):
            missing.append(f"{contract.CONTROLLER_NODE} (publishing {contract.HIP_TORQUE_CMD})")
        return missing or [f"message from {contract.SIMULATOR_NODE}"]

    def peer_gone(self) -> bool:
        """For the node main loop: the recording is complete (see :meth:`poll`)."""
        return self.poll()

    def stop(self, why: str) -> None:
        self.close(why)

    def close(self, note: Optional[str] = None) -> None:
        """Finalize the bag (idempotent): every held message, the parameters and run records,
        the rosbag2 metadata; then a last acknowledgement that says the bag is closed."""
        if self.closed or self._closing:
            return
        self._closing = True
        try:
            self.drain()
        except Exception:                  # the context may be shut down already
            pass
        self.closed = True
        self.finished = True
        note = note or self.write_error
        if note:
            self.get_logger().error(f"recording ended: {note}")
        self._write_held(None)
        if not self.params.written:
            self._write_parameters()
        self._io(self.writer.add_metadata, contract.RUN_RECORD, self._run_record(note))
        updates = self.params.updates_record()
        if updates:
            self._io(self.writer.add_metadata, contract.PARAMETER_UPDATES_RECORD, updates)
        self._io(self.writer.close)
        if self.write_error and self.write_error != note:     # it failed while closing
            note = f"{note}; {self.write_error}" if note else self.write_error
        self.end_note = note
        self.succeeded = bool(note is None and self.final and self.final.get("state") == "done")
        try:
            self._acknowledge(time.monotonic(), closed=True)
        except Exception:
            pass

    def _run_record(self, note: Optional[str]) -> dict[str, str]:
        run = {"recorded " + t: str(n) for t, n in self.counts.items()}
        if self.final:
            run.update({k: v for k, v in self.final.items()})
            # what every node published (the simulator's and the controller's final statuses)
            run.update({"published " + t: str(n) for t, n in self.published_counts().items()})
        if note:
            run["recorder_note"] = note
        if self.out_of_order:
            run["out_of_order_messages"] = str(self.out_of_order)
        if self.bad_bundles:
            run["malformed_bundles"] = str(self.bad_bundles)
        mismatch = self.params.mismatches()
        if mismatch:
            run["parameter_mismatch"] = "; ".join(mismatch)
        run["parameters_from"] = self.params.source()
        return run


def _seconds(text: str) -> float:
    """A timeout flag: a finite number of seconds > 0 (argparse type)."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (0.0 < value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r} is not accepted; accepted: seconds > 0")
    return value


def _parser():
    parser = node_support.node_cli("biped-record", main.__doc__.splitlines()[0])
    parser.usage = ("biped-record --bag PATH.mcap [--params-file YAML] [--discovery {localhost,subnet}] "
                    "[--static-peers 'IP;IP'] [--startup-timeout S] [--command-timeout S] [--ros-args ...]")
    parser.epilog = ("Exit code 0 when the walk ended 'done' and every message is in the bag, 1 "
                     "otherwise (the log says why), 2 for a bad flag, 128 + n on a stop signal n "
                     "(130 SIGINT, 143 SIGTERM, 129 SIGHUP, 131 SIGQUIT). "
                     "Example (with biped-sim and biped-controller): biped-record --bag walk.mcap "
                     "--params-file msg_configs/paper_period1.yaml")
    parser.add_argument("--bag", required=True, help="output .mcap file (never an existing "
                        "one, unless --overwrite)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the --bag file if it exists (default: refuse it, exit 2)")
    parser.add_argument("--params-file", help="the nodes' ros__parameters file: a fallback for the "
                        "bag's parameters record (the nodes' own walker_parameters win)")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    parser.add_argument("--startup-timeout", type=_seconds, default=_DEFAULTS["startup_timeout"],
                        help="wall seconds to wait for the simulator and the controller "
                        "(default %(default)g, the table's startup_timeout)")
    parser.add_argument("--command-timeout", type=_seconds, default=_DEFAULTS["command_timeout"],
                        help="the nodes' command_timeout: mid-walk, the recording ends after twice "
                        "this without a message (default %(default)g)")
    return parser


def main(args=None) -> int:
    """Console script ``biped-record --bag PATH.mcap [--params-file YAML] [--ros-args ...]``.

    Records the contract's topics until the simulator's final status (or the simulator
    disappears or goes silent, or SIGINT/SIGTERM), then finalizes the bag.
    """
    from biped_sim.ros.discovery import apply_discovery
    ours, ros_argv = node_support.split_ros_args(sys.argv if args is None else args)
    opts = _parser().parse_args(ours)
    apply_discovery(opts.discovery, opts.static_peers)
    try:
        path = check_bag_path(opts.bag, opts.overwrite)
        parameters = None
        if opts.params_file:
            prm, settings = split_values(read_params_file(opts.params_file, contract.STACK_NODES))
            parameters = dict(prm.as_dict(), **settings.as_dict())
        ctx = node_support.init_node_context(ros_argv, node_support.env_domain_id())
    except (BagError, ValueError, node_support.ParamError) as exc:
        sys.stderr.write(f"biped-record: error: {exc}\n")
        return 2
    stop = node_support.StopFlag().install()
    node = None
    code = 1                            # until the run says otherwise
    try:
        try:
            node = RecorderNode(path, context=ctx, parameters=parameters, compression=opts.compression,
                                overwrite=opts.overwrite,
                                startup_timeout=opts.startup_timeout,
                                silence_timeout=silence_timeout_for(opts.command_timeout))
        except BagError as exc:
            sys.stderr.write(f"biped-record: error: {exc}\n")
            code = 2
            return code
        node.get_logger().info(f"recording to {path}")
        with node_support.HangGuard("biped-record", "the recording loop", exit_code=1) as guard:
            while not node.poll() and not stop:
                guard.beat()
                time.sleep(0.005)
        if stop:
            node.close(f"stopped by {stop.signal}")
            code = contract.signal_exit_code(stop.signal)
        else:
            code = 0 if node.succeeded else 1
        return code
    finally:
        if node is not None:
            node.close()
            node.ack_pub.wait_for_all_acked(Duration(seconds=1.0))   # the "closed" ack
        node_support.teardown(ctx, [node], exit_code=code, prog="biped-record")


if __name__ == "__main__":
    raise SystemExit(main())
