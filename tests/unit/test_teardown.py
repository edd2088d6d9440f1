"""``node_support.teardown`` and ``HangGuard``: nothing of a console script hangs forever.

A DDS thread that never joins (seen once in CI: a simulator whose walk had ended ``done``
hung 120 s in its teardown) must cost at most ``TEARDOWN_GRACE_S``; the process then prints
every thread's stack and exits with the run's code. Each case runs in a child process
(domain id 96) with the grace cut to 0.5 s; no wall time is asserted, only exit codes and
what the process printed.

The same guard bounds every loop of the stack (a node's spin, the recorder's loop, the parent of
a ``--processes`` run): one ``--processes`` run in 20 with a SIGKILLed foreign reader once hung
in the parent's drain and never exited (issue 9). Those cases run with ``seconds`` 0.5.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOMAIN = 96

PRELUDE = textwrap.dedent(f"""
    import sys, time
    sys.path.insert(0, {str(ROOT)!r})
    from biped_sim.ros import node_support
    node_support.TEARDOWN_GRACE_S = 0.5
    ctx = node_support.init_context([], {DOMAIN})
    import rclpy
    node = rclpy.create_node("teardown_probe", context=ctx)
""")


def run_child(body: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               AMENT_PREFIX_PATH=os.environ.get("AMENT_PREFIX_PATH", sys.prefix))
    return subprocess.run([sys.executable, "-c", PRELUDE + textwrap.dedent(body)], env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_a_normal_teardown_destroys_the_context_and_keeps_the_code():
    done = run_child("""
        node_support.teardown(ctx, [node], exit_code=3, prog="probe")
        from rclpy._rclpy_pybind11 import InvalidHandle
        try:
            ctx.ok()
        except InvalidHandle:                 # destroyed, not only shut down
            print("context down")
        raise SystemExit(3)
    """)
    assert done.returncode == 3, done.stderr
    assert "context down" in done.stdout
    assert "did not end" not in done.stderr



@pytest.mark.parametrize("code", [0, 1, 143])
def test_a_hung_teardown_exits_with_the_runs_code_and_the_stacks(code):
    done = run_child(f"""
        class Hung:
            def destroy_node(self):
                while True:
                    time.sleep(1)
        node_support.teardown(ctx, [node, Hung()], exit_code={code}, prog="probe")
        print("not reached")
    """)
    assert done.returncode == code, done.stderr
    assert "not reached" not in done.stdout
    assert "probe: the ROS 2 shutdown did not end within 0.5 s" in done.stderr, done.stderr
    assert f"exiting with the run's code {code}" in done.stderr
    assert "destroy_node" in done.stderr, "no stack of the hung thread"


def test_a_teardown_that_holds_the_gil_still_ends():
    """No Python thread can run while a native call holds the GIL; faulthandler's own thread
    (no GIL) then dumps the stacks and exits 1."""
    done = run_child("""
        import re
        class Hung:
            def destroy_node(self):
                re.match(r"(a+)+$", "a" * 60 + "b")       # backtracks for ages, GIL held
        node_support.teardown(ctx, [Hung()], exit_code=0, prog="probe")
        print("not reached")
    """)
    assert done.returncode == 1, done.stderr
    assert "not reached" not in done.stdout
    assert "Timeout" in done.stderr and "destroy_node" in done.stderr, done.stderr


def test_a_library_teardown_that_hangs_prints_the_stacks_and_waits():
    """Without an exit code (a library call, e.g. inside pytest) a hang never kills the
    process: it prints the stacks once and goes on waiting (here: ends after 2 s)."""
    done = run_child("""
        class Slow:
            def destroy_node(self):
                time.sleep(2.0)
        node_support.teardown(ctx, [Slow(), node])
        print("returned")
    """)
    assert done.returncode == 0, done.stderr
    assert "returned" in done.stdout
    assert done.stderr.count("the ROS 2 shutdown did not end within 0.5 s") == 1, done.stderr
    assert re.search(r"(^|\n)the ROS 2 shutdown", done.stderr), "no prog: no prefix"
    assert "exiting" not in done.stderr
    assert "destroy_node" in done.stderr, done.stderr


GUARD = textwrap.dedent(f"""
    import sys, time
    sys.path.insert(0, {str(ROOT)!r})
    from biped_sim.ros import node_support
    def hung_call():
        while True:
            time.sleep(1)
""")


def run_guarded(body: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", GUARD + textwrap.dedent(body)],
                          capture_output=True, text=True, timeout=timeout)


def test_a_loop_that_stops_coming_round_ends_with_its_code_and_the_stacks():
    done = run_guarded("""
        with node_support.HangGuard("probe", "the probe loop", 0.5, exit_code=1) as g:
            for _ in range(20):
                g.beat()
                time.sleep(0.01)
            hung_call()
        print("not reached")
    """)
    assert done.returncode == 1, done.stderr
    assert "not reached" not in done.stdout
    assert ("probe: the probe loop made no progress for 0.5 s (a call into ROS 2 / DDS that "
            "does not return); exiting with the run's code 1; stacks:") in done.stderr, done.stderr
    assert "hung_call" in done.stderr, "no stack of the hung loop"


def test_a_loop_that_keeps_coming_round_is_left_alone():
    """Beats every 10 ms for 6 s under a 1 s bound, longer than faulthandler's first arming
    (1 + 0.25 + REARM_S + BACKSTOP_S = 4.25 s), so the beats must re-arm it: no line, and the
    block's end disarms the timer too (the process then sleeps past it and exits 0)."""
    done = run_guarded("""
        with node_support.HangGuard("probe", "the probe loop", 1.0, exit_code=1) as g:
            t_end = time.monotonic() + 6.0
            while time.monotonic() < t_end:
                g.beat()
                time.sleep(0.01)
        time.sleep(1.25 + node_support.REARM_S + node_support.BACKSTOP_S + 0.5)
        print("done")
    """)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "done"
    assert done.stderr == ""


def test_a_loop_that_holds_the_gil_still_ends():
    """The guard's thread cannot run; faulthandler's C thread dumps and exits 1."""
    done = run_guarded("""
        import re
        with node_support.HangGuard("probe", "the probe loop", 0.5, exit_code=0) as g:
            g.beat()
            re.match(r"(a+)+$", "a" * 60 + "b")           # backtracks for ages, GIL held
        print("not reached")
    """)
    assert done.returncode == 1, done.stderr
    assert "not reached" not in done.stdout
    assert "Timeout" in done.stderr and "made no progress" not in done.stderr, done.stderr


def test_a_library_guard_writes_once_and_waits():
    """Without an exit code (the library's ``run()``, e.g. inside pytest) a stall is reported
    once; the loop then comes round again and the caller's process goes on."""
    done = run_guarded("""
        with node_support.HangGuard("probe", "the probe loop", 0.5) as g:
            g.beat()
            time.sleep(1.5)                   # a stall, not a hang
            g.beat()
        print("returned")
    """)
    assert done.returncode == 0, done.stderr
    assert "returned" in done.stdout
    assert done.stderr.count("probe: the probe loop made no progress for 0.5 s") == 1, done.stderr
    assert "exiting" not in done.stderr and "Timeout" not in done.stderr, done.stderr


def test_a_library_guard_leaves_the_hosts_faulthandler_timer_alone():
    """faulthandler has one timer per process. A library guard must neither take over nor
    cancel the host's (pytest's faulthandler_timeout): here the host's 2 s timer, armed
    before the guard, still ends the process after the guarded block."""
    done = run_guarded("""
        import faulthandler
        faulthandler.dump_traceback_later(2.0, exit=True)
        with node_support.HangGuard("probe", "the probe loop", 0.5) as g:
            for _ in range(30):
                g.beat()
                time.sleep(0.01)
        time.sleep(10)
        print("not reached")
    """)
    assert done.returncode == 1, done.stderr
    assert "not reached" not in done.stdout
    assert "Timeout (0:00:02)" in done.stderr, done.stderr


# -- a publish that stalls is named; the recorder of `run` takes the run's own bounds ------------
class _Pub:
    topic_name = "/joint_states"

    def __init__(self, delay=0.0, error=None):
        self.delay, self.error = delay, error

    def publish(self, msg):
        time.sleep(self.delay)
        if self.error:
            raise RuntimeError(self.error)


def test_a_stalled_publish_is_logged_with_its_likely_cause(monkeypatch):
    from biped_sim.ros import node_support
    monkeypatch.setattr(node_support, "SLOW_PUBLISH_S", 0.5)
    errors, slow = [], []
    assert node_support.publish_or_report(_Pub(), None, errors.append, slow.append)
    assert slow == [] and errors == []
    assert node_support.publish_or_report(_Pub(delay=1.0), None, errors.append, slow.append)
    assert errors == [] and len(slow) == 1, slow
    assert re.match(r"publishing on /joint_states took \d+\.\d s: Fast DDS blocked", slow[0]), slow
    assert "shared-memory port of a reader that died" in slow[0]
    assert not node_support.publish_or_report(_Pub(error="cannot publish data\nat rcl.c:1"),
                                              None, errors.append, slow.append)
    assert errors == ["publishing on /joint_states failed: cannot publish data"], errors


def test_runs_recorder_takes_the_runs_command_and_startup_timeouts():
    """A --command-timeout of 45 s left run's recorder ending a stalled walk after the
    default's 20 s of silence (found with a SIGKILLed foreign reader, issue 9)."""
    from biped_sim.app.run import _recorder_timeouts
    from biped_sim.model.params import RunSettings
    got = _recorder_timeouts(RunSettings(command_timeout=45.0, startup_timeout=7.0))
    assert got == {"startup_timeout": 7.0, "silence_timeout": 90.0}


def test_runs_teardown_bound_keeps_the_runs_code_or_the_error_in_flight():
    """``run``'s bound on its own teardown: the console script's ends a hung teardown with
    the report's code (3: the walk fell), or, with an error on its way to the user, with that
    error's code (2 for a bad input, as ``biped-walk run`` exits) and its line; disarmed after
    the teardown either way (the summary follows). A library's guard gives no bound at all."""
    from biped_sim.app.run import RunError, RunReport, _teardown_bound
    from biped_sim.ros.node_support import HangGuard
    console = HangGuard("biped-walk run", "the walk's loop", exit_code=1)
    fell = RunReport(state="fell")
    assert _teardown_bound(console, fell) == dict(exit_code=3, prog="biped-walk run",
                                                  keep_armed=False)
    try:
        raise RunError("bag /x: exists (--overwrite replaces it)")
    except RunError:
        bound = _teardown_bound(console, fell)
    assert bound == dict(exit_code=2, prog="biped-walk run", keep_armed=False,
                         after="bag /x: exists (--overwrite replaces it)"), bound
    try:
        raise KeyError("boom")
    except KeyError:
        assert _teardown_bound(console, fell)["exit_code"] == 1
    assert _teardown_bound(HangGuard("biped-walk run", "the walk's loop"), fell) == {}
