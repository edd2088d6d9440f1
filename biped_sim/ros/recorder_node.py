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
import sys
import time
from typing import Any, Optional

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from biped_sim.bag import contract
from biped_sim.bag.format import BagError
from biped_sim.bag.qos import qos_profiles_yaml
from biped_sim.bag.writer import BagWriter, check_bag_path
from biped_sim.model.params_file import read_params_file, split_values
from biped_sim.ros import node_support


def _never_called(_msg) -> None:  # pragma: no cover - messages are taken by drain()
    raise AssertionError("the recorder is not spun by an executor")


class RecorderNode(Node):
    """Records the contract's topics to ``path``; ``parameters`` go into the bag's metadata."""

    def __init__(self, path: str, *, context=None, parameters: Optional[dict[str, Any]] = None,
                 compression: str = "zstd", drain_timeout: float = 5.0,
                 name: str = contract.RECORDER_NODE, parameter_overrides=None):
        super().__init__(name, context=context, parameter_overrides=parameter_overrides or [])
        self.writer = BagWriter(path, compression=compression,
                                custom_data={"recorded_by": "biped_walker recorder_node"})
        self.path = path
        if parameters:
            self.writer.add_metadata(contract.PARAMETERS_RECORD, contract.encode_parameters(parameters))
        self.channels: dict[str, int] = {}
        self.counts: dict[str, int] = {t.name: 0 for t in contract.topics()}
        # Two phases, so nothing the controller publishes is missed over DDS: the controller's
        # topics first; the simulator's once the controller's publishers are matched. The
        # simulator waits for this node on its own topics (its ``wait_for``) before step 0.
        self.subs = []
        first = [t for t in contract.topics() if t.publisher == contract.CONTROLLER_NODE]
        self._later = [t for t in contract.topics() if t.publisher != contract.CONTROLLER_NODE]
        for t in first:
            self._subscribe(t)
        self._last_drain = 0.0
        self.final: Optional[dict[str, str]] = None
        self.final_at: Optional[float] = None
        self.drain_timeout = drain_timeout
        self.saw_simulator = False
        self.end_note: Optional[str] = None
        self.closed = False
        self.finished = False
        self.succeeded = True
        self.steps_recorded = 0
        self.peer_finals: dict[str, dict[str, str]] = {}   # the controller's final status
        self.expect_controller = True
        self.sim_s = 0.0

    def _subscribe(self, t) -> None:
        self.subs.append((t.name, self.create_subscription(
            node_support.msg_class(t.type), t.name, _never_called,
            node_support.qos(t.name, keep_all=True),
            raw=True)))

    def drain(self, min_interval: float = 0.0) -> int:
        """Take and record every waiting message; returns how many (0 if called too soon)."""
        if self._later and all(sub.get_publisher_count() > 0 for _, sub in self.subs):
            for t in self._later:
                self._subscribe(t)
            self._later = []
            self.get_logger().debug("the controller's publishers matched: recording every topic")
        now = time.monotonic()
        if self.closed or now - self._last_drain < min_interval:
            return 0
        self._last_drain = now
        batch = []
        for topic, sub in self.subs:
            with sub.handle:
                take = sub.handle.take_message
                while True:
                    r = take(sub.msg_type, True)
                    if r is None:
                        break
                    data, info = r
                    batch.append((info["received_timestamp"], info["source_timestamp"], topic, data))
        batch.sort(key=lambda b: b[0])
        for recv, src, topic, data in batch:
            self._record(topic, data, recv, src)
        return len(batch)

    def _channel(self, topic: str) -> int:
        ch = self.channels.get(topic)
        if ch is None:
            t = contract.topic(topic)
            infos = [i for i in self.get_publishers_info_by_topic(self.resolve_topic_name(topic))]
            profiles = [node_support.qos_dict(i.qos_profile) for i in infos] or [node_support.qos_dict(node_support.qos(topic))]
            type_hash = str(infos[0].topic_type_hash) if infos else ""
            ch = self.writer.add_topic(self.resolve_topic_name(topic), t.type,
                                       offered_qos_profiles=qos_profiles_yaml(profiles),
                                       type_hash=type_hash)
            self.channels[topic] = ch
        return ch

    def _record(self, topic: str, data: bytes, recv: int, src: int) -> None:
        recv = int(recv) if recv else time.time_ns()
        src = int(src) if src else recv
        self.writer.write(self._channel(topic), bytes(data), recv, src)
        self.counts[topic] += 1
        self.saw_simulator = True
        if topic == contract.STEP_SUMMARY:
            self.steps_recorded += 1
            d = deserialize_message(data, Float64MultiArray).data
            self.sim_s = float(d[1] + d[4])          # t_start + tau of the step, s
        elif topic == contract.DIAGNOSTICS:
            msg = deserialize_message(data, DiagnosticArray)
            for st in msg.status:
                vals = {kv.key: kv.value for kv in st.values}
                if st.name == contract.SIMULATOR_NODE and vals.get("state") in contract.FINAL_STATES:
                    self.final = dict(vals, message=st.message)
                    self.final_at = time.monotonic()
                elif st.name == contract.CONTROLLER_NODE and vals.get("state") in contract.FINAL_STATES:
                    self.peer_finals[st.name] = vals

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
        return self.saw_simulator and self.count_publishers(contract.JOINT_STATES) == 0

    def poll(self) -> bool:
        """True when the recording is complete (and then it is closed): call between spins."""
        if self.closed:
            return True
        self.drain(0.01)
        if self.final is not None:
            if self.caught_up():
                self.close()
            elif time.monotonic() - self.final_at > self.drain_timeout:
                self.close(f"drain timeout: recorded {self.counts} of {self.published_counts()}")
        elif self.simulator_gone():
            self.close("the simulator disappeared before its final status")
        return self.closed

    def peer_gone(self) -> bool:
        """For the node main loop: the recording is complete (see :meth:`poll`)."""
        return self.poll()

    def stop(self, why: str) -> None:
        self.close(why)

    def flush(self) -> None:
        self.close()

    def close(self, note: Optional[str] = None) -> None:
        """Finalize the bag (idempotent): the run record, the rosbag2 metadata, the summary."""
        if self.closed:
            return
        try:
            self.drain()
        except Exception:                  # the context may be shut down already
            pass
        self.closed = True
        self.finished = True
        self.end_note = note
        run = {"recorded " + t: str(n) for t, n in self.counts.items()}
        if self.final:
            run.update({k: v for k, v in self.final.items()})
            # what every node published (the simulator's and the controller's final statuses)
            run.update({"published " + t: str(n) for t, n in self.published_counts().items()})
        if note:
            run["recorder_note"] = note
        self.writer.add_metadata(contract.RUN_RECORD, run)
        self.writer.close()


def main(args=None) -> int:
    """Console script ``biped-record --bag PATH.mcap [--params-file YAML] [--ros-args ...]``.

    Records the contract's topics until the simulator's final status (or the simulator
    disappears, or SIGINT/SIGTERM), then finalizes the bag. ``--params-file`` (the one given
    to the nodes) is stored as the bag's ``biped_walker/parameters`` record.
    """
    argv = list(sys.argv if args is None else args)
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    ours = argv[1:len(argv) - len(ros_args)]
    parser = argparse.ArgumentParser(prog="biped-record", description=main.__doc__.splitlines()[0])
    parser.add_argument("--bag", required=True, help="output .mcap file")
    parser.add_argument("--params-file", help="the nodes' ros__parameters file, stored in the bag")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    opts = parser.parse_args(ours)
    try:
        path = check_bag_path(opts.bag)
        parameters = None
        if opts.params_file:
            prm, settings = split_values(read_params_file(opts.params_file))
            parameters = dict(prm.as_dict(), **settings.as_dict())
    except (BagError, ValueError) as exc:
        sys.stderr.write(f"biped-record: error: {exc}\n")
        return 2
    stop = node_support.StopFlag().install()
    ctx = node_support.init_context(["biped-record"] + ros_args, node_support.env_domain_id())
    node = None
    try:
        try:
            node = RecorderNode(path, context=ctx, parameters=parameters, compression=opts.compression)
        except BagError as exc:
            sys.stderr.write(f"biped-record: error: {exc}\n")
            return 2
        node.get_logger().info(f"recording to {path}")
        while not node.poll() and not stop:
            time.sleep(0.005)
        if stop:
            node.close(f"stopped by {stop.signal}")
            return contract.signal_exit_code(stop.signal)
        return 0
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


if __name__ == "__main__":
    raise SystemExit(main())
