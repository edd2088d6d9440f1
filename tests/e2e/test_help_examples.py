"""Every example of every ``--help`` runs and does what its comment says (issue 10 item 11).

The examples are read from the parsers themselves (``biped-walk`` and each subcommand, the
node console scripts), so an example added without an entry in :data:`EXPECT` fails
``test_every_example_has_an_expectation``. Each is run from the repository root as written,
except: outputs go to the test's temporary folder (``/tmp/x``, ``figs/``, ``docs``), step and
sweep counts are cut where the full run only costs time (``ADAPT``), each run gets its own
ROS domain id (180-230, 179 for the node examples), and ``killed.mcap`` is a copy of a shipped bag cut before its summary.
A replay that runs until stopped (``--loop``, ``--start-paused``) is signalled once its
publisher is in the ROS graph (a condition with a deadline, no sleep).
"""
from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


@dataclass(frozen=True)
class Expect:
    code: int                                   # the exit code the comment implies
    needle: str = ""                            # in stdout + stderr
    adapt: tuple[tuple[str, str], ...] = ()     # (old, new) substitutions of the command
    signal_after_start: Optional[int] = None    # sent once the node is in the graph
    check: Optional[Callable[[str], None]] = None   # on stdout


def _json_key(key: str) -> Callable[[str], None]:
    def check(out: str) -> None:
        assert json.loads(out)[key] is not None, key
    return check


B = "bags/period1_a117.mcap"
EXPECT: dict[str, Expect] = {
    "biped-walk theory": Expect(0, "x01"),
    "biped-walk theory --a 120 --json": Expect(0, check=_json_key("x03")),   # period-2 points
    "biped-walk theory --beta 0.3 --c -4": Expect(0, "x01"),
    "biped-walk simulate --plant nonlinear --law exact --steps 1000":
        Expect(0, "final x_", (("--steps 1000", "--steps 100"),)),
    "biped-walk simulate --plant linear --law paper --steps 50 --json": Expect(0, '"fell": true'),
    # was `--a 120 --x0 -0.2`: the default law paper cannot walk x0 = -0.2 (fell at step 0)
    "biped-walk simulate --a 120 --law exact --steps 200": Expect(0, "FELL: step 161"),
    "biped-walk floquet --plant linear --law paper": Expect(0, "multipliers: -17.1696"),
    "biped-walk floquet --plant nonlinear --law exact --json": Expect(0, check=_json_key("multipliers")),
    # Garcia 1998's long-period gait at slope 0.009 (its eigenvalues: biped-walk classics)
    "biped-walk floquet --plant nonlinear --guard foot-contact --slope 0.009 --law passive --a 0 "
    "--c 0 --x0 -0.2": Expect(0, "multipliers: -0.19009984+0.55759879i"),
    "biped-walk simulate --plant nonlinear --guard foot-contact --slope 0.009 --law passive --a 0 "
    "--c 0 --x0 -0.2 --steps 1000": Expect(0, "final x_1000 = -0.19983247"),
    "biped-walk simulate --plant nonlinear --guard foot-contact --law passive --a 0 --c=-0.42 "
    "--beta 0.3987 --x0 -0.2079 --steps 1000 --json": Expect(0, '"fell": false'),
    "biped-walk classics": Expect(0, "differ (each with the reason above)"),
    "biped-walk sweep --a 110:119:4 --sigma 0.03,0.05 --walks 1000 --out /tmp/sweep.jsonl":
        Expect(0, "8 run on LocalCluster(2 workers, loopback)", (("--walks 1000", "--walks 50"),)),
    "biped-walk sweep --a 117 --sigma 0.02:0.06:5 --out /tmp/sigma.jsonl --workers 1 --json":
        Expect(0, check=_json_key("ran"), adapt=(("--out", "--walks 50 --out"),)),
    "biped-walk sweep --kind bifurcation --a 100:125:6 --c=-5.5,-5 --out /tmp/bif.jsonl --workers 1":
        Expect(0, "12 run on LocalCluster(1 workers, loopback)"),
    "biped-walk mfpt --law exact --noise-impulse 0.03 --walks 4000 --seed 1":
        Expect(0, "agree (Markov inside the Monte Carlo interval): yes"),
    "biped-walk mfpt --plant linear --law exact --noise-impulse 0.05 --walks 4000 --seed 1 --json":
        Expect(0, check=_json_key("mfpt_markov")),
    "biped-walk mfpt --plant nonlinear --noise-push 0.0001 --walks 100 --max-steps 2000":
        Expect(0, "Markov chain: not computed", (("--walks 100", "--walks 10"),)),
    "biped-walk mfpt --noise-sensor 0.0001 --walks 400 --seed 1": Expect(0, "MFPT 5.845 steps"),
    "biped-walk classics --json": Expect(0, check=_json_key("rows")),
    "biped-walk basins": Expect(0, "x0 in (-0.216529186018, -0.2)"),
    "biped-walk basins --law paper --plane offsets --json":
        Expect(0, '"fractions": {"converged": 0.0, "fell": 1.0, "other": 0.0}',
               check=_json_key("planes")),
    "biped-walk run --steps 50 --law exact --bag /tmp/walk.mcap": Expect(0, "done"),
    "biped-walk run --steps 50 --bag /tmp/paper.mcap": Expect(3, "at step 13"),
    "biped-walk run --params-file msg_configs/paper_period1.yaml --bag /tmp/p1.mcap": Expect(0, "done"),
    "biped-walk run --plant nonlinear --law exact --steps 200 --processes --bag /tmp/nl.mcap":
        Expect(0, "done", (("--steps 200", "--steps 40"),)),
    "biped-walk run --a 120 --law exact --steps 300 --real-time 1":
        Expect(0, "done", (("--steps 300", "--steps 2"),)),
    "biped-walk table": Expect(0, "nonlinear"),
    "biped-walk table --markdown --steps 1000": Expect(0, "|", (("--steps 1000", "--steps 100"),)),
    f"biped-walk analyze {B}": Expect(0, "fixed point"),
    f"biped-walk analyze {B} --json": Expect(0, check=_json_key("steps")),
    f"biped-walk analyze {B} --plots figs/": Expect(0, "cobweb.png"),
    f"biped-walk info {B}": Expect(0, "/joint_states"),
    f"biped-walk info {B} --json": Expect(0, check=_json_key("topics")),
    "biped-walk info killed.mcap": Expect(0, "Recovered:        file truncated at byte"),
    "biped-walk report bags/period1_a117.mcap -o /tmp/walk.html": Expect(0, "report: "),
    "biped-walk report bags/a120_falls.mcap -o /tmp/fall.html": Expect(0, "report: "),
    "biped-walk bifurcation --param a --min 0.5 --max 300 --n 600 --out fig8.png":
        Expect(0, "figure: ", (("--n 600", "--n 6"),)),
    "biped-walk bifurcation --param a --min 110 --max 200 --n 400 --plant nonlinear --law exact --json":
        Expect(0, '"param"', (("--n 400", "--n 4"),)),
    "biped-walk bifurcation --param c --min -12 --max -1 --n 300 --a 117 --no-hybrid":
        Expect(0, "", (("--n 300", "--n 5"),)),
    "biped-walk figures --out docs": Expect(0, "stick", (("--out docs", "--out docs --steps 3 --only stick"),)),
    "biped-walk figures --out /tmp/f --steps 40 --only fig6,fig7": Expect(0, "fig7"),
    "biped-walk figures --out docs --keep-bags /tmp/bags --domain-id 42":
        Expect(0, "stick", (("--out docs", "--out docs --steps 3 --only stick"),)),
    f"biped-walk replay {B}": Expect(0, "replay: done:"),
    f"biped-walk replay {B} --rate 0.1 --topics joint_states walker_markers --loop":
        Expect(130, "replay: stopped:", signal_after_start=signal.SIGINT),
    f"biped-walk replay {B} --remap joint_states:=/replayed/joint_states": Expect(0, "replay: done:"),
    f"biped-walk replay {B} --start-paused": Expect(0, "replay: done:", signal_after_start=signal.SIGUSR1),
    f"biped-walk replay {B} --clock 100 --exclude-topics diagnostics": Expect(0, "replay: done:"),
    f"biped-walk replay {B} --check-controller": Expect(0, "check-controller: equal:"),
    "biped-walk replay bags/cubic_a117.mcap --check-controller --law measured --json":
        Expect(1, '"state": "differ"'),
}
#: the node console scripts' examples, run together (the simulator and the controller wait for
#: the recorder): each must end 0 and the bag must hold the walk
NODE_EXAMPLES = ("biped-sim", "biped-controller", "biped-record")


def help_examples() -> list[str]:
    """Every example line of every ``--help`` (``biped-walk``, its subcommands, the nodes)."""
    from biped_sim.app.cli.main import build_parser
    from biped_sim.ros import node_support
    from biped_sim.ros.recorder_node import _parser as recorder_parser
    parser = build_parser()
    texts = [parser.format_help()]
    sub = next(a for a in parser._actions if a.choices and isinstance(a.choices, dict))
    texts += [p.format_help() for p in sub.choices.values()]
    out = []
    for text in texts:
        for line in text.splitlines():
            m = re.match(r"^\s+(biped-walk \S.*?)(\s+#.*)?$", line)
            if m and line.startswith("  biped-walk"):
                out.append(m.group(1).strip())
    for prog in ("biped-sim", "biped-controller"):
        out.append(_node_example(node_support.node_cli(prog, "").format_help(), prog))
    out.append(_node_example(recorder_parser().format_help(), "biped-record"))
    return sorted(set(out))


def _node_example(text: str, prog: str) -> str:
    flat = " ".join(text.split())
    m = re.search(r"Example \([^)]*\): (" + re.escape(prog) + r" .*?)$", flat)
    assert m, f"{prog} --help has no example: {flat[-300:]}"
    return m.group(1).strip()


def test_every_example_has_an_expectation():
    found = help_examples()
    walk = {e for e in found if e.startswith("biped-walk")}
    assert walk == set(EXPECT), (f"examples without an expectation: {sorted(walk - set(EXPECT))}; "
                                 f"expectations without an example: {sorted(set(EXPECT) - walk)}")
    assert sorted(e.split()[0] for e in found if not e.startswith("biped-walk")) == sorted(NODE_EXAMPLES)


def _argv(example: str, tmp: Path, adapt) -> list[str]:
    for old, new in adapt:
        assert old in example, (old, example)
        example = example.replace(old, new)
    argv = shlex.split(example)
    out = [str(BIN / argv[0])]          # not rewritten below: a clone may live under /tmp
    for a in argv[1:]:
        if a.startswith("/tmp/"):
            a = str(tmp / a[len("/tmp/"):])
        elif a in ("figs/", "docs", "fig8.png", "killed.mcap"):
            a = str(tmp / a)
        out.append(a)
    return out


def _killed_copy(tmp: Path) -> None:
    """A shipped bag cut in its last third: no summary, no footer (a SIGKILLed recorder's)."""
    data = (ROOT / B).read_bytes()
    (tmp / "killed.mcap").write_bytes(data[: len(data) * 2 // 3])


def _env(domain: int) -> dict:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def _wait_for_publisher(domain: int, deadline_s: float = 60.0) -> None:
    """Until a replay's publisher of /diagnostics or /joint_states is in the graph."""
    import rclpy
    from biped_sim.ros import node_support
    ctx = node_support.init_context([], domain)
    node = None
    try:
        node = rclpy.create_node("example_watcher", context=ctx)
        t_end = time.monotonic() + deadline_s
        while not any(node.get_publishers_info_by_topic(t) for t in ("/joint_states", "/clock")):
            assert time.monotonic() < t_end, f"no replay publisher on domain {domain} in {deadline_s:g} s"
            time.sleep(0.05)
    finally:
        node_support.teardown(ctx, [node] if node else [], None)


@pytest.mark.parametrize("example", sorted(EXPECT))
def test_help_example_does_what_it_says(example, tmp_path):
    exp = EXPECT[example]
    domain = 180 + sorted(EXPECT).index(example)
    if "killed.mcap" in example:
        _killed_copy(tmp_path)
    argv = _argv(example, tmp_path, exp.adapt)
    argv = [str(domain) if a == "42" else a for a in argv]       # figures --domain-id 42
    proc = subprocess.Popen(argv, cwd=ROOT, env=_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        if exp.signal_after_start is not None:
            _wait_for_publisher(domain)
            proc.send_signal(exp.signal_after_start)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == exp.code, (example, proc.returncode, err[-2000:])
    assert exp.needle in out + err, (example, exp.needle, out[-2000:], err[-1000:])
    assert "Traceback" not in err, err
    if exp.check is not None:
        exp.check(out)


def test_node_examples_walk_together(tmp_path):
    """biped-record, biped-controller and biped-sim as their --help examples give them."""
    from biped_sim.bag.reader import open_bag
    found = {e.split()[0]: e for e in help_examples() if not e.startswith("biped-walk")}
    domain = 179
    procs = []
    # each process writes to files, not pipes: waited for one after the other, a process whose
    # pipe nobody reads blocks once the pipe's 64 KiB are full (seen once under load: the
    # simulator stalled until its hang guard ended it)
    logs = {prog: (tmp_path / f"{prog}.out", tmp_path / f"{prog}.err")
            for prog in ("biped-record", "biped-controller", "biped-sim")}
    try:
        for prog, (out_path, err_path) in logs.items():
            argv = [str(BIN / prog), *shlex.split(found[prog])[1:]]
            argv = [str(tmp_path / "walk.mcap") if a == "walk.mcap" else a for a in argv]
            with open(out_path, "w") as out, open(err_path, "w") as err:
                procs.append(subprocess.Popen(argv, cwd=ROOT, env=_env(domain), stdout=out,
                                              stderr=err, text=True))
        for p in procs:
            p.wait(timeout=300)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    for p, (_out, err_path) in zip(procs, logs.values()):
        if p.returncode != 0:
            pytest.fail(f"{p.args[0]} exited {p.returncode}; its stderr:\n"
                        f"{err_path.read_text()[-12000:]}")
    bag = open_bag(str(tmp_path / "walk.mcap"))
    assert not bag.recovered and bag.metadata["biped_walker/run"]["state"] == "done", bag.metadata
    assert bag.topics["/step_summary"].count == 300, bag.topics["/step_summary"]
