"""``biped-walk sweep`` on dask.distributed (issue 13): the same grid on a LocalCluster of 1 and
of 2 workers writes bitwise the same lines; a sweep SIGKILLed half way keeps what it finished
and resumes to the lines of an uninterrupted sweep. No ROS here; the cluster is loopback only.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

EXE = [sys.executable, "-m", "biped_sim.app.cli", "sweep"]
SMALL = ["--a", "112,117", "--sigma", "0.03,0.05", "--walks", "300", "--seed", "3"]
RESUME = ["--a", "112:118:12", "--sigma", "0.05", "--walks", "1500", "--seed", "4"]


def _sweep(out, *args, workers="2"):
    p = subprocess.run([*EXE, *args, "--workers", workers, "--out", str(out), "--json"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout)


def _lines(path) -> list[str]:
    return sorted(line for line in path.read_text().splitlines() if line.strip())


def test_one_and_two_workers_write_the_same_lines(tmp_path):
    one, two = tmp_path / "one.jsonl", tmp_path / "two.jsonl"
    s1 = _sweep(one, *SMALL, workers="1")
    s2 = _sweep(two, *SMALL, workers="2")
    assert s1["ran"] == s2["ran"] == 4 and s1["already_done"] == 0
    assert _lines(one) == _lines(two)                       # bitwise, whatever the order
    rows = [json.loads(x) for x in _lines(one)]
    assert all(r["agree"] in (True, False) and r["mfpt_monte_carlo"] > 0 for r in rows), rows
    again = _sweep(one, *SMALL)                             # nothing left to do
    assert again["already_done"] == 4 and again["ran"] == 0 and _lines(one) == _lines(two)


def test_a_killed_sweep_resumes(tmp_path):
    out, full = tmp_path / "killed.jsonl", tmp_path / "full.jsonl"
    proc = subprocess.Popen([*EXE, *RESUME, "--workers", "2", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    t_end = time.monotonic() + 300
    while time.monotonic() < t_end and proc.poll() is None:
        if out.exists() and len(_lines(out)) >= 2:
            break
        time.sleep(0.05)            # polling a file, not the ROS graph
    assert proc.poll() is None, f"the sweep ended before it could be killed: {proc.stderr.read()}"
    os.killpg(proc.pid, signal.SIGKILL)                     # the sweep, its cluster, its workers
    proc.communicate()
    kept = len(_lines(out))
    assert 2 <= kept < 12, kept
    with open(out, "a") as f:                               # a line torn by the kill
        f.write('{"a": 113.0, "c": -5.')
    resumed = _sweep(out, *RESUME)
    assert resumed["already_done"] == kept and resumed["ran"] == 12 - kept, resumed
    _sweep(full, *RESUME)
    assert _lines(out) == _lines(full)


def test_basins_and_bifurcation_kinds(tmp_path):
    """--kind basins: the stride map's interval of the period-1 gait (its lower end solves
    f1(x_L) = -x_crit; 13's fixed point x01 (14) inside) and the full walker's rates plane;
    --kind bifurcation: the attractor of (13) is x01 (14) below the flip a1 = 119.709 (19) and
    (22)'s period-2 orbit x03, x04 above it (a = 119.75)."""
    from biped_sim.model.params import WalkerParams
    from biped_sim.theory.closed_form import fixed_points, period2_points, stride_map
    bas, bif = tmp_path / "bas.jsonl", tmp_path / "bif.jsonl"
    s = _sweep(bas, "--kind", "basins", "--a", "110,117", workers="2")
    assert s["ran"] == 2
    rows = {r["a"]: r for r in map(json.loads, _lines(bas))}
    for a, r in rows.items():
        P = WalkerParams(impulse_gain_a=a)
        st = r["stride_map"]
        assert r["kind"] == "basins" and st["applies"] and st["lo"] < fixed_points(P)[0] < st["hi"]
        assert abs(stride_map(st["lo"], P) - st["hi"]) < 1e-12     # f1(x_L) = -x_crit = hi
        assert 0.0 < r["rates_fractions"]["converged"] < 1.0 and r["rates_cells"] == 225
    assert rows[117.0]["stride_map"]["lo"] == __import__("pytest").approx(-0.216529186018, abs=1e-11)
    _sweep(bif, "--kind", "bifurcation", "--a", "117,119.75", workers="1")
    rows = {r["a"]: r for r in map(json.loads, _lines(bif))}
    x01 = fixed_points(WalkerParams())[0]
    assert rows[117.0]["period"] == 1 and abs(rows[117.0]["attractor"][-1] - x01) < 1e-9
    r = rows[119.75]
    assert r["period"] == 2 and r["escaped_at"] is None
    want = sorted(period2_points(WalkerParams(impulse_gain_a=119.75)))
    # just past the flip the 2-cycle attracts slowly (|Lambda_2| near 1): after the 2000-step
    # transient the iterates are still 1.6e-5 from (22)'s points (the period is detected from
    # the residuals' geometric shrinking, detect_period)
    assert max(abs(a - b) for a, b in zip(sorted(r["attractor"][-2:]), want)) < 1e-4
