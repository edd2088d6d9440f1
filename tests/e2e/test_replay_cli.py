"""``biped-walk replay`` end to end: the real entrypoint in a subprocess.

The bags are recorded by ``biped-walk run`` (also a subprocess), or are the reference bags of
``bags/``. A live :class:`~tests.nodes.test_replay.Listener` in the test process watches what
the replay publishes. Every synchronisation with the replay process is a condition waited for
with a deadline (a line on its stderr, a count of received messages, the process ending);
the only fixed windows are observations that something does *not* happen (nothing arrives
while paused). Domain ids 60, 61, 63, 70, 71, 82-84, 89, 105-109.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if ROOT not in sys.path:     # `tests.nodes` for a plain `pytest` too (python -m pytest has it)
    sys.path.insert(0, ROOT)

from biped_sim.bag.qos import playback_qos  # noqa: E402
from biped_sim.bag.reader import open_bag  # noqa: E402
from tests.nodes.test_replay import Listener, bag_listener, bag_sequences, unpadded  # noqa: E402

EXE = [sys.executable, "-m", "biped_sim.app.cli"]
ENV = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
           AMENT_PREFIX_PATH=os.environ.get("AMENT_PREFIX_PATH", sys.prefix), PYTHONPATH=ROOT)
REFERENCE_BAGS = sorted((Path(__file__).resolve().parents[2] / "bags").glob("*.mcap"))


# -- bags from `biped-walk run` --------------------------------------------------------------
def _run_bag(tmp_path_factory, name: str, domain: int, *flags: str) -> str:
    path = str(tmp_path_factory.mktemp("bags") / f"{name}.mcap")
    r = subprocess.run(EXE + ["run", *flags, "--bag", path, "--domain-id", str(domain)],
                       env=ENV, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, f"{name}: run exited {r.returncode}: {r.stderr[-2000:]}"
    return path


@pytest.fixture(scope="module")
def short_bag(tmp_path_factory):
    """Linear plant, exact law, 3 steps: a few hundred messages on every topic."""
    return _run_bag(tmp_path_factory, "short", 70, "--steps", "3", "--law", "exact")


@pytest.fixture(scope="module")
def linear_exact_bag(tmp_path_factory):
    return _run_bag(tmp_path_factory, "linear_exact", 71, "--steps", "20", "--law", "exact")


# -- a replay process ------------------------------------------------------------------------
class ReplayProcess:
    """``biped-walk replay ARGS --domain-id D`` with its stderr read as it comes (a thread),
    so that a test can wait for a line of it (the progress line says when it is paused)."""

    def __init__(self, args, domain: int) -> None:
        self.proc = subprocess.Popen(EXE + ["replay", *args, "--domain-id", str(domain)],
                                     env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self._err: list[bytes] = []
        self._reader = threading.Thread(target=self._read_stderr, daemon=True)
        self._reader.start()

    def _read_stderr(self) -> None:
        fd = self.proc.stderr.fileno()
        while True:
            chunk = os.read(fd, 4096)
            if not chunk:
                return
            self._err.append(chunk)

    @property
    def stderr(self) -> str:
        return b"".join(self._err).decode(errors="replace")

    def wait_for_stderr(self, listener: Listener, needle: str) -> None:
        """Spin ``listener`` until ``needle`` appears on the replay's stderr (deadline)."""
        listener.wait(lambda: needle in self.stderr or self.proc.poll() is not None,
                      lambda: f"{needle!r} not on the replay's stderr: {self.stderr[-500:]!r}")
        assert needle in self.stderr, f"the replay exited {self.proc.returncode}: {self.stderr}"

    def wait_exit(self, listener: Listener, timeout: float = 60.0) -> None:
        """Spin ``listener`` until the replay process has ended (deadline)."""
        listener.wait(lambda: self.proc.poll() is not None,
                      lambda: f"the replay did not end: {self.stderr[-500:]!r}", timeout=timeout)

    def finish(self, timeout: float = 30.0) -> tuple[int, str, str]:
        """(exit code, stdout, stderr) once the process has ended."""
        self.proc.wait(timeout=timeout)
        out = self.proc.stdout.read()
        self._reader.join(timeout=timeout)
        return self.proc.returncode, out.decode(), self.stderr

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=30)


def test_cli_start_paused_resumes_on_sigusr1(short_bag):
    domain = 82
    lis = bag_listener(short_bag, domain)
    proc = ReplayProcess([short_bag, "--start-paused", "--wait-for-subscribers", "1",
                          "--rate", "10", "--progress"], domain)
    want = bag_sequences(short_bag)
    n = sum(len(v) for v in want.values())
    try:
        proc.wait_for_stderr(lis, "[paused: SIGUSR1 or Enter resumes]")   # handlers installed
        lis.drain(timeout=3.0, quiet=3.0)       # an observation window, not synchronisation
        held = lis.total
        proc.proc.send_signal(signal.SIGUSR1)
        lis.wait(lambda: lis.total >= n, lambda: f"{lis.total} of {n} messages after resume",
                 timeout=30.0)
        code, _out, err = proc.finish()
    finally:
        proc.kill()
        lis.close()
    assert held == 0, f"{held} messages arrived while paused"
    assert code == 0, err
    for t, seq in want.items():
        if t == "/clock" and playback_qos(t, open_bag(short_bag).topics[t].qos)[0][
                "reliability"] == "best_effort":     # between processes: may drop under load
            got = set(lis.got[t])
            kept = [m for m in seq if any(m + bytes(k) in got for k in range(4))]
            assert len(kept) == len(lis.got[t]) and kept, "/clock: not a subsequence of the bag"
            continue
        assert unpadded(lis.got[t], seq) == seq, f"{t} after resume"


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_cli_signal_ends_a_loop_cleanly(short_bag, sig, code):
    domain = 83 if sig == signal.SIGINT else 60
    lis = bag_listener(short_bag, domain, topics=["/joint_states"])
    proc = ReplayProcess([short_bag, "--loop", "--topics", "joint_states",
                          "--wait-for-subscribers", "1", "--json"], domain)
    try:
        lis.wait(lambda: lis.total >= 10,             # playing: the handlers are installed
                 lambda: f"{lis.total} of 10 joint_states: {proc.stderr[-500:]!r}")
        proc.proc.send_signal(sig)
        got, out, err = proc.finish()
    finally:
        proc.kill()
        lis.close()
    assert got == code, err
    rep = json.loads(out)
    assert rep["state"] == "stopped" and rep["signal"] == sig.name, rep
    assert "Traceback" not in err, err


def test_cli_progress_line_and_summary(short_bag):
    r = subprocess.run(EXE + ["replay", short_bag, "--rate", "10", "--progress",
                              "--domain-id", "61"], env=ENV, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert "replay [" in r.stderr and "\x1b[K" in r.stderr, f"no progress line: {r.stderr!r}"
    n = open_bag(short_bag).message_count
    assert r.stdout.startswith(f"replay: done: {n} messages"), r.stdout


# -- the player's /clock ---------------------------------------------------------------------
CLOCK_BAG = Path(__file__).resolve().parents[2] / "bags" / "paper_law_linear.mcap"


def test_cli_clock_never_carries_a_time_outside_the_bag():
    """``--clock`` on a reference bag: every /clock received, from the wait for subscribers
    to the end, lies in [bag start, bag end] (the player once sent its wall time since start,
    e.g. 13,307,361 ns, while it waited); while waiting it is exactly the bag's start."""
    from biped_sim.ros import node_support
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    domain = 63
    path = str(CLOCK_BAG)
    bag = open_bag(path)
    lis = bag_listener(path, domain, topics=["/clock"])   # no joint_states reader yet: it waits
    proc = ReplayProcess([path, "--clock", "--topics", "joint_states", "--rate", "0.1",
                          "--wait-for-subscribers", "1", "--json"], domain)
    try:
        lis.wait(lambda: len(lis.got["/clock"]) >= 3,
                 lambda: f"{len(lis.got['/clock'])} of 3 /clock messages while the player "
                         f"waits: {proc.stderr[-500:]!r}")
        waiting = list(lis.got["/clock"])
        info = bag.topics["/joint_states"]
        lis.subscribe("/joint_states", info.type, playback_qos("/joint_states", info.qos)[0])
        proc.wait_exit(lis)
        code, out, err = proc.finish()
        assert code == 0, err
        rep = json.loads(out)
        n_js = rep["published"]["/joint_states"]
        lis.wait(lambda: len(lis.got["/joint_states"]) >= n_js,
                 lambda: f"{len(lis.got['/joint_states'])} of {n_js} joint_states received")
    finally:
        proc.kill()
        lis.close()

    def stamps(data) -> list[int]:
        return [node_support.stamp_ns(deserialize_message(b, Clock).clock) for b in data]
    every, waiting = stamps(lis.got["/clock"]), stamps(waiting)
    outside = [s for s in every if not bag.start_ns <= s <= bag.end_ns]
    assert not outside, (f"{len(outside)} of {len(every)} /clock outside the bag "
                         f"[{bag.start_ns}, {bag.end_ns}]: {outside[:3]}")
    assert set(waiting) == {bag.start_ns}, \
        f"/clock while waiting for subscribers: {waiting[:3]}, not the bag's start {bag.start_ns}"
    assert every == sorted(every) and every[-1] > bag.start_ns, \
        f"the player's clock went backwards or never advanced: {every[:3]}...{every[-3:]}"
    assert rep["clock_published"] >= len(every) > len(waiting), (rep, len(every))


# -- bad inputs ------------------------------------------------------------------------------
def _bad_inputs(tmp):
    notmcap = os.path.join(tmp, "x.mcap")
    with open(notmcap, "w") as f:
        f.write("hello")
    return [
        ("missing", [os.path.join(tmp, "nope.mcap")], "no such file"),
        ("not_mcap", [notmcap], "not an MCAP file"),
        ("rate_zero", ["{bag}", "--rate", "0"], "--rate"),
        ("rate_text", ["{bag}", "--rate", "fast"], "--rate"),
        ("unknown_topic", ["{bag}", "--topics", "/nope"], "no such topic"),
        ("remap_form", ["{bag}", "--remap", "joint_states"], "FROM:=TO"),
        ("offset_beyond", ["{bag}", "--start-offset", "1000"], "beyond"),
        ("clock_twice", ["{bag}", "--clock", "--topics", "/clock"], "--clock"),
        ("check_with_loop", ["{bag}", "--check-controller", "--loop"], "do not apply"),
        ("law_choice", ["{bag}", "--check-controller", "--law", "magic"], "--law"),
        ("bad_gain", ["{bag}", "--check-controller", "--a", "-1"], "impulse_gain_a"),
        ("params_without_check", ["{bag}", "--a", "100"], "--check-controller"),
        ("domain", ["{bag}", "--domain-id", "999"], "domain"),
    ]


@pytest.mark.parametrize("case", range(13), ids=[c[0] for c in _bad_inputs("/tmp")])
def test_bad_inputs_exit_2_with_one_line(short_bag, tmp_path, case):
    name, args, needle = _bad_inputs(str(tmp_path))[case]
    args = [a.replace("{bag}", short_bag) for a in args]
    if "--domain-id" not in args:
        args += ["--domain-id", "84"]
    r = subprocess.run(EXE + ["replay", *args], env=ENV, capture_output=True, text=True,
                       timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, f"{name}: exit {r.returncode}, stderr {r.stderr!r}"
    assert len(lines) == 1 and needle in lines[0], f"{name}: {r.stderr!r}"


# -- controller regression -------------------------------------------------------------------
def test_cli_check_controller_exit_codes_and_json(linear_exact_bag):
    same = subprocess.run(EXE + ["replay", linear_exact_bag, "--check-controller",
                                 "--domain-id", "89", "--json"],
                          env=ENV, capture_output=True, text=True, timeout=120)
    assert same.returncode == 0, same.stdout + same.stderr
    assert json.loads(same.stdout)["equal"] is True
    diff = subprocess.run(EXE + ["replay", linear_exact_bag, "--check-controller", "--a", "118",
                                 "--domain-id", "89"],
                          env=ENV, capture_output=True, text=True, timeout=120)
    assert diff.returncode == 1, diff.stdout + diff.stderr
    assert "first difference: step 0 heel_impulse_cmd" in diff.stdout, diff.stdout
    assert "impulse_gain_a=118" in diff.stdout, diff.stdout


@pytest.mark.parametrize("bag", REFERENCE_BAGS, ids=[b.name for b in REFERENCE_BAGS])
def test_controller_regression_on_the_reference_bags(bag):
    """The committed bags of bags/: a live controller issues exactly the recorded commands."""
    i = REFERENCE_BAGS.index(bag)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    r = subprocess.run([sys.executable, "-m", "biped_sim.app.cli", "replay", str(bag),
                        "--check-controller", "--json", "--domain-id", str(105 + i)],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    rep = json.loads(r.stdout)
    assert rep["equal"] is True and rep["torque_checked"] >= rep["steps"] - 1 > 0, rep
