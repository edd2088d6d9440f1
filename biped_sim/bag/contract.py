"""The topic contract (``msg_configs/topics.yaml``) as data. No ROS import here.

The contract names every topic of the stack with its type, QoS, units, publisher and
subscribers; the nodes take their QoS from it and the recorder records exactly its topics.
"""
from __future__ import annotations

import os
import signal
import sys
from collections import deque
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import yaml

PACKAGE = "biped_walker"


def config_dir() -> Path:
    """``msg_configs/``: beside the package in a source tree, else ``share/biped_walker``."""
    here = Path(__file__).resolve().parents[2] / "msg_configs"
    if (here / "topics.yaml").is_file():
        return here
    prefixes = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + [sys.prefix]
    for prefix in prefixes:
        cand = Path(prefix) / "share" / PACKAGE / "msg_configs"
        if (cand / "topics.yaml").is_file():
            return cand
    raise FileNotFoundError("msg_configs/topics.yaml not found beside the package nor under "
                            "share/biped_walker of AMENT_PREFIX_PATH")


@dataclass(frozen=True)
class Topic:
    name: str
    type: str
    reliability: str
    durability: str
    history: str
    depth: int
    units: str
    publisher: str
    description: str
    recorded: bool = True
    #: the contract's name is published through the publishing node's public relay
    #: (``biped_sim/ros/relay.py``); the stack's own nodes read it on a hidden name: in the
    #: simulator's bundles (``bundled``) or on :func:`internal_name` (``hidden_copy``)
    relayed: bool = False
    #: a per-message copy on :func:`internal_name` for the stack's own nodes (the heel strikes
    #: for our controller, the commands for the simulator and the recorder)
    hidden_copy: bool = False
    #: the recorder gets it in the simulator's bundles on ``_biped/record``
    #: (``biped_sim/ros/bundle.py``), not on a topic of its own
    bundled: bool = False

    @property
    def publishers(self) -> tuple[str, ...]:
        """The node names that publish the topic (``publisher`` may list several)."""
        return tuple(p.strip() for p in self.publisher.split(","))

    @property
    def window(self) -> int:
        """The acknowledgement window: the most messages of the topic a simulator waiting for
        the recorder has outstanding (not yet taken by the recorder), half the writer's depth."""
        return self.depth // 2


@lru_cache(maxsize=1)
def topics() -> tuple[Topic, ...]:
    """Every topic of the contract, in file order."""
    with open(config_dir() / "topics.yaml", encoding="utf-8") as f:
        doc = yaml.safe_load(f)
    out = []
    for t in doc["topics"]:
        q = t["qos"]
        out.append(Topic(name=t["topic"], type=t["type"], reliability=q["reliability"],
                         durability=q["durability"], history=q["history"], depth=int(q["depth"]),
                         units=t.get("units", ""), publisher=t["publisher"],
                         description=" ".join(str(t.get("description", "")).split()),
                         recorded=bool(t.get("recorded", True)),
                         relayed=bool(t.get("relayed", False)),
                         bundled=bool(t.get("bundled", False)),
                         hidden_copy=bool(t.get("hidden_copy", False))))
    return tuple(out)


def several_publishers() -> frozenset[str]:
    """The bag names (``/name``) of the topics more than one node publishes: the order of
    their messages between the publishers is not defined."""
    return frozenset("/" + t.name.lstrip("/") for t in topics() if len(t.publishers) > 1)


def recorded_topics() -> tuple[Topic, ...]:
    """The topics the recorder stores (every topic but the hidden control topics: its own
    acknowledgements, the simulator's bundles, whose messages it stores under their own
    topics, and the step starts again for our controller)."""
    return tuple(t for t in topics() if t.recorded)


#: the hidden namespace (a ``_`` token: ``ros2 topic list`` leaves it out) of the walk's own
#: copies of the relayed topics
INTERNAL_NS = "_biped"


def internal_name(name: str) -> str:
    """The hidden name of the walk's own copy of a relayed topic: ``_biped/<name>`` for a
    relative name (so namespaces work), ``/_biped/<name>`` for an absolute one (``/clock``)."""
    return ("/" + INTERNAL_NS + name) if name.startswith("/") else f"{INTERNAL_NS}/{name}"


def own_name(name: str) -> str:
    """The name of ``name``'s per-message copy for the stack's own nodes (``hidden_copy``), or
    ``name`` itself (a bundled topic has no such copy: the recorder gets it in bundles)."""
    return internal_name(name) if topic(name).hidden_copy else name


def relayed_topics(publisher: str = "") -> tuple[str, ...]:
    """The topics published twice (the walk's own copy and the public relay's), of
    ``publisher`` only when given (the simulator's five, the controller's two commands)."""
    return tuple(t.name for t in topics() if t.relayed and publisher in ("", *t.publishers))


def bundled_topics() -> tuple[str, ...]:
    """The topics the simulator sends the recorder in bundles (``_biped/record``), in file
    order: the index of each in a bundle's records."""
    return tuple(t.name for t in topics() if t.bundled)


def relay_node(node_name: str) -> str:
    """The node of ``node_name``'s public relay (a participant of its own:
    biped_sim/ros/relay.py): ``biped_simulator_public``, ``biped_controller_public``."""
    return f"{node_name}_public"


class Copies:
    """The first copy of each command: a command is identified by its topic and header stamp,
    and the walk's nodes read the controller's commands on both names (the walk's own copy
    and the public one, where a foreign controller publishes), so the second copy of a stamp
    is dropped, by the simulator and the recorder alike (the acknowledgement window counts
    the same messages on both sides). The last ``keep`` stamps of a topic are remembered: more
    than a relay's queue holds (a later copy was dropped by the relay)."""

    def __init__(self, keep: int = 8192):
        self.keep = keep
        self._seen: dict[str, tuple[deque, set]] = {}
        self.dropped = 0

    @staticmethod
    def key(data) -> bytes:
        """A command's identity within its topic from its CDR bytes: the encapsulation and the
        header stamp as written (the first 12 bytes; two copies of one command share them)."""
        return bytes(data[:12])

    def first(self, topic: str, stamp) -> bool:
        """True for the first message of ``topic`` stamped ``stamp`` (any hashable stamp)."""
        order, seen = self._seen.setdefault(topic, (deque(), set()))
        if stamp in seen:
            self.dropped += 1
            return False
        seen.add(stamp)
        order.append(stamp)
        if len(order) > self.keep:
            seen.discard(order.popleft())
        return True


def topic(name: str) -> Topic:
    for t in topics():
        if t.name == name:
            return t
    raise KeyError(f"topic {name!r} is not in msg_configs/topics.yaml")


# The names the code uses (one place): contract keys.
JOINT_STATES = "joint_states"
CLOCK = "/clock"
#: hidden: the step starts again, for our controller only (topics.yaml)
STEP_START = "_biped/step_start"
HEEL_STRIKE = "heel_strike"
HIP_TORQUE_CMD = "hip_torque_cmd"
HEEL_IMPULSE_CMD = "heel_impulse_cmd"
STEP_SUMMARY = "step_summary"
MARKERS = "walker_markers"
DIAGNOSTICS = "diagnostics"
WALKER_PARAMETERS = "walker_parameters"
#: the topics whose rate follows the walk's speed (a message per swing sample, thousands a
#: second unpaced; the others come once a step or less): the public relay sends foreign readers
#: at most ``relay_rate`` a second of each (biped_sim/ros/relay.py), the live Foxglove view at
#: most its MAX_RATE_HZ (biped_sim/ros/foxglove_bridge.py)
SAMPLE_STREAMS = (JOINT_STATES, CLOCK, MARKERS)
#: hidden: the simulator's bundled topics for the recorder (biped_sim/ros/bundle.py)
RECORD_BUNDLE = "_biped/record"
#: hidden (the recorder's writer serves no foreign reader): topics.yaml
RECORDER_ACK = "_biped/recorder_ack"
#: the label of the recorder_ack slot that says the recorder has closed its bag (1) or not (0)
ACK_CLOSED = "closed"
#: the label of the recorder_ack slot that says the recorder has matched every publisher of
#: every topic it records (1; the simulator's start waits for it) or not yet (0)
ACK_HEARING = "hearing"

JOINT_NAMES = ("stance_leg", "swing_leg")
#: the ``state`` of a node's last diagnostics status: the run is over
FINAL_STATES = ("done", "fell", "timeout", "stopped", "error")


#: the signals that stop a program of the stack cleanly (bag finalized, summary printed):
#: Ctrl-C, kill, a closed terminal (SIGHUP), Ctrl-\\ (SIGQUIT: no core dump, a clean stop)
STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT")


def signal_exit_code(signal_name: str) -> int:
    """The exit code of a program of the stack stopped by ``signal_name``: 128 + the signal
    number, as a shell reports it (130 SIGINT, 143 SIGTERM, 129 SIGHUP, 131 SIGQUIT)."""
    return 128 + int(signal.Signals[signal_name])


#: MCAP metadata records of a bag made by the recorder
PARAMETERS_RECORD = "biped_walker/parameters"
RUN_RECORD = "biped_walker/run"
#: the live parameter updates of the run, in order (JSON list of {node, stamp_ns, values})
PARAMETER_UPDATES_RECORD = "biped_walker/parameter_updates"


def encode_parameters(values: dict) -> dict[str, str]:
    """The ``biped_walker/parameters`` record: strings as they are, other values as JSON."""
    import json
    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in values.items()}


def decode_parameters(record: dict[str, str]) -> dict:
    """Inverse of :func:`encode_parameters`; the table's string fields stay strings."""
    import json
    from biped_sim.model.params import WalkerParams, RunSettings, specs
    strings = {s["name"] for t in (WalkerParams, RunSettings) for s in specs(t)
               if isinstance(s["default"], str)}
    out = {}
    for k, v in record.items():
        if k in strings:
            out[k] = v
            continue
        try:
            out[k] = json.loads(v)
        except (TypeError, ValueError):
            out[k] = v
    return out
#: the energetics of the step (biped_sim.model.energetics, Kuo 2002's split), SI: push-off
#: work, collision loss, hip-torque work, gravity work [J], step length [m], speed [m/s]
ENERGY_FIELDS = ("W_push", "E_collision", "W_hip", "W_gravity", "step_length", "speed")
#: the step's noise (biped_sim.model.noise; 0 without): its ground slope [rad] (rough terrain),
#: its push's time from the step start [s], the push's impulse over m_H [m/s] and its work [J]
NOISE_SUMMARY_FIELDS = ("ground_slope", "push_t", "push_dv", "W_hip_push")
SUMMARY_FIELDS = ("k", "t_start", "x", "y", "tau", "u", "P", "theta0", "gamma0") + ENERGY_FIELDS \
    + NOISE_SUMMARY_FIELDS
SIMULATOR_NODE = "biped_simulator"
#: the WalkerParams fields each node declares as ROS parameters (the simulator also declares
#: every RunSettings field; the controller also ``integrator_step``): the plant applies the
#: impulse, torque, terrain and push noise, the controller sees the sensor noise (one seed)
SIMULATOR_FIELDS = ("hip_mass", "foot_mass", "leg_length", "gravity", "strike_angle", "plant", "x0",
                    "slope", "guard", "noise_impulse", "noise_torque", "noise_terrain",
                    "noise_push", "noise_seed")
CONTROLLER_FIELDS = ("torque_law", "impulse_gain_a", "impulse_offset_c", "strike_angle", "plant",
                     "hip_mass", "foot_mass", "leg_length", "gravity", "slope", "guard",
                     "noise_sensor_theta", "noise_sensor_theta_dot", "noise_sensor_gamma",
                     "noise_sensor_gamma_dot", "noise_seed")
CONTROLLER_NODE = "biped_controller"
RECORDER_NODE = "biped_recorder"
#: the Foxglove live view (biped_sim.ros.foxglove_bridge): not one of the walk's nodes
FOXGLOVE_NODE = "biped_foxglove"
#: its default WebSocket address (Foxglove's usual port; loopback unless asked)
FOXGLOVE_HOST, FOXGLOVE_PORT = "127.0.0.1", 8765
#: the live view's own channel (not a ROS topic, not recorded): foxglove.FrameTransform world ->
#: hip, from the hip marker, so Foxglove's 3D panel can follow the hip (the walk has no TF)
FOXGLOVE_FRAMES, HIP_FRAME, WORLD_FRAME = "/walker_frames", "hip", "world"
#: the nodes of the stack: the sections a params file may have besides /** and /*
STACK_NODES = (SIMULATOR_NODE, CONTROLLER_NODE, RECORDER_NODE)
#: their public relays' nodes: a writer of theirs on a public name is a copy of the walk's own
RELAY_NODES = frozenset(relay_node(n) for n in STACK_NODES)
