"""The biped-walk CLI end to end, in subprocesses, as a user runs it."""
import json
import os
import subprocess
import sys

import pytest

EXE = [sys.executable, "-m", "biped_sim.app.cli"]
BAG = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "bags", "period1_a117.mcap")


def cli(*args, check=True):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    p = subprocess.run(EXE + list(args), capture_output=True, text=True, timeout=300, env=env)
    if check:
        assert p.returncode == 0, p.stderr
    return p


def test_theory_json_reproduces_x01_and_a1_to_printed_digits():
    d = json.loads(cli("theory", "--json").stdout)
    for key in ("x01", "x02", "y01", "tau01", "u01", "p01", "lambda01", "a1", "x03", "x04",
                "period1_feasible_a_max", "period2_feasible_a_max"):
        assert key in d, key
    assert round(d["x01"], 4) == -0.2083 and round(d["a1"], 4) == 119.7092
    assert d["x03"] is None and d["x04"] is None      # no period-2 orbit at a = 117 < a1


def test_theory_json_at_a120_has_period2_points():
    d = json.loads(cli("theory", "--a", "120", "--json").stdout)
    assert d["x03"] == pytest.approx(-0.1950, abs=5e-5) and d["period2_feasible"] is False


def test_simulate_json_keys_and_values():
    d = json.loads(cli("simulate", "--plant", "nonlinear", "--law", "exact", "--steps", "20",
                       "--json").stdout)
    assert d["steps_walked"] == 20 and d["fell"] is False and d["fall_reason"] is None
    assert len(d["x"]) == 21 and len(d["tau"]) == len(d["u"]) == len(d["p"]) == 20
    assert d["x"][0] == -0.21


def test_simulate_fall_is_reported_cleanly():
    p = cli("simulate", "--plant", "cubic", "--law", "paper", "--steps", "5")
    assert "FELL: step 1:" in p.stdout


def test_floquet_json_multipliers():
    d = json.loads(cli("floquet", "--plant", "linear", "--law", "paper", "--json").stdout)
    assert len(d["fixed_point"]) == 4 and d["stable"] is False
    assert d["multipliers"][0] == pytest.approx(-17.1697, abs=1e-3)


@pytest.mark.parametrize("args,needle", [
    (["theory", "--beta", "0"], "strike_angle=0.0"),
    (["theory", "--a", "-1"], "impulse_gain_a=-1.0"),
    (["theory", "--c", "2"], "impulse_offset_c=2.0"),
    (["theory", "--a", "nan"], "impulse_gain_a=nan"),
    (["theory", "--hip-mass", "abc"], "hip_mass='abc'"),
    (["simulate", "--steps", "-3"], "-3"),
    (["simulate", "--plant", "quartic"], "quartic"),
    (["simulate", "--x0", "inf"], "x0=inf"),
    # issue 10: degenerate corners were tracebacks (ZeroDivisionError, OverflowError,
    # StepInfeasible), then one line after the fact; now the ranges stop short of them
    (["theory", "--beta", "1e-9"], "strike_angle=1e-09 is not accepted: the range is [0.001, 1.2]"),
    (["theory", "--leg-length", "1e-200"], "leg_length=1e-200 is not accepted"),
    (["theory", "--leg-length", "1e-310"], "leg_length=1e-310 is not accepted"),
    (["floquet", "--hip-mass", "1e-310", "--foot-mass", "1e-320"], "hip_mass=1e-310"),
    (["floquet", "--plant", "nonlinear", "--law", "exact", "--beta", "1e-9"], "strike_angle=1e-09"),
    (["run", "--real-time", "1e-300"], "real_time_factor=1e-300 is not accepted: the range is 0 or"),
    (["run", "--integrator-step", "1e-300"], "integrator_step=1e-300"),
    (["run", "--gravity", "1e-3", "--publish-rate", "4000"], "publish_rate=4000 Hz is not accepted"),
    (["simulate", "--step-size", "1e-300"], "1e-300"),
    (["theory", "--c=-2.225073858507e-311"], "a subnormal number"),   # found by the fuzz sweep
    (["replay", "--start-offset", "1e308", BAG], "1e308"),
    (["replay", "--rate", "1e-300", BAG], "1e-300"),
])
def test_bad_input_one_line_exit_2(args, needle):
    p = cli(*args, check=False)
    assert p.returncode == 2, p
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr, p.stderr


def test_a_period2_gait_never_walkable_is_none_not_a_root_finder_error():
    """theory --hip-mass 1e4 --c=-1e-300: brentq got no sign change (the fuzz sweep)."""
    d = json.loads(cli("theory", "--hip-mass", "1e4", "--c=-1e-300", "--json").stdout)
    assert d["period2_feasible_a_max"] is None and d["period1_feasible"] is False, d


def test_a_negative_number_with_an_exponent_is_a_value():
    """``--c -1e-300`` was "expected one argument" (argparse's number pattern has no exponent)."""
    spaced = cli("theory", "--c", "-1e-3", "--json").stdout
    assert spaced == cli("theory", "--c=-1e-3", "--json").stdout
    assert spaced != cli("theory", "--json").stdout           # the value was taken
    p = cli("theory", "--x0", "-inf", check=False)
    assert p.returncode == 2 and "x0=-inf is not accepted" in p.stderr, p.stderr


def test_help_has_examples():
    for sub in ("theory", "simulate", "floquet", "table"):
        assert "examples:" in cli(sub, "--help").stdout


def test_readme_plant_law_table_is_what_the_command_prints():
    """The README's table is generated by `biped-walk table --markdown --steps 1000`."""
    import pathlib
    readme = (pathlib.Path(__file__).resolve().parents[2] / "README.md").read_text()
    table = cli("table", "--markdown", "--steps", "1000").stdout.strip()
    assert table in readme, "README table is stale: regenerate it with the command"


def test_every_command_is_a_module_with_name_add_parser_and_main():
    """cli/main.py builds its parser from the command modules only (NAME, add_parser, main)."""
    import argparse

    from biped_sim.app.cli import main as cli_main
    names = [command.NAME for command in cli_main.COMMANDS]
    assert names == ["theory", "simulate", "floquet", "run", "table", "info", "analyze",
                     "report", "bifurcation", "replay", "figures", "classics", "mfpt", "sweep",
                     "basins"], names
    for command in cli_main.COMMANDS:
        assert command.__name__ == f"biped_sim.app.cli.{command.NAME}", command.__name__
        assert callable(command.add_parser) and callable(command.main), command.NAME
    sub = cli_main.build_parser()._subparsers._group_actions[0]
    assert isinstance(sub, argparse._SubParsersAction) and list(sub.choices) == names, \
        list(sub.choices)


def test_importing_the_cli_pulls_neither_rclpy_nor_matplotlib():
    code = ("import sys, biped_sim.app.cli.main; "
            "bad = [m for m in ('rclpy', 'matplotlib') if m in sys.modules]; "
            "assert not bad, bad")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


def test_progress_line_is_silent_off_a_terminal_and_counts_on_one(capsys):
    from biped_sim.app.cliutil import CountProgress
    off = CountProgress("walking", 10, "steps", enabled=False)
    for k in range(11):
        off.update(k, force=True)
    off.done()
    assert capsys.readouterr().err == "", "a disabled progress line wrote to stderr"
    on = CountProgress("walking", 10, "steps", enabled=True)
    on.update(0)
    on.update(5)                      # within the interval: not drawn
    on.update(10, force=True)
    on.done()
    err = capsys.readouterr().err
    lines = err.split("\r")[1:]
    assert len(lines) == 2, f"expected two drawn lines, got {err!r}"
    assert lines[0].startswith("walking [" + "." * 30 + "] 0/10 steps  0 steps/s"), lines[0]
    assert lines[1].startswith("walking [" + "#" * 30 + "] 10/10 steps  "), lines[1]
    assert err.endswith("\033[K\n"), f"done() ends the line: {err!r}"


def test_every_entry_point_runs_the_same_cli():
    """``biped-walk``, ``python -m biped_sim.app.cli`` and the earlier releases'
    ``python -m biped_sim.cli`` print the same for the same command."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    outs = {}
    for name, argv in (("module", EXE), ("old module", [sys.executable, "-m", "biped_sim.cli"]),
                       ("console script", [os.path.join(os.path.dirname(sys.executable),
                                                        "biped-walk")])):
        p = subprocess.run(argv + ["theory", "--json", "--a", "118"], capture_output=True,
                           text=True, timeout=300, env=env)
        assert p.returncode == 0, f"{name}: exit {p.returncode}: {p.stderr}"
        outs[name] = p.stdout
    assert json.loads(outs["module"])["x01"] < 0, outs["module"]
    assert len(set(outs.values())) == 1, f"entry points differ: {outs}"


@pytest.mark.parametrize("args", [["theory"], ["floquet"], ["simulate", "--steps", "5"],
                                  ["table", "--steps", "5"], ["theory", "--json"], ["--help"]],
                         ids=lambda a: " ".join(a))
def test_a_closed_stdout_ends_quietly_like_a_unix_tool(args):
    """Issue 10: ``biped-walk theory | true`` printed a BrokenPipeError traceback. The reader
    end is closed before the command writes: exit 141 (128 + SIGPIPE), nothing on stderr."""
    p = subprocess.Popen([*EXE, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    p.stdout.close()
    err = p.stderr.read().decode()
    # argparse's own --help swallows the error and exits 0 (Python's argparse._print_message)
    assert p.wait(timeout=120) == (0 if args == ["--help"] else 141), err
    assert err == "", err


def test_a_fall_under_the_paper_law_says_what_walks_instead():
    """Issue 10: the first example of ``run --help`` fell at step 13 without a hint."""
    from biped_sim.app.run import fall_hint
    from biped_sim.model.params import WalkerParams
    for law in ("paper", "measured"):
        hint = fall_hint(WalkerParams(torque_law=law), "fell")
        assert f"'{law}'" in hint and "--law exact" in hint, hint
    assert fall_hint(WalkerParams(torque_law="exact"), "fell") is None
    assert fall_hint(WalkerParams(), "done") is None
    first = cli("run", "--help").stdout.split("examples:")[1].strip().splitlines()[0]
    assert "--law exact" in first, first


def _strict(text: str):
    """json.loads that refuses NaN / Infinity (Python's json accepts them, JSON does not)."""
    def refuse(name):
        raise AssertionError(f"not JSON: {name} in the output")
    return json.loads(text, parse_constant=refuse)


def test_json_output_is_strict_json():
    """Issue 10: ``floquet --json --a 1000`` printed ``"residual": Infinity``."""
    import numpy as np
    from biped_sim.app.cliutil import json_text
    assert _strict(json_text({"a": float("inf"), "b": [np.float64("nan"), 1.5], "c": "x"})) == \
        {"a": None, "b": [None, 1.5], "c": "x"}
    d = _strict(cli("floquet", "--json", "--a", "1000").stdout)
    assert d["converged"] is False and d["residual"] is None and "cannot be walked" in d["message"]


@pytest.mark.parametrize("cmd,flag,value,needle", [
    (["bifurcation", "--n", "2"], "--out", "", "--out '' is not accepted: a file name is needed"),
    (["bifurcation", "--n", "2"], "--out", "{tmp}", "is a folder; accepted: a file name"),
    (["bifurcation", "--n", "2"], "--out", "{tmp}/b.txt", ".txt is not accepted; accepted: .png"),
    (["bifurcation", "--n", "2"], "--out", "{tmp}/missing/b.png", "no folder"),
    (["analyze", BAG], "--plots", "", "--plots '' is not accepted: a folder is needed"),
    (["analyze", BAG], "--plots", "{tmp}/file", "exists and is not a folder"),
    (["figures", "--steps", "2"], "--out", "", "--out '' is not accepted"),
    (["figures", "--steps", "2"], "--out", "{tmp}/file", "exists and is not a folder"),
    (["figures", "--steps", "2"], "--keep-bags", "{tmp}/file", "--keep-bags"),
])
def test_bad_output_path_is_refused_before_any_work(tmp_path, cmd, flag, value, needle):
    """Issue 10 item 8/10: tracebacks (FileNotFoundError, ValueError of matplotlib) or nothing
    written without a word; now one line, exit 2, before the sweep or the recording."""
    (tmp_path / "file").write_text("x")
    p = cli(*cmd, flag, value.replace("{tmp}", str(tmp_path)), check=False)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and needle in lines[0], p.stderr


def test_a_figure_name_without_suffix_is_written_as_png_and_named_so(tmp_path):
    out = tmp_path / "bif"
    p = cli("bifurcation", "--n", "2", "--out", str(out))
    assert f"figure: {out}.png" in p.stdout and (tmp_path / "bif.png").stat().st_size > 1000


def _damaged_cdr_copy(src: str, dst: str, topic: str = "/joint_states", nth: int = 3) -> None:
    """A copy of ``src`` (written by the mcap library: every chunk's CRC intact) whose ``nth``
    message on ``topic`` has its frame_id length set to 2**31 - 1: valid MCAP, bad CDR."""
    from mcap.reader import make_reader
    from mcap.writer import Writer
    with open(src, "rb") as f, open(dst, "wb") as g:
        r, w = make_reader(f), Writer(g)
        w.start(profile="ros2", library="test")
        summary = r.get_summary()
        schemas = {i: w.register_schema(name=s.name, encoding=s.encoding, data=s.data)
                   for i, s in summary.schemas.items()}
        chans = {i: w.register_channel(topic=c.topic, message_encoding=c.message_encoding,
                                       schema_id=schemas[c.schema_id], metadata=c.metadata)
                 for i, c in summary.channels.items()}
        n = 0
        for _s, channel, msg in r.iter_messages():
            data = msg.data
            if channel.topic == topic:
                n += 1
                if n == nth:
                    data = data[:12] + b"\xff\xff\xff\x7f" + data[16:]
            w.add_message(channel_id=chans[channel.id], log_time=msg.log_time, data=data,
                          publish_time=msg.publish_time, sequence=msg.sequence)
        for m in r.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        w.finish()


def test_damaged_cdr_is_one_line_before_replay_check_or_analyze_starts(tmp_path):
    """Issue 10 item 8: replay --check-controller on a message with damaged CDR (its chunk's
    CRC intact) was an RMWError traceback mid-check; now refused before anything is published."""
    bad = str(tmp_path / "badcdr.mcap")
    _damaged_cdr_copy(BAG, bad)
    for cmd, needle in ((["replay", bad, "--check-controller", "--domain-id", "178"],
                         "message 3 on /joint_states cannot be decoded as sensor_msgs/msg/JointState"),
                        (["analyze", bad], "/joint_states cannot be decoded as CDR")):
        p = cli(*cmd, check=False)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and needle in lines[-1] and "Traceback" not in p.stderr, p.stderr
        assert all("[INFO]" in ln or ln is lines[-1] for ln in lines), p.stderr
