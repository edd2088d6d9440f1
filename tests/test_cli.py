"""The biped-walk CLI end to end, in subprocesses, as a user runs it."""
import json
import os
import subprocess
import sys

import pytest

EXE = [sys.executable, "-m", "biped_sim.cli"]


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
])
def test_bad_input_one_line_exit_2(args, needle):
    p = cli(*args, check=False)
    assert p.returncode == 2, p
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr, p.stderr


def test_help_has_examples():
    for sub in ("theory", "simulate", "floquet", "table"):
        assert "examples:" in cli(sub, "--help").stdout
