"""What the nodes share: QoS from the contract, parameters from the table, the node main loop.

This is the only ROS-facing helper module; the maths modules never import it (nor rclpy).
Importing it changes no environment variable: :func:`init_context` sets the process defaults
(:func:`biped_sim.ros.environment.setup_environment`) just before ``rclpy.init``.
"""
from __future__ import annotations

import faulthandler
import importlib
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterable, Optional, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from biped_sim.bag import contract
from biped_sim.model.params import WalkerParams, check_value, coerce, range_text, spec
from biped_sim.model.units import join_ns, split_ns
from biped_sim.ros.environment import setup_environment

#: No QoS event handlers on our publishers and subscriptions (rclpy's default adds an
#: incompatible-QoS and an incompatible-type one to each). Destroying one at the end of a run
#: deadlocked the simulator on the hosts tier under 10 % packet loss (CI, test_packet_loss_10_
#: percent: stuck in rclpy's event_handler __exit__ for the 12 s teardown bound, exit 1 after
#: walking every step, the main thread holding the GIL). The likely lock is the AB-BA one of
#: ros2/rmw_fastrtps#890 (fixed upstream after the Jazzy wheels): the event's mutex and then
#: the DataReader's on one side, a Fast DDS receive thread reporting a lost sample holding the
#: reader's and waiting for the event's on the other. Without events that pair does not exist. What is lost: the nodes' own log line for a peer
#: with incompatible QoS (the peer logs it on its side; matched_by sees it unmatched).
NO_PUB_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
NO_SUB_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)


class SetupError(Exception):
    """The installation is incomplete (e.g. the relay's C file not built): one line, exit 1."""


class ParamError(Exception):
    """A bad ROS parameter (override, params file or live update): one line for the user."""


# -- QoS ---------------------------------------------------------------------------------
_REL = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DUR = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}
_HIST = {"keep_last": HistoryPolicy.KEEP_LAST, "keep_all": HistoryPolicy.KEEP_ALL}


def qos(topic: str, depth: Optional[int] = None, keep_all: bool = False) -> QoSProfile:
    """The contract's QoS of ``topic`` (``depth`` overrides the history depth; ``keep_all``
    the history, e.g. a recorder that must not lose a message)."""
    t = contract.topic(topic)
    history = HistoryPolicy.KEEP_ALL if keep_all else _HIST[t.history]
    return QoSProfile(reliability=_REL[t.reliability], durability=_DUR[t.durability],
                      history=history, depth=depth or t.depth)


def compatible(reader: QoSProfile, writer: QoSProfile) -> bool:
    """Would a reader with QoS ``reader`` match a writer with ``writer`` (reliability and
    durability, the two policies a foreign reader plausibly sets otherwise)?"""
    if reader.reliability == ReliabilityPolicy.RELIABLE and writer.reliability == ReliabilityPolicy.BEST_EFFORT:
        return False
    return not (reader.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and writer.durability == DurabilityPolicy.VOLATILE)


def subscriber_names(node, topic: str) -> set[str]:
    """The names of the nodes the graph shows subscribing to ``topic`` (relative or absolute)."""
    return {i.node_name for i in node.get_subscriptions_info_by_topic(node.resolve_topic_name(topic))}


#: the graph's name of an endpoint whose node it does not know (yet: ros_discovery_info names a
#: participant's nodes after discovery has matched its endpoints; or never: a plain DDS one)
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def hears_command_writer(node, own_sub, public_sub) -> bool:
    """A command's writer is matched: on the walk's own (hidden) name, or on the public one a
    writer of a named node that is none of the stack's relays (a foreign controller's; our
    controller's relay may be discovered before the walk's own copy it duplicates, and is
    unnamed at first)."""
    if own_sub.get_publisher_count() > 0:
        return True
    if public_sub.get_publisher_count() == 0:
        return False
    names = {i.node_name for i in node.get_publishers_info_by_topic(public_sub.topic_name)}
    return bool(names) and not names & (contract.RELAY_NODES | {UNKNOWN_NODE})


def matched_by(node, pub, needed: Iterable[str]) -> bool:
    """``pub`` is subscribed (in the graph) by every node named in ``needed`` and has matched
    every compatible subscription the graph shows: a foreign reader cannot stand in for one
    of the stack's nodes in a subscription count."""
    subs = node.get_subscriptions_info_by_topic(pub.topic_name)
    if not set(needed) <= {i.node_name for i in subs}:
        return False
    return pub.get_subscription_count() >= sum(compatible(i.qos_profile, pub.qos_profile) for i in subs)


def hears(node, sub, needed: Iterable[str]) -> bool:
    """``sub`` has every node named in ``needed`` publishing (in the graph) and has matched
    every compatible publisher the graph shows: the reader-side twin of :func:`matched_by`
    (e.g. the simulator must hear the recorder's acknowledgements before step 0)."""
    pubs = node.get_publishers_info_by_topic(sub.topic_name)
    if not set(needed) <= {i.node_name for i in pubs}:
        return False
    return sub.get_publisher_count() >= sum(compatible(sub.qos_profile, i.qos_profile)
                                            for i in pubs)


def qos_dict(profile: QoSProfile) -> dict[str, Any]:
    """An rclpy QoSProfile as the plain dict :func:`biped_sim.bag.qos.qos_profiles_yaml` takes."""
    def dur(d) -> Optional[int]:
        ns = d.nanoseconds
        return None if ns <= 0 or ns >= 0x7FFFFFFFFFFFFFFF else int(ns)

    def name(policy) -> str:
        return policy.name.lower()

    return dict(history=name(profile.history), depth=int(profile.depth),
                reliability=name(profile.reliability), durability=name(profile.durability),
                deadline_ns=dur(profile.deadline), lifespan_ns=dur(profile.lifespan),
                liveliness=name(profile.liveliness),
                liveliness_lease_duration_ns=dur(profile.liveliness_lease_duration),
                avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


#: wall seconds after which one publish counts as stalled and is logged (a publish takes
#: microseconds; Fast DDS 2.14 blocks a send 10 s or more on the shared-memory port of a
#: reader that died holding the port's lock, README "Why a SIGKILLed reader can end the walk")
SLOW_PUBLISH_S = 1.0


def publish_or_report(pub, msg, on_error: Callable[[str], None],
                      on_slow: Optional[Callable[[str], None]] = None) -> bool:
    """``pub.publish(msg)``; a failure (e.g. rcl's "cannot publish data") goes to ``on_error``
    with one line naming the topic, instead of a traceback. A publish that took longer than
    :data:`SLOW_PUBLISH_S` goes to ``on_slow`` (one line, with its likely cause). True when
    published."""
    t0 = time.monotonic()
    try:
        pub.publish(msg)
    except Exception as exc:          # rclpy raises RCLError (not importable by a stable name)
        on_error(f"publishing on {pub.topic_name} failed: {str(exc).splitlines()[0]}")
        return False
    took = time.monotonic() - t0
    if took > SLOW_PUBLISH_S and on_slow is not None:
        on_slow(f"publishing on {pub.topic_name} took {took:.1f} s: Fast DDS blocked in a send, "
                "most likely to the shared-memory port of a reader that died (SIGKILL) holding "
                "the port's lock, which costs every sender 10 s or more per attempt (README 'Why a "
                "SIGKILLed reader can end the walk')")
    return True


class ParameterEcho:
    """Publishes the parameters a node runs with on ``walker_parameters``
    (``rcl_interfaces/msg/ParameterEvent``, transient_local): every declared table field once
    at start-up, and each accepted live update; the recorder stores them in the bag."""

    def __init__(self, node):
        from rcl_interfaces.msg import ParameterEvent
        self._node = node
        self._warn = node.get_logger().warn
        self._cls = ParameterEvent
        self.pub = node.create_publisher(ParameterEvent, contract.WALKER_PARAMETERS,
                                         qos(contract.WALKER_PARAMETERS), event_callbacks=NO_PUB_EVENTS)
        self.published = 0

    def _event(self, values: dict[str, Any], stamp_ns: int):
        from rclpy.parameter import Parameter
        ev = self._cls(node=self._node.get_fully_qualified_name())
        set_stamp(ev.stamp, stamp_ns)
        return ev, [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]

    def all(self, values: dict[str, Any], on_error: Callable[[str], None]) -> None:
        ev, params = self._event(values, 0)
        ev.new_parameters = params
        self.published += publish_or_report(self.pub, ev, on_error, self._warn)

    def changed(self, values: dict[str, Any], stamp_ns: int, on_error: Callable[[str], None]) -> None:
        ev, params = self._event(values, stamp_ns)
        ev.changed_parameters = params
        self.published += publish_or_report(self.pub, ev, on_error, self._warn)


def msg_class(type_name: str):
    """``'sensor_msgs/msg/JointState'`` -> the Python message class."""
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def set_stamp(stamp, ns: int) -> None:
    """Write integer nanoseconds into a ``builtin_interfaces/Time`` in place
    (:func:`biped_sim.model.units.split_ns`)."""
    stamp.sec, stamp.nanosec = split_ns(int(ns))


def stamp_ns(stamp) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds (:func:`biped_sim.model.units.join_ns`)."""
    return join_ns(stamp.sec, stamp.nanosec)


# -- parameters from the table -----------------------------------------------------------
def descriptor(name: str) -> ParameterDescriptor:
    """A ParameterDescriptor from the parameter table: description, unit, range, choices.

    ROS ranges are closed; open ends of the table (e.g. ``hip_mass > 0``) are enforced by the
    validation callback, and the descriptor's text says so. ``dynamic_typing`` lets a user
    write ``a:=120`` for a double; the value is converted and checked against the table.
    """
    s = spec(name)
    unit = f" [{s['unit']}]" if s["unit"] else ""
    d = ParameterDescriptor(name=name, description=f"{s['description']}{unit}; "
                            f"{range_text(name)}", dynamic_typing=True)
    if s["choices"]:
        d.additional_constraints = range_text(name)
    elif s["low"] is not None and s["high"] is not None:
        if s["integer"]:
            low = 0 if s["zero_ok"] else int(s["low"])          # the check refuses (0, low)
            d.integer_range = [IntegerRange(from_value=low, to_value=int(s["high"]), step=1)]
        else:
            low = 0.0 if s["zero_ok"] else float(s["low"])      # the check refuses (0, low)
            d.floating_point_range = [FloatingPointRange(from_value=low,
                                                         to_value=float(s["high"]), step=0.0)]
        d.additional_constraints = f"range {range_text(name)} {s['unit']}".rstrip()
    return d


def declare_table(node, names: Iterable[str]) -> dict[str, Any]:
    """Declare the table's parameters ``names`` on ``node``; the values, coerced and checked.

    Raises
    ------
    ParamError
        One line naming the parameter, its value and the accepted range, or the overrides
        no node of the stack declares (:func:`check_overrides`).
    """
    check_overrides(node)
    values: dict[str, Any] = {}
    for name in names:
        try:
            p = node.declare_parameter(name, spec(name)["default"], descriptor(name))
        except Exception as exc:  # rclpy raises several exception types for a bad override
            raise ParamError(f"parameter {name}: {exc}".splitlines()[0]) from None
        try:
            values[name] = coerce(name, p.value)
            check_value(name, values[name])
        except ValueError as exc:
            raise ParamError(str(exc)) from None
    return values


def table_values(walker: dict[str, Any]) -> WalkerParams:
    """WalkerParams from the declared subset (others at their defaults); ParamError if bad."""
    try:
        return WalkerParams.from_mapping(walker)
    except ValueError as exc:
        raise ParamError(str(exc)) from None


def live_type_error(name: str, value: Any) -> Optional[str]:
    """Why a live update of table parameter ``name`` to ``value`` changes its type (None if it
    does not): a double takes a float, an integer an int, a choice a string, as rclpy's own
    statically typed parameters (``ros2 param set ... 118`` for a double: give ``118.0``)."""
    s = spec(name)
    want, ok = (("a string", isinstance(value, str)) if s["choices"] else
                ("an integer", isinstance(value, int) and not isinstance(value, bool))
                if s["integer"] else ("a double", isinstance(value, float)))
    if ok:
        return None
    return (f"{name}={value!r} is not accepted: a live update keeps the parameter's type, "
            f"{want} ({range_text(name)})")


def _unknown_parameter_error(names: Sequence[str], accepted: Iterable[str]):
    """rclpy's refusal of an undeclared name read "undeclared parameter(s): []" (it passes
    no name): the same exception type, so its parameter service still answers with it, but
    naming the parameters and what is accepted."""
    from rclpy.exceptions import ParameterNotDeclaredException

    class UnknownParameter(ParameterNotDeclaredException):
        def __str__(self) -> str:
            return (f"unknown parameter(s) {', '.join(names)}; accepted: "
                    f"{', '.join(sorted(accepted))}")
    return UnknownParameter(list(names))


def name_unknown_parameters(node) -> None:
    """Make ``node``'s set_parameters service name the undeclared parameters it refuses."""
    original = node.set_parameters_atomically

    def set_parameters_atomically(parameter_list):
        unknown = [p.name for p in parameter_list if not node.has_parameter(p.name)]
        if unknown:
            raise _unknown_parameter_error(unknown, node._parameters)
        return original(parameter_list)
    node.set_parameters_atomically = set_parameters_atomically


def live_update_validator(node, names: Sequence[str], apply: Callable[[dict[str, Any]], None]):
    """An on-set-parameters callback: check updates against the table, refuse with a reason.

    ``apply(new_values)`` is called with every declared table value after an accepted update
    (a ValueError or ParamError, e.g. a cross-field problem such as foot_mass < hip_mass,
    refuses the update too). Whatever goes wrong, the callback answers: a refused update
    is a ``SetParametersResult`` with the reason naming the parameter, never a dead node.
    """
    names = tuple(names)
    name_unknown_parameters(node)

    def callback(parameters) -> SetParametersResult:
        new = {n: node.get_parameter(n).value for n in names}
        for prm in parameters:
            if prm.name not in names:
                continue
            try:
                why = live_type_error(prm.name, prm.value)
                if why:
                    raise ValueError(why)
                new[prm.name] = coerce(prm.name, prm.value)
                check_value(prm.name, new[prm.name])
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        try:
            apply({n: coerce(n, v) for n, v in new.items()})
        except (ValueError, ParamError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        except Exception as exc:      # a defect of ours must not kill the node: refuse, log
            node.get_logger().error(f"live update {[p.name for p in parameters]} refused: "
                                    f"{type(exc).__name__}: {exc}")
            return SetParametersResult(successful=False,
                                       reason=f"internal error: {type(exc).__name__}: {exc}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)


# -- main loop ---------------------------------------------------------------------------
class StopFlag:
    """Set by a stop signal (:data:`contract.STOP_SIGNALS`: SIGINT, SIGTERM, SIGHUP, SIGQUIT);
    the loops poll it (rclpy's own handlers are not installed)."""

    def __init__(self) -> None:
        self.signal: Optional[str] = None

    def __bool__(self) -> bool:
        return self.signal is not None

    def install(self) -> "StopFlag":
        def handler(signum, _frame):
            self.signal = signal.Signals(signum).name
        for name in contract.STOP_SIGNALS:
            signal.signal(signal.Signals[name], handler)
        return self


#: set by ``biped-walk run --processes`` in its children's environment: the parent's pid
PARENT_PID_VAR = "BIPED_PARENT_PID"
_PR_SET_PDEATHSIG = 1          # linux/prctl.h


def die_with_parent() -> None:
    """In a child of ``run --processes`` (:data:`PARENT_PID_VAR` set): SIGTERM when the parent
    dies, however it dies (even SIGKILL; Linux ``prctl(PR_SET_PDEATHSIG)``), so no orphan
    walks on and cross-talks with the next run. Call after :meth:`StopFlag.install`: the
    SIGTERM then stops the node cleanly. A parent already gone stops the child at once."""
    want = os.environ.get(PARENT_PID_VAR)
    if not want:
        return
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
    except (OSError, AttributeError):          # not Linux: the parent's finally kills us
        return
    if str(os.getppid()) != want:
        os.kill(os.getpid(), signal.SIGTERM)


def init_context(args: Optional[Sequence[str]] = None, domain_id: Optional[int] = None):
    """A private rclpy Context (own domain id); rclpy's signal handlers are left out.

    The process environment defaults (loopback DDS, the ament index) are set first, see
    :func:`biped_sim.ros.environment.setup_environment`.
    """
    setup_environment()
    ctx = rclpy.Context()
    kw: dict[str, Any] = {}
    if domain_id is not None:
        kw["domain_id"] = int(domain_id)
    rclpy.init(args=list(args) if args is not None else None, context=ctx,
               signal_handler_options=SignalHandlerOptions.NO, **kw)
    return ctx


#: what rcl accepts after ``--ros-args`` (the ROS 2 command-line arguments design)
ROS_ARGS_ACCEPTED = ("-p/--param NAME:=VALUE, -r/--remap FROM:=TO, --params-file FILE, "
                     "--log-level LEVEL, -e/--enclave NAME, --log-config-file FILE, "
                     "--[enable|disable]-{rosout,stdout,external-lib}-logs")


def check_params_files(ros_argv: Sequence[str]) -> None:
    """Check every ``--params-file`` of ``ros_argv`` before rcl reads it
    (:func:`~biped_sim.model.params_file.read_params_file`: a FIFO blocked rcl forever, a
    10 MB file kept its parser busy for 55 s, unknown keys were ignored without a word);
    raises ParamsFileError (one line)."""
    from biped_sim.model.params_file import read_params_file
    argv = list(ros_argv)
    for i, token in enumerate(argv):
        if token == "--params-file" and i + 1 < len(argv):
            read_params_file(argv[i + 1], contract.STACK_NODES)


class _stderr_kept_on_success:
    """Hold what is written to fd 2 (by C code too) inside the block; write it out unless the
    block raised: an error becomes the caller's one line, not rcl's log plus ours."""

    def __enter__(self):
        import tempfile
        sys.stderr.flush()
        self._saved = os.dup(2)
        self._file = tempfile.TemporaryFile()
        os.dup2(self._file.fileno(), 2)
        return self

    def __exit__(self, kind, exc, tb) -> None:
        sys.stderr.flush()
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._file.seek(0)
        held = self._file.read()
        self._file.close()
        if kind is None and held:
            sys.stderr.buffer.write(held)
            sys.stderr.flush()


def init_node_context(ros_argv: Sequence[str], domain_id: Optional[int] = None):
    """:func:`init_context` for a console script: its params files checked first, and rcl's
    refusal of malformed ``--ros-args`` turned into one line (:class:`ParamError`)."""
    import re
    from rclpy._rclpy_pybind11 import RCLError, UnknownROSArgsError
    check_params_files(ros_argv)
    try:
        with _stderr_kept_on_success():   # rcl logs its own "Failed to parse global arguments"
            return init_context(ros_argv, domain_id)
    except UnknownROSArgsError as exc:
        raise ParamError(f"unknown ROS argument(s) {str(exc).strip('[]')}; accepted after "
                         f"--ros-args: {ROS_ARGS_ACCEPTED}") from None
    except RCLError as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        text = re.sub(r", at /\S+:\d+", "", text).replace("failed to initialize rcl: ", "")
        raise ParamError(f"bad --ros-args: {text}") from None


def check_overrides(node) -> None:
    """Refuse a ``-p NAME:=VALUE`` or params-file key for ``node`` that no node of the stack
    declares (rclpy ignores overrides of undeclared parameters)."""
    from biped_sim.model.params import RunSettings, specs
    from biped_sim.model.params_file import EXTRA_KEYS
    known = {s["name"] for t in (WalkerParams, RunSettings) for s in specs(t)} | set(EXTRA_KEYS)
    # rclpy keeps the overrides that apply to this node (global args, its params-file
    # sections, parameter_overrides) in Node._parameter_overrides: no public accessor
    unknown = sorted(set(getattr(node, "_parameter_overrides", {})) - known
                     - set(node._parameters))
    if unknown:
        raise ParamError(f"unknown parameter(s) {', '.join(unknown)}; accepted: "
                         f"{', '.join(sorted(known))}")


#: wall seconds a loop of the stack (a node's spin, the recorder's drain, the parent of a
#: ``--processes`` run) may go without coming round before it counts as hung
#: (:class:`HangGuard`). A turn normally takes milliseconds (lockstep callbacks, a drain); the
#: suite with two CPU hogs beside it showed gaps of 3 s, and a Fast DDS send to the port of a
#: reader that died holding its lock blocks 10 s per attempt (SLOW_PUBLISH_S; once over 60 s).
#: One ``--processes`` run in 20 with a SIGKILLed foreign reader once hung in the parent's
#: drain, never returning (issue 9)
LOOP_STALL_S = 60.0
#: wall seconds the ROS 2 teardown (nodes, context, DDS participant) may take before a
#: console script gives up on it (:func:`teardown`); normally it takes well under 1 s
TEARDOWN_GRACE_S = 10.0
#: faulthandler's C thread acts this much after the latest moment a guard's Python thread
#: would have (it did not: the hung call holds the GIL)
BACKSTOP_S = 2.0
#: a guard re-arms faulthandler's timer at most this often (each arming starts a thread)
REARM_S = 1.0


class HangGuard:
    """A bound on a loop that must keep coming round, or on one call that must end.

    Inside the ``with`` block the loop calls :meth:`beat` at every turn. When ``seconds`` pass
    without one, a daemon thread writes one line, ``"<prog>: <what> ... ; stacks:"``, and every
    thread's stack to stderr, then ends the process with ``exit_code``: a call into rclpy or
    DDS that never returns costs ``seconds``, not forever. With ``exit_code`` None (a library
    call, e.g. inside pytest) it only writes, once, and the caller goes on waiting. Should that
    thread never get the GIL (the hung call holds it), faulthandler's own C thread dumps the
    stacks :data:`BACKSTOP_S` after the thread's latest moment and exits 1. faulthandler's
    timer is one per process: a guard takes it over while it is armed, and a guard only
    cancels a timer it armed itself. A library guard (``exit_code`` None) never touches it:
    the timer belongs to the host (pytest's ``faulthandler_timeout`` uses it), and its C thread
    reads the other threads' frames without the GIL, which a process that goes on running
    must not risk. Without a real file behind ``sys.__stderr__`` there is no C backstop
    either. ``seconds`` defaults to :data:`LOOP_STALL_S`.
    ``keep_armed`` leaves the guard armed after the block, for a process about to exit
    (:func:`teardown`: the interpreter's exit may hang too).
    """

    def __init__(self, prog: str, what: str, seconds: Optional[float] = None,
                 exit_code: Optional[int] = None, keep_armed: bool = False, hung_text: str = ""):
        self.prog, self.what = prog, what
        self.seconds = float(LOOP_STALL_S if seconds is None else seconds)
        self.exit_code, self.keep_armed = exit_code, keep_armed
        self.hung_text = hung_text or (f"made no progress for {self.seconds:g} s (a call into "
                                       "ROS 2 / DDS that does not return)")
        self._poll = min(1.0, self.seconds / 4)
        self._done = threading.Event()
        self._lock = threading.Lock()             # the block's end against the report
        self._reported = False
        self._last = self._armed = 0.0

    def __enter__(self) -> "HangGuard":
        self._last = self._armed = time.monotonic()
        self._arm()
        threading.Thread(target=self._watch, daemon=True, name="hang guard").start()
        return self

    def _arm(self) -> None:
        global _backstop_owner
        out = _stderr_file()
        if out is None or self.exit_code is None:
            return
        # the thread acts at most seconds + poll after the last beat, which is at most REARM_S
        # after the last arming: the backstop comes BACKSTOP_S after that
        faulthandler.dump_traceback_later(self.seconds + self._poll + REARM_S + BACKSTOP_S,
                                          exit=True, file=out)
        _backstop_owner = self

    def _disarm(self) -> None:
        global _backstop_owner
        if _backstop_owner is self:
            faulthandler.cancel_dump_traceback_later()
            _backstop_owner = None

    def beat(self) -> None:
        """The loop came round."""
        now = time.monotonic()
        self._last = now
        if now - self._armed > REARM_S and not self._reported:
            self._armed = now
            self._arm()

    def _watch(self) -> None:
        while not self._done.wait(self._poll):
            if time.monotonic() - self._last > self.seconds:
                with self._lock:
                    if not self._done.is_set():     # the block may have ended meanwhile
                        self._hung()
                return

    def _hung(self) -> None:
        self._reported = True
        exiting = ("" if self.exit_code is None
                   else f"exiting with the run's code {self.exit_code}; ")
        who = f"{self.prog}: " if self.prog else ""
        sys.stderr.write(f"{who}{self.what} {self.hung_text}; {exiting}stacks:\n")
        sys.stderr.flush()
        out = _stderr_file()
        if out is not None:
            faulthandler.dump_traceback(file=out, all_threads=True)
            out.flush()
        if self.exit_code is not None:
            os._exit(self.exit_code)
        self._disarm()                                  # written once

    def __exit__(self, *exc) -> None:
        if not self.keep_armed:
            with self._lock:
                self._done.set()
            self._disarm()


#: the guard whose faulthandler timer is armed (faulthandler has one per process)
_backstop_owner: Optional[HangGuard] = None


def _stderr_file():
    """The process's real stderr for faulthandler (it needs a file descriptor), or None."""
    out = sys.__stderr__
    try:
        out.fileno()
        return out
    except (AttributeError, OSError, ValueError):
        return None


def teardown(ctx, nodes: Iterable[Any] = (), executor=None, exit_code: Optional[int] = None,
             prog: str = "", keep_armed: Optional[bool] = None, after: str = "") -> None:
    """Destroy ``nodes``, ``executor`` and ``ctx`` (its DDS participant), bounded in time.

    The participant is destroyed here, not at interpreter exit, so peers hear it leave at
    once (not a lease duration later). A console script passes its ``exit_code``: should the
    teardown (or the interpreter's exit after it) hang for :data:`TEARDOWN_GRACE_S` (a DDS
    thread that never joins), the process prints every thread's stack and ends with that
    code: the run's outcome, already final, is kept and nothing waits forever. In a library
    call (``exit_code`` None) a hang only prints the stacks (:class:`HangGuard`). The bound
    stays armed after the teardown, over the interpreter's exit, when ``keep_armed`` (default:
    with an ``exit_code``); a caller that goes on after it (``biped-walk run`` prints its
    summary) passes False. ``after`` names what went before (an error the caller is about to
    report), for the line of a hung teardown: the process's exit would lose it."""
    with HangGuard(prog, "the ROS 2 shutdown", TEARDOWN_GRACE_S, exit_code,
                   keep_armed=exit_code is not None if keep_armed is None else keep_armed,
                   hung_text=f"did not end within {TEARDOWN_GRACE_S:g} s (a DDS thread hangs)"
                   + (f", after: {after}" if after else "")):
        for node in nodes:
            if node is not None:
                node.destroy_node()
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)
        ctx.destroy()


def env_domain_id() -> Optional[int]:
    """``ROS_DOMAIN_ID`` of the environment as a number (None when unset or not a number)."""
    domain = os.environ.get("ROS_DOMAIN_ID")
    return int(domain) if domain and domain.isdigit() else None


def make_executor(ctx):
    """The C++ EventsExecutor of rclpy (about 10x less per-callback cost than the Python one).

    ``BIPED_EXECUTOR=single`` selects rclpy's SingleThreadedExecutor instead (debugging:
    its tracebacks are plainer).
    """
    if os.environ.get("BIPED_EXECUTOR") == "single":
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=ctx)
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=ctx)


def wait_acked(publishers: Iterable, timeout: float) -> bool:
    """Wait until every reliable subscriber of ``publishers`` acknowledged what they published.

    One deadline of ``timeout`` wall seconds for all of them, so a dead subscriber costs it
    once, not once per topic. True when everything was acknowledged in time.
    """
    deadline = time.monotonic() + timeout
    ok = True
    for pub in publishers:
        left = max(deadline - time.monotonic(), 0.0)
        ok &= bool(pub.wait_for_all_acked(Duration(seconds=left)))
    return ok


def spin_until(executor, done: Callable[[], bool], stop: Optional[StopFlag] = None,
               timeout: Optional[float] = None, poll: float = 0.05,
               tick: Optional[Callable[[], None]] = None) -> bool:
    """Spin until ``done()`` (True), a stop signal or ``timeout`` wall seconds (False)."""
    t_end = None if timeout is None else time.monotonic() + timeout
    while not done():
        if stop:
            return False
        if t_end is not None and time.monotonic() > t_end:
            return False
        executor.spin_once(timeout_sec=poll)
        if tick is not None:
            tick()
    return True


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """``[prog, our flags..., --ros-args ...]`` -> (our flags, ``[prog, --ros-args ...]``)."""
    argv = list(argv)
    cut = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    return argv[1:cut], argv[:1] + argv[cut:]


def node_cli(prog: str, description: str):
    """The parser of a node console script's own flags (before ``--ros-args``)."""
    import argparse
    from biped_sim.ros.discovery import add_discovery_arguments

    class OneLineParser(argparse.ArgumentParser):
        """A bad flag: one line ``prog: error: ...`` and exit 2 (no usage block)."""

        def error(self, message: str) -> None:
            sys.stderr.write(f"{self.prog}: error: {message}\n")
            raise SystemExit(2)
    parser = OneLineParser(
        prog=prog, description=description,
        usage=f"{prog} [--discovery {{localhost,subnet}}] [--static-peers 'IP;IP'] "
              "[--ros-args -p NAME:=VALUE ... --params-file FILE]",
        epilog="ROS parameters: `ros2 param describe`, the parameter table in the README or "
               "msg_configs/*.yaml; on several hosts give every node --discovery subnet. "
               f"Example (with biped-record): {prog} --ros-args --params-file "
               "msg_configs/paper_period1.yaml -p wait_for:=[biped_recorder]")
    add_discovery_arguments(parser)
    return parser


def run_node(make_node: Callable[[Any], Any], argv: Optional[Sequence[str]], prog: str,
             parser=None) -> int:
    """``main()`` of a node console script (``ros2 run``-style, accepts ``--ros-args``).

    Exit codes: 0 when the node finished its job and the walk succeeded, 1 when the run ended
    badly (fall, timeout, a peer gone: the node logs why), 2 for a bad parameter or flag (one
    line), 128 + n on a stop signal n (130 SIGINT, 143 SIGTERM, 129 SIGHUP, 131 SIGQUIT).
    After its job the node is spun until ``node.flushed()`` (what it published has reached
    the recorder) or ``node.flush_timeout`` wall seconds.
    """
    from rclpy.executors import ExternalShutdownException
    from biped_sim.ros.discovery import apply_discovery
    ours, ros_argv = split_ros_args(sys.argv if argv is None else argv)
    parser = parser or node_cli(prog, f"ROS 2 node {prog} of the biped_walker stack")
    opts = parser.parse_args(ours)
    apply_discovery(opts.discovery, opts.static_peers)
    from biped_sim.model.params_file import ParamsFileError
    from rclpy.exceptions import ParameterException
    stop = StopFlag().install()
    die_with_parent()
    try:
        ctx = init_node_context(ros_argv, env_domain_id())
    except (ParamError, ParamsFileError) as exc:
        sys.stderr.write(f"{prog}: error: {exc}\n")
        return 2
    node = executor = None
    code = 1                            # until the run says otherwise
    try:
        try:
            node = make_node(ctx)
        except (ParamError, ParameterException) as exc:
            sys.stderr.write(f"{prog}: error: {str(exc).splitlines()[0]}\n")
            code = 2
            return code
        except SetupError as exc:
            sys.stderr.write(f"{prog}: error: {exc}\n")
            return code
        executor = make_executor(ctx)
        executor.add_node(node)
        peer_gone = getattr(node, "peer_gone", lambda: False)
        with HangGuard(prog, "the node's loop", exit_code=code) as guard:
            spin_until(executor, lambda: node.finished or peer_gone(), stop, tick=guard.beat)
            if stop:
                node.stop(f"stopped by {stop.signal}")
                code = contract.signal_exit_code(stop.signal)
            else:
                code = 0 if getattr(node, "succeeded", True) else 1
            spin_until(executor, node.flushed, None, timeout=node.flush_timeout,
                       tick=guard.beat)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    finally:
        teardown(ctx, [node], executor, exit_code=code, prog=prog)
    return code
