"""``biped-walk run`` end to end: the real entrypoint in subprocesses, signals and faults.

Tier 3 of the test plan. The runs of this module (``scenarios``) are started together with the
other e2e runs by the session fixture ``runs`` (tests/e2e/conftest.py, :mod:`e2e_runs`) and
each test asserts on its own; reference values come from the core's reference walker (no
middleware). Domain ids: 8, 9, 19, 25-27, 30-35, 72-78, 99, 158, 159 (one per run).
"""
from __future__ import annotations

import json
import sys
import signal
import subprocess
import textwrap
import time

import numpy as np
import pytest

from biped_sim.bag.reader import open_bag
from biped_sim.model.params import WalkerParams

from e2e_runs import (EXE, ROUND_TRIP, Proc, Scenario, assert_complete_bag, env,
                      reference, run_argv, signal_child, step_start_states)

LONG = ["--steps", "1000000", "--law", "exact"]       # a walk that only a signal or fault ends
# every stop signal (contract.STOP_SIGNALS), in one process and with --processes, and its
# domain id (the runs go on concurrently in the background, SLOTS at a time)
SIGNAL_DOMAINS = {(signal.SIGINT, False): 30, (signal.SIGTERM, False): 31,
                  (signal.SIGINT, True): 32, (signal.SIGTERM, True): 33,
                  (signal.SIGHUP, False): 72, (signal.SIGHUP, True): 73,
                  (signal.SIGQUIT, False): 74, (signal.SIGQUIT, True): 75}
SIGNALS = list(SIGNAL_DOMAINS)
SIGNAL_IDS = [sig.name + ("-processes" if processes else "") for sig, processes in SIGNALS]
COMPLETE_A = {"one-process": 117.0, "processes": 118.5}      # two runs at once, two gains
SIMULATOR = "biped_sim.ros.simulator_node"
CONTROLLER = "biped_controller.controller_node"


def scenarios(tmp) -> list[Scenario]:
    """Every run of this module (``expect_s``: about how long each takes alone)."""
    def paced_child(name, domain, module, sig, expect_s, *extra):
        bag = tmp / f"{name}.mcap"
        return Scenario(name, [Proc(run_argv(domain, "--processes", *LONG, "--real-time", "20",
                                             "--bag", str(bag), *extra), domain)],
                        bag=bag, min_bytes=100_000, action=signal_child(module, sig),
                        expect_s=expect_s)

    # command_timeout 3 s: short, so the killed controller is noticed soon; not shorter, as
    # the recorder's acknowledgements are held to the same bound (2 s lapsed once, loaded)
    out = [paced_child("controller-killed", 35, CONTROLLER, signal.SIGKILL, 24,
                       "--command-timeout", "3"),
           paced_child("simulator-sigterm", 34, SIMULATOR, signal.SIGTERM, 10),
           paced_child("controller-sigterm", 19, CONTROLLER, signal.SIGTERM, 9)]
    for (sig, processes), name in zip(SIGNALS, SIGNAL_IDS):
        domain = SIGNAL_DOMAINS[sig, processes]
        bag = tmp / f"{name}.mcap"
        argv = run_argv(domain, *LONG, "--real-time", "20", "--bag", str(bag),
                        *(["--processes"] if processes else []))
        out.append(Scenario(name, [Proc(argv, domain)],
                            bag=bag, min_bytes=200_000, expect_s=10 if processes else 5,
                            action=lambda pr, sig=sig: pr.send_signal(sig)))
    out.append(Scenario("complete", [
        Proc(run_argv(26 + i, "--steps", "50", "--bag", str(tmp / f"complete-{mode}.mcap"),
                      "--law", "exact", "--a", str(a), *(["--processes"] if i else [])), 26 + i)
        for i, (mode, a) in enumerate(COMPLETE_A.items())], expect_s=9))
    out.append(Scenario("processes-no-bag", [Proc(run_argv(8, "--steps", "20", "--law", "exact",
                                                           "--processes"), 8)], expect_s=8))
    killed = tmp / "killed.mcap"
    out.append(Scenario("recorder-sigkill", [Proc([*EXE, "run", "--domain-id", "9", *LONG,
                                                   "--bag", str(killed)], 9)],
                        bag=killed, min_bytes=1_500_000, action=lambda pr: pr.kill(), expect_s=5))
    return out


USES = {
    "test_run_leaves_a_complete_bag": ["complete"],
    "test_two_runs_at_once_do_not_interfere": ["complete"],
    "test_processes_without_a_bag_reports_the_walk": ["processes-no-bag"],
    "test_signal_to_run_finalizes_the_bag": SIGNAL_IDS,
    "test_sigterm_to_the_simulator_process_ends_the_run": ["simulator-sigterm"],
    "test_sigterm_to_the_controller_process_ends_the_run": ["controller-sigterm"],
    "test_controller_that_dies_times_out_and_the_bag_is_finalized": ["controller-killed"],
    "test_sigkill_during_recording_is_recovered_and_analyze_says_so": ["recorder-sigkill"],
}


# -- finished runs ------------------------------------------------------------------------------
def _bag_of(r: Proc) -> str:
    return r.argv[list(r.argv).index("--bag") + 1]


@pytest.mark.parametrize("mode", list(COMPLETE_A))
def test_run_leaves_a_complete_bag(runs, mode):
    s = runs["complete"].result()
    i = list(COMPLETE_A).index(mode)
    r = s.procs[i]
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["state"] == "done" and rep["steps_walked"] == 50, rep
    path = _bag_of(r)
    bag = assert_complete_bag(path, 50)
    params = WalkerParams(torque_law="exact", impulse_gain_a=COMPLETE_A[mode])
    x = step_start_states(path, params)
    np.testing.assert_allclose(x, reference(params, 50).x[:50], rtol=0, atol=ROUND_TRIP,
                               err_msg="x_k")
    assert bag.topics["/hip_torque_cmd"].count == 50, bag.topics["/hip_torque_cmd"]
    assert bag.topics["/heel_impulse_cmd"].count == 50


def test_two_runs_at_once_do_not_interfere(runs):
    """Two runs started together on two domain ids (one in one process, one in three), two
    impulse gains: each bag holds its own gait, so neither heard the other."""
    s = runs["complete"].result()
    for (mode, a), r in zip(COMPLETE_A.items(), s.procs):
        assert r.returncode == 0, r.stderr
        path = _bag_of(r)
        assert_complete_bag(path, 50)
        params = WalkerParams(torque_law="exact", impulse_gain_a=a)
        np.testing.assert_allclose(step_start_states(path, params), reference(params, 50).x[:50],
                                   rtol=0, atol=ROUND_TRIP,
                                   err_msg=f"run with a={a} ({mode}) heard the other run")


def test_processes_without_a_bag_reports_the_walk(runs):
    r = runs["processes-no-bag"].result().proc
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["state"] == "done" and rep["steps_walked"] == 20 and rep["bag"] is None, rep
    assert rep["recorded"]["step_summary"] == 20, rep


def test_bad_run_flags_are_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    impulse_gain_b: 3\n")
    for args, needle in ([["--steps", "-4"], "steps"], [["--publish-rate", "0"], "publish_rate"],
                         [["--params-file", str(bad)], "impulse_gain_b"],
                         [["--params-file", str(tmp_path / "none.yaml")], "none.yaml"],
                         [["--bag", str(tmp_path)], "directory"],
                         [["--domain-id", "999"], "999"]):
        r = subprocess.run([*EXE, "run", *args], capture_output=True, text=True, env=env(25),
                           timeout=60)
        assert r.returncode == 2, (args, r.returncode, r.stderr)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and needle in lines[0], (args, r.stderr)


@pytest.mark.parametrize("processes", [False, True], ids=["one-process", "processes"])
def test_an_existing_bag_is_never_overwritten_without_overwrite(tmp_path, processes):
    """Issue 10: a run that failed at start-up turned a 261,733-byte bag into an empty one.
    Now refused before any node starts (exit 2, one line, the file untouched); --overwrite
    replaces it with the new walk."""
    old = tmp_path / "v.mcap"
    old.write_bytes(b"an earlier bag" * 1000)
    mode = ["--processes"] if processes else []
    r = subprocess.run([*EXE, "run", "--steps", "5", "--law", "exact", "--startup-timeout",
                        "0.001", "--bag", str(old), *mode], capture_output=True, text=True,
                       env=env(25), timeout=60)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "--overwrite" in lines[0], r.stderr
    assert old.read_bytes() == b"an earlier bag" * 1000, "the existing bag was changed"
    r = subprocess.run([*EXE, "run", "--steps", "5", "--law", "exact", "--bag", str(old),
                        "--overwrite", "--json", *mode], capture_output=True, text=True,
                       env=env(25), timeout=120)
    assert r.returncode == 0, r.stderr
    assert_complete_bag(str(old), 5)


# -- signals and faults ---------------------------------------------------------------------------
def _stopped(s: Scenario):
    """(exit code, JSON report, bag) of a run that was signalled or lost a node."""
    r = s.result().proc
    try:
        rep = json.loads(r.stdout)
    except ValueError:
        raise AssertionError(f"{s.name}: no JSON report (exit {r.returncode}): {r.stderr[-2000:]}")
    return r.returncode, rep, open_bag(str(s.bag))


@pytest.mark.parametrize("sig,processes", SIGNALS, ids=SIGNAL_IDS)
def test_signal_to_run_finalizes_the_bag(runs, sig, processes):
    name = SIGNAL_IDS[SIGNALS.index((sig, processes))]
    code, rep, bag = _stopped(runs[name])
    assert code == 128 + sig, (code, runs[name].proc.stderr)          # as a shell reports it
    assert rep["state"] == "stopped", rep
    # with --processes the children get the same signal (they said SIGINT for a SIGTERM)
    assert f"stopped by {sig.name}" in rep["message"], rep
    assert not bag.recovered, bag.recovery_note
    assert bag.metadata["biped_walker/run"]["state"] == "stopped", bag.metadata["biped_walker/run"]
    assert bag.topics["/step_summary"].count == rep["steps_walked"], rep


def test_sigterm_to_the_simulator_process_ends_the_run(runs):
    """SIGTERM to a node process (the simulator child of a --processes run)."""
    code, rep, bag = _stopped(runs["simulator-sigterm"])
    assert rep["state"] == "stopped" and "SIGTERM" in rep["message"], rep
    assert not bag.recovered and bag.metadata["biped_walker/run"]["state"] == "stopped"


def test_sigterm_to_the_controller_process_ends_the_run(runs):
    code, rep, bag = _stopped(runs["controller-sigterm"])
    assert rep["state"] == "stopped" and \
        "biped_controller stopped (stopped by SIGTERM)" in rep["message"], rep
    assert not bag.recovered and bag.metadata["biped_walker/run"]["state"] == "stopped"


def test_controller_that_dies_times_out_and_the_bag_is_finalized(runs):
    """SIGKILL the controller child: the simulator's command timeout ends the run."""
    code, rep, bag = _stopped(runs["controller-killed"])
    assert rep["state"] == "timeout" and "controller died, stalled or cannot be reached" in rep["message"], rep
    assert code == 1, code
    assert not bag.recovered and bag.metadata["biped_walker/run"]["state"] == "timeout"


def test_sigkill_during_recording_is_recovered_and_analyze_says_so(runs):
    """A recorder killed with SIGKILL cannot finalize: the bag is read up to its last chunk."""
    s = runs["recorder-sigkill"].result()
    r = subprocess.run([*EXE, "analyze", str(s.bag), "--json"],
                       capture_output=True, text=True, env=env(9), timeout=120)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["recovered"] is True and rep["recovery_note"], rep.get("recovery_note")
    assert rep["steps"] > 10, rep["steps"]
    ref = reference(WalkerParams(torque_law="exact"), rep["steps"])
    np.testing.assert_allclose(rep["x"][:rep["steps"]], ref.x[:rep["steps"]], rtol=0,
                               atol=ROUND_TRIP, err_msg="x_k of the recovered part")



def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(c) for c in f.read().split()]
    except OSError:
        return []


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] == "Z"      # a zombie has exited
    except OSError:
        return True


def _until(cond, deadline: float, what: str) -> None:
    t_end = time.monotonic() + deadline
    while not cond():
        assert time.monotonic() < t_end, f"{what} within {deadline:g} s"
        time.sleep(0.05)


def test_children_die_with_a_sigkilled_parent_and_its_temp_files_are_swept(tmp_path):
    """Issue 10: a hangup orphaned the simulator and the controller of a --processes run:
    they walked on and cross-talked with the next run; the temporary params file stayed.
    Now the children get SIGTERM when the parent dies, however (prctl PR_SET_PDEATHSIG), and
    the next --processes run removes the files of runs whose process is gone."""
    run_env = dict(env(76), TMPDIR=str(tmp_path))
    parent = subprocess.Popen([*run_argv(76, *LONG, "--real-time", "20", "--processes")],
                              env=run_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _until(lambda: len(_children(parent.pid)) == 2, 60, "the two node processes")
        kids = _children(parent.pid)
        _until(lambda: any(tmp_path.glob(f"biped_run_{parent.pid}_*.yaml")), 60,
               "the run's temporary params file")
    finally:
        parent.kill()
        parent.wait()
    _until(lambda: all(_gone(k) for k in kids), 60, f"the children {kids} exit after the parent")
    assert list(tmp_path.glob(f"biped_run_{parent.pid}_*")), "nothing to sweep: no test"
    r = subprocess.run(run_argv(76, "--steps", "3", "--law", "exact", "--processes"),
                       env=run_env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert not list(tmp_path.glob("biped_run_*")), list(tmp_path.iterdir())


@pytest.fixture
def small_disk(tmp_path):
    """A 256 KiB tmpfs (the tests run as root, as CI does): a disk that fills mid-walk."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    assert r.returncode == 0, f"cannot mount a tmpfs (needs root): {r.stderr}"
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


@pytest.mark.parametrize("processes", [False, True], ids=["one-process", "processes"])
def test_a_full_disk_ends_the_run_with_one_line_and_a_readable_bag(small_disk, processes):
    """Issue 10: ENOSPC while recording gave two chained OSError tracebacks, exit 1, no
    summary. Now the run ends with its summary (the bag note says the disk is full), no
    traceback, a non-zero exit, and the bag holds the steps written before (recovered)."""
    bag = small_disk / "walk.mcap"
    domain = 78 if processes else 77
    r = subprocess.run(run_argv(domain, *LONG, "--bag", str(bag),
                                *(["--processes"] if processes else [])),
                       capture_output=True, text=True, env=env(domain), timeout=180)
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    assert r.returncode not in (0, 2), (r.returncode, r.stderr[-2000:])
    rep = json.loads(r.stdout)
    assert "No space left on device" in (rep["bag_note"] or ""), rep
    walked = open_bag(str(bag))
    assert walked.recovered and walked.topics["/step_summary"].count > 0, walked.recovery_note


#: the tail of a ``python -c`` program: ``biped-walk`` (its console entry) with what a patch
#: above it changed
ENTRY = """
sys.argv = ["biped-walk", *sys.argv[1:]]
from biped_sim.app.cli.main import entry
entry()
"""


def patched_cli(patch: str, run_args: list[str]) -> list[str]:
    """argv of ``biped-walk`` run as its console script, after ``patch``."""
    return [sys.executable, "-c", patch + ENTRY, *run_args[len(EXE):]]


HUNG_SHUTDOWN = """
import sys, time
from biped_sim.ros import node_support
node_support.TEARDOWN_GRACE_S = 1.0


def hung_shutdown(*args, **kwargs):
    while True:
        time.sleep(1)


node_support.rclpy.try_shutdown = hung_shutdown
"""


@pytest.mark.parametrize("processes", [False, True], ids=["one-process-fell", "processes-done"])
def test_a_hung_shutdown_after_the_walk_ends_with_the_runs_code(tmp_path, processes):
    """``biped-walk run``'s own ROS 2 teardown, after the walk, made to hang (rclpy's shutdown
    never returns): the process prints the stacks and exits with the run's own code after
    TEARDOWN_GRACE_S (cut to 1 s): 3 for a walk that fell (the paper's law at a = 120, one
    process), 0 for one that walked (--processes); the bag, closed before, is whole. It used
    to print the stacks and wait for ever. Domains 161 and 162."""
    bag = tmp_path / "walk.mcap"
    domain = 161 + processes
    walk = ["--law", "exact"] if processes else ["--a", "120"]
    run_args = run_argv(domain, "--steps", "20", *walk, "--bag", str(bag),
                        *(["--processes"] * processes))
    r = subprocess.run(patched_cli(HUNG_SHUTDOWN, run_args), capture_output=True, text=True,
                       env=env(domain), timeout=180)
    code = 0 if processes else 3
    assert r.returncode == code, (r.returncode, r.stderr[-3000:])
    assert ("biped-walk run: the ROS 2 shutdown did not end within 1 s (a DDS thread hangs); "
            f"exiting with the run's code {code}; stacks:") in r.stderr, r.stderr[-3000:]
    assert "in hung_shutdown" in r.stderr, "no stack of the hung teardown"
    assert r.stdout == "", "the summary comes after the teardown"
    if processes:
        assert_complete_bag(str(bag), 20)
    else:
        walked = open_bag(str(bag))
        assert not walked.recovered and walked.metadata["biped_walker/run"]["state"] == "fell", \
            walked.metadata


def test_runs_main_as_a_library_never_touches_the_callers_process():
    """``biped-walk run``'s ``main`` called as a library, in a process that goes on (a test, a
    notebook): none of the walk's guards arms faulthandler's timer (the host's), and each has
    ended its thread once ``main`` returns, so nothing can end the caller later. Domain 163."""
    code = textwrap.dedent("""
        import faulthandler, sys, threading, time
        calls = []
        faulthandler.dump_traceback_later = lambda *a, **k: calls.append("arm")
        faulthandler.cancel_dump_traceback_later = lambda: calls.append("cancel")
        from biped_sim.app.cli.main import main
        code = main(sys.argv[1:])
        t_end = time.monotonic() + 30.0
        while any(t.name == "hang guard" for t in threading.enumerate()):
            assert time.monotonic() < t_end, "a guard's thread outlived main"
            time.sleep(0.05)
        print("alive", code, calls)
    """)
    run_args = run_argv(163, "--steps", "3", "--law", "exact")
    r = subprocess.run([sys.executable, "-c", code, *run_args[len(EXE):]], capture_output=True,
                       text=True, env=env(163), timeout=180)
    assert r.returncode == 0, (r.returncode, r.stderr[-3000:])
    assert r.stdout.strip().endswith("alive 0 []"), r.stdout[-2000:]


def test_many_samples_per_step_do_not_deadlock_the_lockstep(tmp_path):
    """Issue 10: above about 5,000 samples per step (``--publish-rate 4000``, ``--gravity
    1e-3``) the walk ended with a false "the controller died", at 10 kHz in an RCLError.
    With the acknowledgement window the simulator pauses mid-swing instead: at 10 kHz (about
    12,000 joint_states per step, six times the topic's depth) two steps walk and the bag
    holds every message. Domain 99."""
    bag = tmp_path / "dense.mcap"
    r = subprocess.run(run_argv(99, "--steps", "2", "--law", "exact", "--publish-rate", "10000",
                                "--bag", str(bag)),
                       capture_output=True, text=True, env=env(99), timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads(r.stdout)
    assert rep["state"] == "done" and rep["steps_walked"] == 2, rep
    assert rep["published"]["joint_states"] > 2 * 10_000, rep["published"]
    assert_complete_bag(str(bag), 2)


HUNG_DRAIN = """
import sys, time
from biped_sim.ros import node_support
from biped_sim.ros.recorder_node import RecorderNode
node_support.LOOP_STALL_S = 10.0
drain = RecorderNode.drain
first = []


def hung_drain(self, *args, **kwargs):
    if self.steps_recorded and not first:
        first.append(time.monotonic())
    # chunks are written out at least every second: 2.5 s of steps leave some on disk
    if self.steps_recorded >= 100 and time.monotonic() - first[0] >= 2.5:
        while True:
            time.sleep(1)
    return drain(self, *args, **kwargs)


RecorderNode.drain = hung_drain
"""


@pytest.mark.parametrize("processes", [False, True], ids=["one-process", "processes"])
def test_a_hung_recorder_loop_ends_the_run_with_the_stacks_and_a_readable_bag(tmp_path,
                                                                               processes):
    """Issue 9: one --processes run in 20 with a SIGKILLed foreign reader hung in the parent's
    recorder and never exited. Whatever hangs there now (here: a drain that never returns)
    ends the run after LOOP_STALL_S (cut to 10 s) with one line naming the loop, the stacks and
    exit 1; the children die with the parent, and the bag holds what was flushed (read as a
    SIGKILLed recorder's is)."""
    bag = tmp_path / "hung.mcap"
    domain = 158 + processes
    run_args = run_argv(domain, *LONG, "--bag", str(bag), *(["--processes"] * processes))
    r = subprocess.run(patched_cli(HUNG_DRAIN, run_args), capture_output=True, text=True,
                       env=env(domain), timeout=180)
    assert r.returncode == 1, (r.returncode, r.stderr[-3000:])
    assert ("biped-walk run: the walk's loop made no progress for 10 s (a call into ROS 2 / DDS "
            "that does not return); exiting with the run's code 1; stacks:") in r.stderr, \
        r.stderr[-3000:]
    assert "in hung_drain" in r.stderr, "no stack of the hung loop"
    walked = open_bag(str(bag))
    assert walked.recovered and walked.topics["/step_summary"].count >= 20, walked.recovery_note
