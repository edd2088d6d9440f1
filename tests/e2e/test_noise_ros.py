"""Issue 13 through the ROS nodes: each noise source on, walked by ``biped-walk run`` (the
sensor noise with ``--processes``: the controller, in its own process, adds it), recorded and
analysed; the same seed gives the same bag contents, another seed another walk.

The oracles: the reference walker with the same parameters (its step starts to ``ROUND_TRIP``,
the same number of steps and the same end), and ``analyze``'s noise report, which sets what the
bag shows (states, commands, efforts, step_summary) against the counter-based draws the
parameters record fixes (``biped_sim.app.noise_report``): every source to a few ulps.
Domain ids 150-157.
"""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from mcap_ros2.reader import read_ros2_messages

from biped_sim.model.params import WalkerParams
from biped_sim.theory.closed_form import fixed_points

from e2e_runs import EXE, ROUND_TRIP, env, reference, run_argv, step_start_states

STEPS = 12
X01 = fixed_points(WalkerParams())[0]            # the paper's period-1 start, (14)
#: (flags, the noise report's source, the bag-against-draws tolerance: the impulse is solved
#: from the states by (3), a few ulps of rad/t_n over sin(beta)/(l m_H); the others are copied)
SOURCES = [
    (["--noise-impulse", "0.02"], "impulse", 1e-12, 150, False),
    (["--noise-torque", "0.0002"], "torque", 1e-15, 151, False),
    (["--noise-sensor-theta-dot", "0.0001", "--noise-sensor-gamma", "0.0001"], "sensor", 1e-12,
     152, True),
    (["--plant", "nonlinear", "--noise-terrain", "0.0001"], "terrain", 1e-15, 153, False),
    (["--plant", "nonlinear", "--noise-push", "0.0002"], "push", 1e-15, 154, False),
]


def _run(tmp_path, domain: int, name: str, *flags: str) -> tuple[dict, object]:
    bag = tmp_path / f"{name}.mcap"
    argv = run_argv(domain, "--law", "exact", f"--x0={X01!r}", "--steps", str(STEPS),
                    "--bag", str(bag), *flags)
    r = subprocess.run(argv, capture_output=True, text=True, env=env(domain), timeout=240)
    assert r.returncode in (0, 3), r.stderr[-2000:]         # done, or fell (a noisy walk may)
    a = subprocess.run([*EXE, "analyze", str(bag), "--json"], capture_output=True, text=True,
                       env=env(domain), timeout=120)
    assert a.returncode == 0, a.stderr
    return json.loads(a.stdout), bag


def _flags_params(flags) -> dict:
    out, it = {}, iter(flags)
    for f in it:
        if f != "--processes":
            out[f[2:].replace("-", "_")] = next(it)
    return out


@pytest.mark.parametrize("flags,source,tol,domain,processes", SOURCES,
                         ids=[s[1] for s in SOURCES])
def test_each_noise_source_through_the_nodes(tmp_path, flags, source, tol, domain, processes):
    flags = [*flags, "--seed", "7", *(["--processes"] if processes else [])]
    d, bag = _run(tmp_path, domain, source, *flags)
    noise = d["noise"]
    assert noise["on"] and noise["seed"] == 7 and list(noise["sources"]) == [source], noise
    given = _flags_params(flags)
    for k, v in given.items():
        key = "noise_seed" if k == "seed" else k
        if key.startswith("noise"):
            assert noise["parameters"][key] == float(v), (key, noise["parameters"])
            assert d["parameters"][key] == float(v)
    c = noise["sources"][source]
    assert c["max_abs_diff_from_draws"] <= tol, c
    if source == "sensor":        # the draws are what moved the commands off the true state
        assert c["max_abs_diff_without_draws"] > 1e3 * max(tol, c["max_abs_diff_from_draws"]), c
    if source == "terrain":
        assert c["frame_turn_max_abs_diff"] <= 1e-15, c
    if source == "push":
        # each step walked again from the bag's start (SI round trip: ROUND_TRIP) with the
        # draws' push: the unstable stance grows a start error by about e^tau (~50) to the strike
        assert c["resimulated_strike_max_abs_diff"] <= 50 * ROUND_TRIP, c
        assert c["push_time_max_abs_diff_s"] <= 1e-12, c
    # the reference walker with the same parameters walks the same walk
    params = WalkerParams.from_mapping(d["parameters"])
    ref = reference(params, STEPS)
    x = step_start_states(bag, params)
    n = min(x.size, ref.x.size)                  # the published step starts
    assert n >= ref.steps_walked
    assert d["steps"] == ref.steps_walked and d["fell"] == ref.fell, (d["fall_reason"], ref.fall_reason)
    assert np.max(np.abs(x[:n] - ref.x[:n])) <= ROUND_TRIP, x[:n] - ref.x[:n]
    assert d["steps"] >= 3, "the walk must show the noise over a few steps"
    e = d["energetics"]["totals"]["max_abs_balance_residual"]
    assert e <= 1e-12, d["energetics"]["totals"]      # the push's work in the balance too


def _contents(bag) -> dict[str, list[str]]:
    """Each topic's decoded messages (their repr: every float exactly), in order. Not the raw
    bytes: a message serialised in another process may carry up to 3 more bytes of CDR end
    padding (walker_markers: 1176 against 1173 bytes, equal fields)."""
    out: dict[str, list[str]] = {}
    for m in read_ros2_messages(str(bag)):
        if m.channel.topic not in ("/diagnostics", "/walker_parameters"):
            out.setdefault(m.channel.topic, []).append(repr(m.ros_msg))
    return out


def test_the_same_seed_gives_the_same_bag_contents(tmp_path):
    """Every message of the walk (the status, which counts the recorder's pauses, and the
    parameters echo aside), one process against --processes; another seed walks another walk."""
    flags = ["--plant", "nonlinear", "--noise-impulse", "0.02", "--noise-push", "0.0002",
             "--noise-terrain", "0.0001"]
    d1, b1 = _run(tmp_path, 155, "s1", *flags, "--seed", "11")
    d2, b2 = _run(tmp_path, 156, "s2", *flags, "--seed", "11", "--processes")
    d3, _ = _run(tmp_path, 157, "s3", *flags, "--seed", "12")
    c1, c2 = _contents(b1), _contents(b2)
    assert set(c1) == set(c2) and all(c1[t] == c2[t] for t in c1), \
        {t: (len(c1[t]), len(c2.get(t, []))) for t in c1 if c1[t] != c2.get(t)}
    assert d1["p"] == d2["p"] and d1["x"] == d2["x"]
    assert d3["p"][:3] != d1["p"][:3]
