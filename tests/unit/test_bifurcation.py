"""Bifurcation analysis (the paper's Fig 8): stride map (13), simulated walker, onsets, delta, Lyapunov.

Oracles: the paper's closed form (19) for a1 (biped_sim.theory.closed_form.a1), the period-2 points (22)
(closed_form.period2_points), and the conjugacy of (13) to z -> z^2 + mu (module docstring of
biped_sim.theory.bifurcation): mu_1 = -3/4, mu_2 = -5/4 exactly, mu_3 = -1.3680989394 and
mu_inf = -1.4011551890 to the 10 digits quoted (so 1e-5 relative is far looser than the oracle).
"""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from biped_controller.laws import impulse, torque_law
from biped_sim.theory import bifurcation
from biped_sim.theory import closed_form
from biped_sim.theory.floquet import return_map
from biped_sim.model.hybrid import walk
from biped_sim.model.params import WalkerParams

PAPER = WalkerParams()                                     # beta 0.4, c -5.5, m_H 10, l 1


@pytest.fixture(scope="module")
def onsets_a():
    return bifurcation.period_doubling_points(PAPER, "a", 6)


def test_conjugacy_mu_matches_paper_a1_closed_form_19():
    mu1 = bifurcation.mu_of(PAPER, "a", closed_form.a1(PAPER))
    assert mu1 == pytest.approx(-0.75, abs=1e-14), f"mu(a1 of (19)) = {mu1}, expected -3/4"
    assert bifurcation.closed_form_onsets(PAPER, "a")["a1"] == pytest.approx(119.709168, abs=5e-7), \
        "closed-form a1 from mu_1 = -3/4 differs from the README's 119.709168"


def test_stride_map_at_is_closed_form_stride_map_with_the_swept_value_substituted():
    """bifurcation.stride_map_at(x, params, param, value) is (13) of closed_form.stride_map(x,
    params) at params.replace(<param>=value), elementwise over an array of values."""
    xs = np.array([-0.25, -0.2083, -0.15])
    for param, field, values in (("a", "impulse_gain_a", [60.0, 117.0, 130.0]),
                                 ("c", "impulse_offset_c", [-8.0, -5.5, -1.0])):
        got = bifurcation.stride_map_at(xs, PAPER, param, np.array(values))
        want = [closed_form.stride_map(float(x), PAPER.replace(**{field: v}))
                for x, v in zip(xs, values)]
        assert np.allclose(got, want, rtol=0.0, atol=1e-15), f"{param}: {got} vs {want}"
        slope = bifurcation.stride_map_slope_at(xs, PAPER, param, np.array(values))
        want_slope = [closed_form.stride_map_slope(float(x), PAPER.replace(**{field: v}))
                      for x, v in zip(xs, values)]
        assert np.allclose(slope, want_slope, rtol=0.0, atol=1e-15), f"{param} slope: {slope}"


def test_numerical_a1_equals_closed_form_19(onsets_a):
    assert onsets_a[0].index == 1 and onsets_a[0].period == 1, "first onset is the period-1 flip"
    assert abs(onsets_a[0].value - closed_form.a1(PAPER)) < 1e-6, \
        f"numerical a1 {onsets_a[0].value!r} vs (19) {closed_form.a1(PAPER)!r}"
    # the flip happens at the fixed point the paper gives in closed form, x01(a1)
    assert abs(onsets_a[0].x - closed_form.x01_at_a1(PAPER)) < 1e-9, "cycle point at a1 is not x01(a1)"


def test_numerical_a2_a3_a4_equal_conjugacy_closed_forms(onsets_a):
    cf = bifurcation.closed_form_onsets(PAPER, "a")
    for n in (2, 3, 4):
        num = onsets_a[n - 1].value
        rel = abs(num - cf[f"a{n}"]) / cf[f"a{n}"]
        assert rel < 1e-5, f"a{n}: numerical {num!r} vs closed form {cf[f'a{n}']!r} (rel {rel:.2e})"
    # a2 exactly (mu_2 = -5/4 is exact): much tighter than the brief's 1e-5
    assert abs(onsets_a[1].value - cf["a2"]) / cf["a2"] < 1e-10, "a2 not at mu = -5/4 to 1e-10"


def test_a2_is_where_the_paper_period2_orbit_22_has_multiplier_minus_one(onsets_a):
    a2 = onsets_a[1].value
    x03, x04 = closed_form.period2_points(PAPER, a2)
    lam = closed_form.stride_map_slope(x03, PAPER.replace(impulse_gain_a=a2)) * \
        closed_form.stride_map_slope(x04, PAPER.replace(impulse_gain_a=a2))
    assert lam == pytest.approx(-1.0, abs=1e-9), f"multiplier of (22)'s orbit at a2 is {lam}"


def test_feigenbaum_delta_from_a1_to_a4(onsets_a):
    est = bifurcation.feigenbaum_estimates([o.value for o in onsets_a[:4]])
    assert len(est) == 2, "a1..a4 give two ratio estimates"
    # delta_n -> 4.6692 only as n -> infinity (error shrinking roughly by 1/delta per level):
    # from a1..a3 the ratio is 4.234, from a2..a4 it is 4.552, hence the 0.2 tolerance
    assert abs(est[-1] - bifurcation.FEIGENBAUM_DELTA) < 0.2, f"delta estimate {est[-1]} not near 4.669"
    assert abs(est[0] - bifurcation.FEIGENBAUM_DELTA) > abs(est[-1] - bifurcation.FEIGENBAUM_DELTA), \
        "the estimates do not converge towards delta"
    more = bifurcation.feigenbaum_estimates([o.value for o in onsets_a])
    assert abs(more[-1] - bifurcation.FEIGENBAUM_DELTA) < 0.01, f"with a1..a6 delta estimate {more[-1]}"
    cf_inf = bifurcation.closed_form_onsets(PAPER, "a")["a_inf"]
    assert onsets_a[-1].value < cf_inf and cf_inf - onsets_a[-1].value < 0.05, \
        "onsets do not accumulate below the Feigenbaum point a_inf"


def test_sweeping_c_gives_c_n_from_the_same_mu_relation():
    q = PAPER.replace(impulse_gain_a=117.0)
    on = bifurcation.period_doubling_points(q, "c", 3)
    cf = bifurcation.closed_form_onsets(q, "c")
    assert len(on) == 3, "three c-onsets expected"
    for o in on:
        rel = abs(o.value - cf[f"c{o.index}"]) / abs(cf[f"c{o.index}"])
        assert rel < 1e-5, f"c{o.index}: {o.value} vs {cf[f'c{o.index}']}"
    assert on[0].value < 0 and on[1].value < on[0].value, "the cascade runs to more negative c"


@pytest.fixture(scope="module")
def map_sweep():
    vals = np.array([117.0, 120.0, 150.0, 205.0, 250.0, 260.0, 275.0,
                     bifurcation.value_of_mu(-1.76, PAPER, "a")])
    return bifurcation.sweep(PAPER, "a", vals)


def test_classification_period1_period2_chaos_escape(map_sweep):
    r = map_sweep
    assert r.period[0] == 1 and r.classification[0] == "period-1", "a=117 is period-1 and walkable"
    assert r.period[1] == 2, f"a=120: map period {r.period[1]}, expected 2"
    assert r.classification[1] == "infeasible", \
        "a=120: the period-2 orbit has x03 = -0.195 >= -beta/2: the walker cannot pass midstance"
    assert r.period[2] == 2, "a=150 lies in (a1, a2): period 2"
    for i in (3, 4, 5):
        assert r.period[i] is None and r.lyapunov[i] > 0.1, \
            f"a={r.values[i]} beyond a_inf: aperiodic with positive exponent, got " \
            f"{r.period[i]}, {r.lyapunov[i]}"
    assert r.classification[6] == "escaped" and r.escape_step[6] > 0, \
        "a=275 > a_escape (mu < -2): the orbit escapes"
    assert r.period[7] == 3, "mu = -1.76 is in the period-3 window of z^2 + mu"


def test_lyapunov_at_period1_equals_log_lambda01(map_sweep):
    lam = closed_form.theory(PAPER).lambda01
    assert abs(map_sweep.lyapunov[0] - math.log(abs(lam))) < 1e-9, \
        f"map exponent {map_sweep.lyapunov[0]!r} vs log|lambda01| {math.log(abs(lam))!r}"


def test_hybrid_walker_at_a120_falls_at_step_161_as_in_readme():
    h = bifurcation.hybrid_sweep(PAPER.replace(torque_law="exact"), "a", [117.0, 119.75, 120.0],
                       torque_law("exact"), impulse, 200, 32)
    assert not h[0]["fell"] and h[0]["period"] == 1, "a=117 exact law walks period-1"
    assert abs(h[0]["lyapunov"] - math.log(0.977275)) < 1e-3, \
        f"walker exponent at a=117 {h[0]['lyapunov']} vs log|lambda01| (200 transient steps)"
    assert not h[1]["fell"], "a=119.75 is in the walkable period-2 range (119.709, 119.7997)"
    assert h[2]["fell"] and h[2]["fall_step"] == 161, \
        f"a=120 exact-law walk: fell={h[2]['fell']} at {h[2]['fall_step']}, README says step 161"
    assert "midstance" in h[2]["fall_reason"] or "never reaches" in h[2]["fall_reason"], \
        h[2]["fall_reason"]


def test_hybrid_exponent_derivative_equals_finite_difference_of_return_map():
    q = PAPER.replace(plant="nonlinear", torque_law="exact")
    law = torque_law("exact")
    x, beta = -0.25, q.strike_angle
    s = np.array([0.5 * beta, x, -0.5 * beta, math.cos(beta) * x])
    r = walk(q, law, impulse, 1, start=s)
    d_ours = math.exp(bifurcation.hybrid_lyapunov(r, 0, 1))
    eps = 1e-6
    fd = (return_map(s + [0, eps, 0, 0], q, law, impulse)[1]
          - return_map(s - [0, eps, 0, 0], q, law, impulse)[1]) / (2 * eps)
    assert abs(d_ours - abs(fd)) < 1e-7, f"|dx'/dx| ours {d_ours} vs finite difference {fd}"


def test_detect_period_tolerance_and_converging_orbits():
    assert bifurcation.detect_period(np.tile([1.0, 2.0, 3.0, 4.0], 8)) == 4, "exact period 4"
    assert bifurcation.detect_period(np.sin(np.arange(64.0))) is None, "quasi-periodic is aperiodic"
    k = np.arange(32.0)
    assert bifurcation.detect_period(-0.2 + 1e-4 * (-0.98) ** k) == 1, \
        "a geometric oscillating approach to a fixed point is period 1, not 2"


def test_library_import_pulls_neither_matplotlib_nor_rclpy():
    code = ("import sys, biped_sim.theory.bifurcation; "
            "assert 'matplotlib' not in sys.modules and 'rclpy' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


# -- CLI ---------------------------------------------------------------------------------------

def cli(*args):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.run([sys.executable, "-m", "biped_sim.app.cli", "bifurcation", *args],
                          capture_output=True, text=True, timeout=300, env=env)


def test_cli_json_keys_and_png(tmp_path):
    png = tmp_path / "fig8.png"
    p = cli("--param", "a", "--min", "100", "--max", "280", "--n", "37", "--hybrid-transient",
            "50", "--hybrid-keep", "16", "--out", str(png), "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    for key in ("param", "values", "period", "classification", "a1", "a2", "a3", "a4",
                "closed_form", "feigenbaum_delta", "lyapunov", "infeasible_ranges",
                "escape_ranges", "hybrid"):
        assert key in d, f"--json lacks {key}"
    for key in ("a1", "a2", "a3", "a_inf"):
        assert key in d["closed_form"], f"closed_form lacks {key}"
    for key in ("period", "fell", "fall_step"):
        assert key in d["hybrid"] and len(d["hybrid"][key]) == 37, f"hybrid lacks {key}"
    assert d["param"] == "a" and len(d["values"]) == len(d["period"]) == 37
    assert abs(d["a1"] - 119.709168) < 1e-6, "JSON a1"
    assert d["escape_ranges"] and d["escape_ranges"][-1][1] == 280.0, "escape up to a = 280"
    assert png.exists() and png.stat().st_size > 10_000, "PNG not written"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"


@pytest.mark.parametrize("args,needle", [
    (["--min", "10", "--max", "5"], "--min"),
    (["--min", "5", "--max", "5"], "--min"),
    (["--n", "1", "--min", "1", "--max", "2"], "--n"),
    (["--min", "0", "--max", "300"], "impulse_gain_a=0.0"),
    (["--param", "c", "--min", "-5", "--max", "1"], "impulse_offset_c=1.0"),
    (["--min", "nan", "--max", "3"], "nan"),
    (["--param", "beta"], "beta"),
    (["--min", "abc"], "abc"),
])
def test_cli_bad_input_one_line_exit_2(args, needle):
    p = cli(*args, "--no-hybrid")
    assert p.returncode == 2, f"exit {p.returncode} for {args}: {p.stderr}"
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], f"stderr for {args}: {p.stderr!r}"
    assert "Traceback" not in p.stderr
