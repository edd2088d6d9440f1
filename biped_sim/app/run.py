"""``biped-walk run``: simulator, controller and recorder together (a composition root).

One process by default (three nodes on one private Context and the C++ EventsExecutor), or
with ``processes=True`` the simulator and the controller as separate OS processes
(``python -m biped_sim.ros.simulator_node --ros-args --params-file ...``) talking over DDS with
the recorder in this process. The bag is finalized on every exit path: the end of the
walk, a fall, a command timeout, SIGINT/SIGTERM, a child process that dies, an exception.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import yaml

from biped_sim.bag import contract
from biped_sim.bag.format import BagError
from biped_sim.bag.writer import check_bag_path
from biped_sim.app.cliutil import CountProgress, pid_alive
from biped_sim.model.params import RunSettings, WalkerParams


class RunError(Exception):
    """A bad run input (params file, bag path, domain id): one line for the user."""


#: what ``biped-walk run`` reports as a bad input: one line and exit code 2 (``usage_error``)
INPUT_ERRORS = (RunError, ValueError)


@dataclass
class RunReport:
    state: str = "not started"           # done, fell, timeout, stopped, error
    message: str = ""
    steps_walked: int = 0
    fall_step: Optional[int] = None
    bag: Optional[str] = None
    bag_note: Optional[str] = None
    published: dict[str, int] = field(default_factory=dict)
    recorded: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    sim_s: float = 0.0
    signal: Optional[str] = None
    hint: Optional[str] = None           # what to try instead (e.g. after a fall of the paper law)
    foxglove: Optional[tuple[str, int]] = None   # where the live view was served
    noise: dict = field(default_factory=dict)    # the noise fields that are on, and the seed

    @property
    def exit_code(self) -> int:
        if self.signal:
            return contract.signal_exit_code(self.signal)
        return {"done": 0, "fell": 3}.get(self.state, 1)

    def to_json(self) -> dict[str, Any]:
        return dict(state=self.state, message=self.message, steps_walked=self.steps_walked,
                    fall_step=self.fall_step, bag=self.bag, bag_note=self.bag_note,
                    published=self.published, recorded=self.recorded, wall_s=self.wall_s,
                    sim_s=self.sim_s, real_time_factor=(self.sim_s / self.wall_s
                                                        if self.wall_s > 0 else None),
                    signal=self.signal, hint=self.hint,
                    foxglove=(f"ws://{self.foxglove[0]}:{self.foxglove[1]}" if self.foxglove
                              else None), noise=self.noise)


# -- inputs ------------------------------------------------------------------------------
def node_parameters(params: WalkerParams, settings: RunSettings, recorder: bool = False,
                    wait_for: Sequence[str] = ()) -> dict[str, dict[str, Any]]:
    """Each node's ROS parameters (what the params file of a ``--processes`` run holds).

    With ``recorder``, the simulator and the controller wait for the recorder (``wait_for``);
    the simulator also waits for the nodes of ``wait_for`` (e.g. the Foxglove bridge: it then
    gets every message from step 0, the sample streams up to the relay's ``relay_rate``).
    """
    w, r = params.as_dict(), settings.as_dict()
    sim = {k: w[k] for k in contract.SIMULATOR_FIELDS} | r
    # no use_sim_time for the controller: it never reads its ROS clock (its timers are steady,
    # its stamps are those of the messages it answers), and with it rclpy's TimeSource would
    # take every /clock message, about 60 a step (README, benchmark of the ROS 2 walk)
    ctl = {k: w[k] for k in contract.CONTROLLER_FIELDS} | {
        k: r[k] for k in ("integrator_step", "startup_timeout", "command_timeout")}
    if recorder:
        sim["wait_for"] = [contract.RECORDER_NODE]          # two lists: one would become a YAML
        ctl["wait_for"] = [contract.RECORDER_NODE]          # alias, which rcl does not parse
    if wait_for:
        sim["wait_for"] = list(sim.get("wait_for", [])) + list(wait_for)
    return {contract.SIMULATOR_NODE: sim, contract.CONTROLLER_NODE: ctl}


# -- running -----------------------------------------------------------------------------
def run(params: WalkerParams, settings: RunSettings, *, bag: Optional[str] = None,
        processes: bool = False, domain_id: int = 0, progress: Optional[bool] = None,
        compression: str = "zstd", stop=None, overwrite: bool = False,
        foxglove: Optional[tuple[str, int]] = None,
        hang_exit_code: Optional[int] = None) -> RunReport:
    """Walk ``settings.steps`` steps through the ROS nodes; record to ``bag`` if given (an
    existing file only with ``overwrite``: refused here, before any node starts); with
    ``foxglove`` (host, port) a Foxglove bridge serves the walk live
    (:mod:`biped_sim.ros.foxglove_bridge`) and the simulator waits for it.

    The walk's loop is bounded (:class:`~biped_sim.ros.node_support.HangGuard`): should it
    not come round for ``LOOP_STALL_S`` (a call into DDS that never returns), every thread's
    stack goes to stderr and, with ``hang_exit_code`` (the console script's), the process
    ends with it; the bag then holds what was flushed, as after a SIGKILL. With
    ``hang_exit_code`` the ROS 2 teardown after the walk is bounded too
    (:func:`~biped_sim.ros.node_support.teardown`): should it hang, the process ends with the
    run's own code (:attr:`RunReport.exit_code`, final by then) and the stacks, without the
    summary; as a library (None) a hang there only prints the stacks."""
    from biped_sim.ros import node_support
    if stop is None:
        stop = node_support.StopFlag().install()
    if bag is not None:
        try:
            bag = check_bag_path(bag, overwrite)
            if overwrite and os.path.lexists(bag):
                os.unlink(bag)           # the recorder then creates it anew (O_EXCL)
        except (BagError, OSError) as exc:
            raise RunError(str(exc)) from None
    if foxglove is not None:
        from biped_sim.app.live import LiveError, check_port
        try:
            check_port(*foxglove)
        except LiveError as exc:
            raise RunError(str(exc)) from None
    t0 = time.monotonic()
    report = RunReport(bag=bag, foxglove=foxglove, noise=params.noise_on())
    bar = CountProgress("walking", settings.steps, "steps", progress)
    guard = node_support.HangGuard("biped-walk run", "the walk's loop",
                                   exit_code=hang_exit_code)
    try:
        if processes:
            _run_processes(params, settings, bag, domain_id, bar, compression, stop, report,
                           guard)
        else:
            _run_in_process(params, settings, bag, domain_id, bar, compression, stop, report,
                            guard)
    finally:
        bar.done()
        report.wall_s = time.monotonic() - t0
    report.hint = fall_hint(params, report.state)
    return report


def fall_hint(params: WalkerParams, state: str) -> Optional[str]:
    """Why a walk under the paper's torque law falls, and what walks instead (issue 10: the
    first example of ``run --help`` fell at step 13 without a word)."""
    if state != "fell" or params.torque_law == "exact":
        return None
    return (f"the torque law '{params.torque_law}' ((11)-(12), built on the linear model) is "
            "not exact: on the linear plant it leaves the stride map's theta0 direction "
            "unstable (multiplier -17.17), on the cubic and nonlinear plants the swing leg "
            "misses +beta/2 (README 'Plant x law'); --law exact walks the period-1 gait")


def _parameters_record(params: WalkerParams, settings: RunSettings, processes: bool,
                       domain_id: int) -> dict[str, Any]:
    rec: dict[str, Any] = dict(params.as_dict())
    rec.update(settings.as_dict())
    rec.update(mode="processes" if processes else "one process", domain_id=domain_id,
               command=" ".join(sys.argv))
    return rec


def _recorder_timeouts(settings: RunSettings) -> dict[str, float]:
    """The recorder's bounds from the run's own settings (``--startup-timeout``,
    ``--command-timeout``), as ``biped-record`` takes them from its flags: a longer
    command_timeout must not leave the recorder ending a stalled walk after the default's."""
    from biped_sim.ros.recorder_node import silence_timeout_for
    return dict(startup_timeout=settings.startup_timeout,
                silence_timeout=silence_timeout_for(settings.command_timeout))


def _overrides(values: dict[str, Any]):
    from rclpy.parameter import Parameter
    return [Parameter(k, value=v) for k, v in values.items()]


def _finish_report(report: RunReport, outcome: dict[str, Any], recorder, sim_t_s: float) -> None:
    if outcome:
        report.state = outcome.get("state", report.state)
        report.message = outcome.get("message", "")
        report.steps_walked = int(outcome.get("steps_walked", 0))
        fs = outcome.get("fall_step")
        report.fall_step = int(fs) if fs not in (None, "", "None") else None
        report.published = {k: int(v) for k, v in outcome.get("published", {}).items()}
    if recorder is not None and recorder.final:
        report.published = recorder.published_counts()
    if recorder is not None:
        report.recorded = dict(recorder.counts)
        report.bag_note = recorder.end_note
    report.sim_s = sim_t_s


def _run_in_process(params, settings, bag, domain_id, bar, compression, stop, report,
                    guard) -> None:
    from biped_sim.ros import node_support
    from biped_sim.ros.recorder_node import RecorderNode
    from biped_sim.ros.simulator_node import SimulatorNode
    from biped_controller.controller_node import ControllerNode
    ctx = node_support.init_context([], domain_id)
    nodes = []
    ex = None
    recorder = None
    sim = ctl = None
    try:
        per_node = node_parameters(params, settings, recorder=bag is not None,
                                   wait_for=[contract.FOXGLOVE_NODE] if report.foxglove else [])
        if report.foxglove:
            from biped_sim.ros.foxglove_bridge import FoxgloveBridge
            host, port = report.foxglove
            nodes.append(FoxgloveBridge(context=ctx, host=host, port=port))
            report.foxglove = (host, nodes[-1].port)        # port 0: the one it got
        if bag is not None:
            recorder = RecorderNode(bag, context=ctx, compression=compression,
                                    parameters=_parameters_record(params, settings, False, domain_id),
                                    **_recorder_timeouts(settings))
        sim = SimulatorNode(context=ctx,
                            parameter_overrides=_overrides(per_node[contract.SIMULATOR_NODE]))
        ctl = ControllerNode(context=ctx,
                             parameter_overrides=_overrides(per_node[contract.CONTROLLER_NODE]))
        nodes += [sim, ctl]
        ex = node_support.make_executor(ctx)
        for n in nodes:
            ex.add_node(n)

        def done() -> bool:
            bar.update(sim.k)
            if recorder is None:
                return sim.finished and ctl.finished
            if not sim.finished:
                recorder.drain(0.01)
                return False
            return recorder.poll()      # complete: both final statuses and every message

        with guard:
            node_support.spin_until(ex, done, stop, poll=0.1, tick=guard.beat)
            if stop:
                report.signal = stop.signal
                sim.stop(f"stopped by {stop.signal}")
                if recorder is not None:
                    node_support.spin_until(ex, recorder.poll, None, timeout=2.0, poll=0.05,
                                            tick=guard.beat)
        bar.update(sim.k, force=True)
    finally:
        if recorder is not None:
            recorder.close(None if recorder.final else "the run ended before the simulator's "
                           "final status")
        if sim is not None:
            _finish_report(report, sim.outcome, recorder, sim.t_n * sim.units.time)
            if ctl is not None and recorder is None:
                for topic, n in ctl.published.items():
                    report.published[topic] = report.published.get(topic, 0) + n
        for n in nodes:
            if getattr(n, "server", None) is not None:
                n.stop()                                # the Foxglove server
        node_support.teardown(ctx, [*nodes, recorder], ex, **_teardown_bound(guard, report))


def _teardown_bound(guard, report: RunReport) -> dict[str, Any]:
    """The teardown's bound: a console script's (its guard has an exit code) ends a hung
    teardown with the run's own code, or with the code and the line of the error in flight
    (2 for a bad input, as ``biped-walk run`` gives it); a library's only prints. Disarmed
    after the teardown: the console script still prints its summary."""
    if guard.exit_code is None:
        return {}
    exc = sys.exc_info()[1]
    if exc is None:
        return dict(exit_code=report.exit_code, prog=guard.prog, keep_armed=False)
    code = 2 if isinstance(exc, INPUT_ERRORS) else 1
    return dict(exit_code=code, prog=guard.prog, keep_armed=False,
                after=str(exc) or type(exc).__name__)


def _run_processes(params, settings, bag, domain_id, bar, compression, stop, report,
                   guard) -> None:
    """The ``--processes`` run: the recorder here, the simulator and the controller as child
    processes (:func:`_start_children`) over DDS; followed until the walk ends
    (:func:`_walk_done`) or ``stop``, then the children are reaped and the report filled in."""
    from biped_sim.ros import node_support
    from biped_sim.ros.recorder_node import RecorderNode
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1",
               **{node_support.PARENT_PID_VAR: str(os.getpid())})
    _sweep_temp_files()
    # Without --bag the recorder still runs, into a temporary file: it is how this process
    # sees the walk (progress, the final statuses, the counts) across the process boundary.
    scratch = None
    if bag is None:
        fd, scratch = tempfile.mkstemp(suffix=".mcap", prefix=_temp_prefix())
        os.close(fd)
        bag = scratch
    params_file = write_params_file(node_parameters(
        params, settings, recorder=True,
        wait_for=[contract.FOXGLOVE_NODE] if report.foxglove else []))
    ctx = recorder = None
    children: list[subprocess.Popen] = []
    try:
        # the children first: their imports (0.4-0.5 s) overlap this process's DDS start
        _start_children(params_file, env, report.foxglove, children)
        sim_proc = children[0]
        ctx = node_support.init_context([], domain_id)
        recorder = RecorderNode(bag, context=ctx, compression=compression,
                                parameters=_parameters_record(params, settings, True, domain_id),
                                overwrite=scratch is not None,      # mkstemp made the scratch
                                **_recorder_timeouts(settings))
        with guard:
            while not _walk_done(sim_proc, recorder, bar) and not stop:
                guard.beat()
                time.sleep(0.005)
            if stop:
                report.signal = stop.signal
                for ch in children:
                    if ch.poll() is None:
                        ch.send_signal(signal.Signals[stop.signal])     # the same stop signal
                _wait(recorder.poll, 3.0)
        if report.foxglove is not None and children[-1].poll() is None:
            children[-1].terminate()            # the bridge serves until told to stop
        _reap(children)
        _finish_report(report, _processes_outcome(recorder, sim_proc, stop), recorder,
                       recorder.sim_s)
    finally:
        _stop_children(children)
        if recorder is not None:
            recorder.close("the run ended before the simulator's final status")
            report.recorded = dict(recorder.counts)
            report.bag_note = report.bag_note or recorder.end_note
        os.unlink(params_file)                  # before a teardown that could hang
        if scratch is not None:
            os.unlink(scratch)
            report.bag_note = None
        if ctx is not None:
            node_support.teardown(ctx, [recorder], **_teardown_bound(guard, report))


_TEMP_PREFIX = "biped_run_"


def _temp_prefix() -> str:
    """Temporary files of a ``--processes`` run are named after its pid (see the sweep)."""
    return f"{_TEMP_PREFIX}{os.getpid()}_"


def _sweep_temp_files() -> None:
    """Remove the temporary files of ``--processes`` runs whose process is gone (a run
    SIGKILLed cannot remove its own; its children die with it, see die_with_parent)."""
    folder = tempfile.gettempdir()
    for name in os.listdir(folder):
        pid = name[len(_TEMP_PREFIX):].split("_", 1)[0]
        if not (name.startswith(_TEMP_PREFIX) and pid.isdigit()) or pid_alive(int(pid)):
            continue
        try:
            os.unlink(os.path.join(folder, name))
        except OSError:
            pass


def write_params_file(per_node: dict[str, dict[str, Any]]) -> str:
    """A temporary params file (``/<node>: ros__parameters:`` per key of ``per_node``; ``**``
    for every node), named after this process so that a sweep removes it once the process is
    gone (:func:`_sweep_temp_files`); its path. The caller removes it."""
    tmp = tempfile.NamedTemporaryFile("w", suffix=".yaml", prefix=_temp_prefix(), delete=False)
    with tmp:
        yaml.safe_dump({f"/{n}": {"ros__parameters": v} for n, v in per_node.items()}, tmp)
    return tmp.name


def _start_children(params_file: str, env: dict[str, str],
                    foxglove: Optional[tuple[str, int]], children: list[subprocess.Popen]) -> None:
    """The simulator and the controller node as OS processes (the simulator first), and
    with ``foxglove`` the bridge (``biped-foxglove``; it ends with SIGTERM after the walk),
    appended to ``children`` one by one: should a later start fail, the caller still has the
    ones that started (:func:`_stop_children`)."""
    for module in ("biped_sim.ros.simulator_node", "biped_controller.controller_node"):
        children.append(subprocess.Popen(
            [sys.executable, "-m", module, "--ros-args", "--params-file", params_file,
             "--log-level", "warn"], env=env, start_new_session=True))
    if foxglove is not None:
        from biped_sim.app.live import start_bridge
        children.append(start_bridge(*foxglove, env))


def _stop_children(children: list[subprocess.Popen], grace: float = 3.0) -> None:
    """End the children still running when a run ends early (an error here, a stop): SIGTERM
    first (a node then ends its walk and leaves the DDS graph cleanly), SIGKILL after ``grace``
    seconds. After a normal end they have all exited already (:func:`_reap`)."""
    running = [ch for ch in children if ch.poll() is None]
    for ch in running:
        ch.terminate()
    _reap(running, grace)


def _walk_done(sim_proc: subprocess.Popen, recorder, bar: CountProgress) -> bool:
    """One look at a ``--processes`` walk: True once the recorder has it all, or the simulator
    process is gone (then its last messages get 2 s, and the bag is closed with a note)."""
    bar.update(recorder.steps_recorded)
    if recorder.poll():
        return True
    if sim_proc.poll() is None:
        return False
    if not recorder.poll():
        _wait(recorder.poll, 2.0)
        if not recorder.closed:
            recorder.close(f"the simulator process exited (code {sim_proc.returncode}) "
                           "before its final status was recorded")
    return True


def _reap(children: list[subprocess.Popen], timeout: float = 10.0) -> None:
    """Wait for every child process; kill one still running after ``timeout`` seconds."""
    for ch in children:
        try:
            ch.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            ch.kill()
            ch.wait()


def _processes_outcome(recorder, sim_proc: subprocess.Popen, stop) -> dict[str, Any]:
    """The simulator's outcome as the recorder saw it (its final status), else from the exit."""
    if recorder.final:
        f = recorder.final
        return dict(state=f.get("state"), message=f.get("message", ""),
                    steps_walked=int(f.get("steps_walked", 0)),
                    fall_step=(int(f["step"]) if f.get("state") == "fell" else None),
                    published=recorder.published_counts())
    return dict(state="stopped" if stop else "error",
                message=f"simulator exit code {sim_proc.returncode}",
                steps_walked=recorder.steps_recorded)


def _wait(done, timeout: float, poll: float = 0.005) -> bool:
    t_end = time.monotonic() + timeout
    while not done():
        if time.monotonic() > t_end:
            return False
        time.sleep(poll)
    return True


def format_report(report: RunReport) -> str:
    lines = [f"run: {report.state} after {report.steps_walked} steps"
             + (f" - {report.message}" if report.message else "")]
    if report.noise:
        lines.append("noise: " + ", ".join(f"{k} {v:g}" for k, v in report.noise.items()))
    if report.fall_step is not None:
        lines.append(f"fall: at step {report.fall_step}")
    if report.hint:
        lines.append(f"hint: {report.hint}")
    rtf = report.sim_s / report.wall_s if report.wall_s > 0 and report.sim_s > 0 else None
    lines.append(f"wall time: {report.wall_s:.2f} s" + (f", sim time {report.sim_s:.2f} s, "
                                                        f"real-time factor {rtf:,.0f}" if rtf else ""))
    if report.foxglove:
        host, port = report.foxglove
        lines.append(f"foxglove: served on ws://{host}:"
                     + (str(port) if port else "<a free port: the biped_foxglove log line>"))
    if report.bag:
        size = os.path.getsize(report.bag) if os.path.exists(report.bag) else 0
        lines.append(f"bag: {report.bag} ({size / 1e6:.2f} MB)"
                     + (f" - note: {report.bag_note}" if report.bag_note else ""))
    topics = [t.name for t in contract.recorded_topics()]
    if report.published or report.recorded:
        lines.append(f"  {'topic':<20} {'published':>10} {'recorded':>10}")
        for t in topics:
            pub = report.published.get(t)
            rec = report.recorded.get(t)
            lines.append(f"  {t:<20} {'-' if pub is None else pub:>10} {'-' if rec is None else rec:>10}")
    return "\n".join(lines)
