"""The fuzz tier (issue 10): random flags and values for the offline subcommands, random params
files, random byte flips and truncations of a bag. Seeded (``derandomize``: the same inputs on
every run, so a failure is reproducible and CI cannot fail by chance), bounded (a fixed number
of examples, and each input must finish within :data:`PER_INPUT_S` or the test fails as a hang).

What every input must give: exit code 0 (a result) or 2 (one line on stderr naming the
problem); never a traceback, never an exception other than the ones that mean "refused"; JSON
output that is strict JSON (no NaN, no Infinity). The commands run in this process
(``biped_sim.app.cli.main.main``), which is what the console script runs (``entry`` adds
only the exit), so one process serves hundreds of inputs; ``run``, ``replay``
and ``figures`` start ROS nodes and are fuzzed at their input checks only (values that must be
refused before any node starts).
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import signal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from biped_sim.model.params import RunSettings, WalkerParams, specs

ROOT = Path(__file__).resolve().parents[2]
BAG = ROOT / "bags" / "period1_a117.mcap"
PER_INPUT_S = 30.0
#: ``BIPED_FUZZ_SCALE=N``: N times the examples, random (not derandomized) inputs: a hostile
#: sweep (the closing note of issue 10); the default 1 is the seeded tier of ``make test``
SCALE = int(os.environ.get("BIPED_FUZZ_SCALE", "1"))
FUZZ = settings(derandomize=SCALE == 1, database=None, deadline=None, max_examples=150 * SCALE,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


class Hang(Exception):
    pass


@contextlib.contextmanager
def bounded(seconds: float = PER_INPUT_S):
    """Fail an input that runs longer than ``seconds`` (SIGALRM: the tier never hangs)."""
    def alarm(signum, frame):
        raise Hang(f"no result within {seconds:g} s")
    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def cli(argv: list[str]) -> tuple[int, str, str]:
    """``biped-walk ARGV`` in this process: (exit code, stdout, stderr)."""
    from biped_sim.app.cli.main import main
    out, err = io.StringIO(), io.StringIO()
    with bounded(), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:            # argparse: a usage error
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def assert_clean(argv: list[str], code: int, out: str, err: str) -> None:
    assert code in (0, 2), (argv, code, err)
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and ": error: " in lines[0], (argv, err)
    assert "Traceback" not in err and "Traceback" not in out, (argv, err)
    if code == 0 and "--json" in argv:
        json.loads(out, parse_constant=lambda c: pytest.fail(f"{argv}: {c} in the JSON"))
    if code == 0 and "--json" not in argv:
        assert "nan" not in out.lower().replace("nonlinear", ""), (argv, out)


# -- values: in range, at the ends, out of range, not numbers -----------------------------
def _in_range(name: str):
    s = next(s for t in (WalkerParams, RunSettings) for s in specs(t) if s["name"] == name)
    if s["choices"]:
        return st.sampled_from(s["choices"])
    lo, hi = s["low"], s["high"]
    if s["integer"]:                        # the seed's 2**63 - 1 is not a float
        return st.one_of(st.sampled_from([lo, hi]), st.integers(lo, hi)).map(str)
    return st.one_of(st.sampled_from([lo, hi]), st.floats(lo, hi)).map(lambda v: f"{v!r}")


NASTY = st.sampled_from(["nan", "-nan", "inf", "-inf", "1e-310", "-1e-300", "1e308", "-1e308",
                         "0", "-0", "", "abc", "1e", "0x10", "1_000", " 5", "5 ", "١٢"])


def _flag(name: str) -> str:
    s = next(s for t in (WalkerParams, RunSettings) for s in specs(t) if s["name"] == name)
    return "--" + (s["flag"] or name.replace("_", "-"))


WALKER = [s["name"] for s in specs(WalkerParams)]


@st.composite
def walker_flags(draw, max_flags: int = 4) -> list[str]:
    names = draw(st.lists(st.sampled_from(WALKER), max_size=max_flags, unique=True))
    argv: list[str] = []
    for n in names:
        value = draw(st.one_of(_in_range(n), NASTY))
        argv.append(f"{_flag(n)}={value}")
    return argv


@pytest.mark.parametrize("command", ["theory", "floquet"])
@FUZZ
@given(flags=walker_flags(), as_json=st.booleans())
def test_theory_and_floquet_fuzz(command, flags, as_json):
    argv = [command, *flags, *(["--json"] if as_json else [])]
    assert_clean(argv, *cli(argv))


@FUZZ
@given(flags=walker_flags(), steps=st.sampled_from(["0", "1", "7", "-1", "1.5", "nan"]),
       step_size=st.sampled_from([None, "1e-4", "0.5", "0.6", "1e-300", "0"]), as_json=st.booleans())
def test_simulate_fuzz(flags, steps, step_size, as_json):
    argv = ["simulate", *flags, f"--steps={steps}",
            *([f"--step-size={step_size}"] if step_size else []), *(["--json"] if as_json else [])]
    assert_clean(argv, *cli(argv))


@settings(FUZZ, max_examples=25 * SCALE)
@given(flags=walker_flags(max_flags=2), lo=st.sampled_from(["0.5", "110", "-1", "nan", "300"]),
       hi=st.sampled_from(["120", "300", "1e308", "0.1"]), n=st.sampled_from(["2", "3", "0", "-2"]),
       param=st.sampled_from(["a", "c"]))
def test_bifurcation_fuzz(flags, lo, hi, n, param):
    argv = ["bifurcation", *flags, f"--param={param}", f"--min={lo}", f"--max={hi}", f"--n={n}",
            "--json"]
    assert_clean(argv, *cli(argv))


RUN_NAMES = [s["name"] for s in specs(RunSettings)]


@settings(FUZZ, max_examples=40 * SCALE)
@given(name=st.sampled_from(WALKER + RUN_NAMES), value=NASTY)
def test_run_refuses_bad_values_before_any_node_starts(name, value):
    """A value of NASTY that is out of range must be refused; one in range ("0", "1e308"
    for a wide range) is skipped here: it would start a walk."""
    from biped_sim.model.params import check_value, coerce
    try:
        check_value(name, coerce(name, value))
        return                                  # a valid value: nothing to refuse
    except ValueError:
        pass
    argv = ["run", f"{_flag(name)}={value}", "--domain-id=177", "--startup-timeout=1"]
    code, out, err = cli(argv)
    assert code == 2, (argv, code, err)
    assert_clean(argv, code, out, err)


# -- params files ---------------------------------------------------------------------------
KEYS = st.sampled_from(WALKER + RUN_NAMES + ["bogus", "use_sim_time", "wait_for", ""])
VALUES = st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
                   st.text(max_size=8), st.booleans(), st.none(), st.lists(st.integers(), max_size=3))


@settings(FUZZ, max_examples=300 * SCALE)
@given(doc=st.one_of(
    st.dictionaries(st.sampled_from(["/**", "/*", "biped_simulator", "biped_controller", "camera"]),
                    st.fixed_dictionaries({"ros__parameters": st.dictionaries(KEYS, VALUES, max_size=4)}),
                    max_size=3),
    st.text(max_size=80), st.binary(max_size=80).map(lambda b: b.decode("latin-1"))))
def test_random_params_files_are_read_or_refused_in_one_line(tmp_path, doc):
    import yaml
    from biped_sim.bag import contract
    from biped_sim.model.params_file import ParamsFileError, read_params_file, split_values
    path = tmp_path / "p.yaml"
    path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc), encoding="utf-8")
    with bounded():
        try:
            split_values(read_params_file(str(path), contract.STACK_NODES))
        except ParamsFileError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc), exc
        except ValueError as exc:               # a value out of range, named
            assert "\n" not in str(exc) and "not accepted" in str(exc), exc


# -- bags: byte flips and truncations ---------------------------------------------------------
_DATA = BAG.read_bytes()


@settings(FUZZ, max_examples=200 * SCALE)
@given(flips=st.lists(st.tuples(st.integers(0, len(_DATA) - 1), st.integers(1, 255)),
                      min_size=0, max_size=3),
       cut=st.one_of(st.none(), st.integers(0, len(_DATA))),
       skip=st.booleans())
def test_damaged_bags_are_analyzed_or_refused_in_one_line(tmp_path, flips, cut, skip):
    data = bytearray(_DATA)
    for pos, xor in flips:
        data[pos] ^= xor
    if cut is not None:
        data = data[:cut]
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    for command in (["analyze", str(path), "--json", *(["--skip-corrupt"] if skip else [])],
                    ["info", str(path), "--json"]):
        assert_clean(command, *cli(command))
