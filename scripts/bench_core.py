#!/usr/bin/env python3
"""Benchmark one walker step (torque law + swing to heel strike + impact) against plain scipy.

For every plant (linear, cubic, nonlinear) and torque law (paper, measured, exact) one step is
taken from the period-1 fixed point ``(beta/2, x01, -beta/2, cos(beta) x01)`` (paper defaults:
beta = 0.4, a = 117, c = -5.5), measured side by side in one run:

- ours:      the law of :mod:`biped_controller.laws` + the compiled DOP853 kernel
             :func:`biped_sim.model.integrator.integrate_to_guard` (closed form (10) on the linear plant, the compiled DOP853 kernel otherwise) + impulse (6) + impact map (5);
- baseline:  the same law formula (paper, measured) or ``scipy.optimize.brentq`` on u (exact)
             around ``scipy.integrate.solve_ivp(method="DOP853")`` with ``biped_sim.model.plants.rhs``
             and a terminal event on ``2 theta + beta = 0``; rtol = atol and the brentq xtol
             are tightened (determined empirically in this run, and printed) until the strike
             state is within 1e-10 of the reference;
- reference: the closed form (10) on the linear plant, solve_ivp DOP853 rtol = atol = 1e-13
             otherwise (for the exact law with u from a brentq at xtol 1e-15 on it);
- closed form (linear plant only): tau from (11), u from (12), the state from (10), impact.

Only single steps are timed (the paper and measured laws fall on the cubic and nonlinear
plants after the first step). Timings use ``time.perf_counter`` over batches of calls after
a warm-up call; the numba JIT compile (or on-disk cache load) is reported separately, and a
cold compile is measured in a subprocess with an empty ``NUMBA_CACHE_DIR``. Finally the
steps per second of a ``hybrid.walk`` with the exact law are measured on each plant.

Example:
    .venv/bin/python scripts/bench_core.py                       # the default run (~45 s)
    .venv/bin/python scripts/bench_core.py --repeats 3 --walk-steps 2000 --json /tmp/bench.json
"""
from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

_T_IMPORT0 = time.perf_counter()
import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402
from scipy.optimize import brentq  # noqa: E402

from biped_sim.model import dop853, hybrid, integrator, plants
from biped_sim.theory import closed_form
from biped_sim.model.params import PLANTS, TORQUE_LAWS, WalkerParams
from biped_controller import laws  # noqa: E402
_T_IMPORT = time.perf_counter() - _T_IMPORT0

#: required agreement of the strike state (max abs over the 4 components)
ACCURACY = 1e-10
#: rtol = atol of the high-accuracy reference (scipy refuses rtol < 100 eps = 2.2e-14)
REF_TOL = 1e-13
#: candidate solve_ivp rtol = atol, loosest first
TOL_LADDER = [m * 10.0 ** -e for e in range(6, 13) for m in (1.0, 0.5, 0.2)] + [REF_TOL]
#: candidate brentq xtol, loosest first
XTOL_LADDER = [m * 10.0 ** -e for e in range(6, 15) for m in (1.0, 0.5, 0.2)] + [1e-15]
#: half-width of the brentq bracket around the measured-law torque (the same start Newton has)
BRACKET = 0.1
SPEEDUP_TARGET = 10.0
T_MAX = integrator.DEFAULT_T_MAX


# --------------------------------------------------------------------------- the three steps
def our_step(law: Callable, params: WalkerParams, pid: int, beta: float, s: np.ndarray):
    """What one iteration of :func:`biped_sim.model.hybrid.walk` does (less its bookkeeping)."""
    u = float(law(s, params))
    status, tau, y = integrator.integrate_to_guard(pid, s, u, beta)
    p = laws.impulse(float(y[1]), params)
    return u, status, tau, y[:4], hybrid.impact(y[:4], p, params)


def _strike_event(beta: float):
    def event(t, y):
        return 2.0 * y[0] + beta
    event.terminal = True
    event.direction = -1
    return event


def ivp_strike(plant: str, s: np.ndarray, u: float, beta: float, tol: float):
    """solve_ivp DOP853 to heel strike: (tau, strike state (4,), nfev)."""
    sol = solve_ivp(lambda t, y: plants.rhs(plant, y, u), (0.0, T_MAX), s, method="DOP853",
                    rtol=tol, atol=tol, events=_strike_event(beta))
    if sol.status != 1 or len(sol.t_events[0]) == 0:
        raise RuntimeError(f"solve_ivp found no heel strike ({plant}, u={u!r}): {sol.message}")
    return float(sol.t_events[0][0]), np.asarray(sol.y_events[0][0]), int(sol.nfev)


def ivp_exact_u(plant: str, s: np.ndarray, beta: float, tol: float, xtol: float,
                params: WalkerParams, full: bool = False):
    """brentq for u with gamma(strike) = +beta/2, bracket measured-law u +- BRACKET (widened if needed)."""
    u0 = laws.measured_torque(s, params)
    f = lambda u: ivp_strike(plant, s, u, beta, tol)[1][2] - 0.5 * beta  # noqa: E731
    lo, hi = u0 - BRACKET, u0 + BRACKET
    flo, fhi = f(lo), f(hi)
    while flo * fhi > 0.0:
        lo, hi = u0 - 2.0 * (u0 - lo), u0 + 2.0 * (hi - u0)
        if hi - lo > 1e3:
            raise RuntimeError(f"no sign change of gamma - beta/2 around u={u0!r}")
        flo, fhi = f(lo), f(hi)
    u, res = brentq(f, lo, hi, xtol=xtol, full_output=True)
    return (u, res.function_calls + 2) if full else u


def baseline_step(law_name: str, law: Callable, plant: str, params: WalkerParams, beta: float,
                  s: np.ndarray, tol: float, xtol: float):
    """The plain scipy step: law formula or brentq, one more solve_ivp, impulse, impact."""
    if law_name == "exact":
        u = ivp_exact_u(plant, s, beta, tol, xtol, params)
    else:
        u = float(law(s, params))
    tau, y, _ = ivp_strike(plant, s, u, beta, tol)
    p = laws.impulse(float(y[1]), params)
    return u, tau, y, hybrid.impact(y, p, params)


def linear_closed_form_state(s, u: float, t: float) -> np.ndarray:
    """The linear swing phase (10), general start: state at time t."""
    th0, thd0, ga0, gad0 = (float(v) for v in s)
    ep, em = math.exp(t), math.exp(-t)
    A, B = 0.5 * (th0 + thd0), 0.5 * (th0 - thd0)
    th, thd = A * ep + B * em, A * ep - B * em
    C, D = ga0 - 0.5 * th0 - u, gad0 - 0.5 * thd0
    c, sn = math.cos(t), math.sin(t)
    return np.array([th, thd, C * c + D * sn + 0.5 * th + u, -C * sn + D * c + 0.5 * thd])


def closed_form_step(params: WalkerParams, s: np.ndarray):
    """The paper's closed-form step on the linear plant: (11), (12), (10), (6), (5)."""
    beta = params.strike_angle
    th0, thd0, ga0, gad0 = s.tolist()
    tau = closed_form.step_time(thd0, beta)                                        # (11)
    c, sn = math.cos(tau), math.sin(tau)
    u = (0.75 * beta * (c + 1.0) - (gad0 - 0.5 * thd0) * sn) / (1.0 - c)    # (12)
    ep, em = math.exp(tau), math.exp(-tau)
    A, B = 0.5 * (th0 + thd0), 0.5 * (th0 - thd0)
    th, thd = A * ep + B * em, A * ep - B * em                                # (10)
    C, D = ga0 - 0.5 * th0 - u, gad0 - 0.5 * thd0
    y = np.array([th, thd, C * c + D * sn + 0.5 * th + u, -C * sn + D * c + 0.5 * thd])
    p = laws.impulse(thd, params)                                             # (6)
    return u, tau, y, hybrid.impact(y, p, params)                             # (5)


# --------------------------------------------------------------------------- timing helpers
def _batch(fn: Callable[[], Any], number: int) -> float:
    """Seconds per call of fn over one batch of ``number`` calls (gc off, like timeit)."""
    gc_was = gc.isenabled()
    gc.disable()
    try:
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        dt = time.perf_counter() - t0
    finally:
        if gc_was:
            gc.enable()
    return dt / number


def _autorange(fn: Callable[[], Any], min_time: float) -> int:
    """Smallest number of calls (1, 2, 5, 10, ...) whose batch takes >= min_time."""
    number = 1
    while True:
        if _batch(fn, number) * number >= min_time:
            return number
        number = number * 2 if str(number)[0] in "15" else number * 5 // 2


def _timed_first_call(fn: Callable[[], Any]):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _maxabs(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a, dtype=float)[:4] - np.asarray(b, dtype=float)[:4])))


def _loosest_stable(ladder, err_of: Callable[[float], float]):
    """Loosest entry whose error, and that of every tighter entry, is <= ACCURACY.

    Returns (value, error at it, [(value, error), ...]); (None, nan, ...) if even the tightest fails.
    """
    errs = [(v, err_of(v)) for v in ladder]
    choice, err = None, math.nan
    for v, e in reversed(errs):
        if e <= ACCURACY:
            choice, err = v, e
        else:
            break
    return choice, err, errs


def cold_compile() -> dict:
    """Import + first call in a fresh interpreter with an empty numba cache: the real JIT cost."""
    code = (
        "import json, time\n"
        "t0 = time.perf_counter()\n"
        "import numpy as np\n"
        "from biped_sim.model import dop853, integrator\n"
        "t1 = time.perf_counter()\n"
        "s = np.array([0.2, -0.2083247156166392, -0.2, -0.19187977])\n"
        "integrator.integrate_to_guard(0, s, 0.012, 0.4, closed_form=False)\n"
        "t2 = time.perf_counter()\n"
        "integrator.integrate_to_guard(2, s, 0.012, 0.4, sensitivity=True)\n"
        "t3 = time.perf_counter()\n"
        "st = dop853._integrate_to_guard.stats\n"
        "print(json.dumps(dict(import_s=t1 - t0, first_call_s=t2 - t1, second_call_s=t3 - t2,\n"
        "                      cache_hits=sum(st.cache_hits.values()),\n"
        "                      cache_misses=sum(st.cache_misses.values()))))\n")
    with tempfile.TemporaryDirectory(prefix="bench_numba_cache_") as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp, PYTHONDONTWRITEBYTECODE="1")
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=600)
        wall = time.perf_counter() - t0
    if res.returncode != 0:
        return dict(error=res.stderr.strip().splitlines()[-1] if res.stderr.strip() else "failed")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["subprocess_wall_s"] = wall
    return out


# --------------------------------------------------------------------------- main
def _parse_args(argv) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="example:\n  .venv/bin/python scripts/bench_core.py --repeats 3 --json /tmp/bench.json",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=10,
                    help="timed rounds per method and combination; the median round is reported "
                         "(default: %(default)s; the default run takes about 45 s on 2 cores)")
    ap.add_argument("--min-time", type=float, default=0.1,
                    help="seconds a round of calls lasts at least (default: %(default)s)")
    ap.add_argument("--walk-steps", type=int, default=10_000,
                    help="steps of the exact-law walk timed on each plant (default: %(default)s)")
    ap.add_argument("--no-cold-compile", action="store_true",
                    help="skip measuring the cold numba compile in a subprocess")
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON to PATH")
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.min_time <= 0.0 or args.walk_steps < 0:
        ap.error("--repeats >= 1, --min-time > 0 and --walk-steps >= 0 are needed")
    return args


def _warm_up(s0: np.ndarray, beta: float, cold: bool) -> dict[str, Any]:
    """The first kernel call (cache hit or JIT) and, with ``cold``, a cold compile."""
    compile_info: dict[str, Any] = dict(import_s=_T_IMPORT)
    t_first, _ = _timed_first_call(lambda: integrator.integrate_to_guard(0, s0, 0.0, beta, closed_form=False))
    st = dop853._integrate_to_guard.stats
    compile_info.update(first_call_s=t_first, cache_hits=sum(st.cache_hits.values()),
                        cache_misses=sum(st.cache_misses.values()), cache_path=st.cache_path)
    how = "loaded from the numba on-disk cache" if compile_info["cache_hits"] else "JIT compiled"
    print(f"\nwarm-up (not in the timings): import {_T_IMPORT * 1e3:.0f} ms; first kernel call "
          f"{t_first * 1e3:.1f} ms ({how}, hits={compile_info['cache_hits']}, "
          f"misses={compile_info['cache_misses']})")
    if cold:
        cold_info = cold_compile()
        compile_info["cold"] = cold_info
        if "error" in cold_info:
            print(f"cold compile subprocess failed: {cold_info['error']}")
        else:
            print(f"cold numba compile (fresh interpreter, empty NUMBA_CACHE_DIR): first call "
                  f"{cold_info['first_call_s']:.2f} s (misses={cold_info['cache_misses']}), import "
                  f"{cold_info['import_s'] * 1e3:.0f} ms, next call {cold_info['second_call_s'] * 1e3:.2f} ms")
    return compile_info


def _combinations(base_params: WalkerParams) -> list[dict]:
    combos = []
    for plant in PLANTS:
        params = base_params.replace(plant=plant)
        pid = plants.plant_id(plant)
        for law_name in TORQUE_LAWS:
            law = laws.torque_law(law_name)
            combos.append(dict(plant=plant, law=law_name, params=params.replace(torque_law=law_name),
                               pid=pid, fn=law))
    return combos


def _references(combos: list[dict], s0: np.ndarray, beta: float) -> float:
    """Each combination's reference u, step time and strike state; the reference self-check."""
    print("\nreferences: closed form (10) on linear; solve_ivp DOP853 rtol=atol=1e-13 otherwise")
    for c in combos:
        plant, params = c["plant"], c["params"]
        if c["law"] == "exact" and plant != "linear":
            c["u_ref"] = ivp_exact_u(plant, s0, beta, REF_TOL, 1e-15, params)
        else:
            c["u_ref"] = float(c["fn"](s0, params))   # closed-form law: exact u (linear: exact law)
        if plant == "linear":
            tau_ref = closed_form.step_time(float(s0[1]), beta)
            c["ref"] = linear_closed_form_state(s0, c["u_ref"], tau_ref)
            c["tau_ref"] = tau_ref
        else:
            c["tau_ref"], c["ref"], _ = ivp_strike(plant, s0, c["u_ref"], beta, REF_TOL)
    lin = combos[0]
    _, ivp_lin, _ = ivp_strike("linear", s0, lin["u_ref"], beta, REF_TOL)
    ref_check = _maxabs(ivp_lin, lin["ref"])
    print(f"  reference self-check: solve_ivp rtol=atol=1e-13 vs closed form (10), linear plant: "
          f"{ref_check:.2e}")
    return ref_check


def _baseline_tolerances(combos: list[dict], s0: np.ndarray, beta: float) -> None:
    """The loosest baseline tolerances that meet ACCURACY, determined empirically."""
    print(f"\nbaseline tolerance (loosest rtol=atol [and brentq xtol] whose strike state, and that of "
          f"every tighter setting, is within {ACCURACY:g} of the reference):")
    for c in combos:
        plant, params = c["plant"], c["params"]
        # integration accuracy at the reference torque
        tol, err, _ = _loosest_stable(
            TOL_LADDER, lambda t: _maxabs(ivp_strike(plant, s0, c["u_ref"], beta, t)[1], c["ref"]))
        if tol is None:
            tol = TOL_LADDER[-1]
        xtol, nbrent = math.nan, 0
        if c["law"] == "exact":
            i = TOL_LADDER.index(tol)
            while True:
                xtol, err, _ = _loosest_stable(
                    XTOL_LADDER, lambda xt: _maxabs(ivp_strike(
                        plant, s0, ivp_exact_u(plant, s0, beta, TOL_LADDER[i], xt, params),
                        beta, TOL_LADDER[i])[1], c["ref"]))
                if xtol is not None or i == len(TOL_LADDER) - 1:
                    break
                i += 1
            tol = TOL_LADDER[i]
            if xtol is None:
                xtol = XTOL_LADDER[-1]
            _, nbrent = ivp_exact_u(plant, s0, beta, tol, xtol, params, full=True)
        nfev = ivp_strike(plant, s0, c["u_ref"], beta, tol)[2]
        c.update(tol=tol, xtol=xtol, brent_evals=nbrent, nfev=nfev)
        extra = (f", brentq xtol={xtol:.0e} ({nbrent} solve_ivp calls + 1)"
                 if c["law"] == "exact" else "")
        print(f"  {plant:9s} {c['law']:8s}: rtol=atol={tol:.0e} ({nfev} rhs evaluations){extra}")


def _warm_calls(combos: list[dict], s0: np.ndarray, beta: float) -> None:
    """Each method's callable, its first (warm-up) call and the accuracy of its result."""
    for c in combos:
        plant, params, pid, fn, law_name = c["plant"], c["params"], c["pid"], c["fn"], c["law"]
        c["ours_call"] = lambda fn=fn, params=params, pid=pid: our_step(fn, params, pid, beta, s0)
        c["base_call"] = (lambda law_name=law_name, fn=fn, plant=plant, params=params,
                          tol=c["tol"], xtol=c["xtol"]:
                          baseline_step(law_name, fn, plant, params, beta, s0, tol, xtol))
        c["warm_ours_s"], o = _timed_first_call(c["ours_call"])
        c["warm_base_s"], b = _timed_first_call(c["base_call"])
        if o[1] != integrator.STRIKE:
            raise RuntimeError(f"{plant}/{law_name}: our step ended with "
                               f"{integrator.STATUS_TEXT[int(o[1])]}")
        c.update(u_ours=o[0], tau_ours=float(o[2]), strike_ours=np.asarray(o[3]),
                 u_base=b[0], tau_base=b[1], strike_base=b[2])
        c["err_ours"] = _maxabs(c["strike_ours"], c["ref"])
        c["err_base"] = _maxabs(c["strike_base"], c["ref"])
        c["ours_vs_base"] = _maxabs(c["strike_ours"], c["strike_base"])
        c["pass"] = c["err_ours"] <= ACCURACY and c["err_base"] <= ACCURACY
        if plant == "linear":
            c["cf_call"] = lambda params=params: closed_form_step(params, s0)
            c["warm_cf_s"], cf = _timed_first_call(c["cf_call"])
            c["err_cf"] = _maxabs(cf[2], c["ref"])


def _time_rounds(combos: list[dict], repeats: int, min_time: float) -> None:
    """Timing: rounds interleaved, so drift hits every method alike; medians and ratios."""
    print(f"\ntiming: {repeats} rounds per method, each >= {min_time:g} s of calls ...",
          flush=True)
    for c in combos:
        c["n_ours"] = _autorange(c["ours_call"], min_time)
        c["n_base"] = _autorange(c["base_call"], min_time)
        if "cf_call" in c:
            c["n_cf"] = _autorange(c["cf_call"], min_time)
        c["t_ours"], c["t_base"], c["t_cf"] = [], [], []
    for _ in range(repeats):
        for c in combos:
            c["t_ours"].append(_batch(c["ours_call"], c["n_ours"]))
            c["t_base"].append(_batch(c["base_call"], c["n_base"]))
            if "cf_call" in c:
                c["t_cf"].append(_batch(c["cf_call"], c["n_cf"]))
    for c in combos:
        c["ours_us"] = statistics.median(c["t_ours"]) * 1e6
        c["base_us"] = statistics.median(c["t_base"]) * 1e6
        c["speedup"] = c["base_us"] / c["ours_us"]
        if c["t_cf"]:
            c["cf_us"] = statistics.median(c["t_cf"]) * 1e6
            c["ours_over_cf"] = c["ours_us"] / c["cf_us"]


def _print_table(combos: list[dict], repeats: int) -> None:
    hdr = (f"{'plant':9s} {'law':8s} {'ours us/step':>12s} {'baseline us/step':>16s} "
           f"{'speed-up':>9s} {'err ours':>9s} {'err base':>9s} {'ours-base':>9s}  accuracy")
    print("\n" + hdr)
    print("-" * len(hdr))
    for c in combos:
        print(f"{c['plant']:9s} {c['law']:8s} {c['ours_us']:12.1f} {c['base_us']:16.1f} "
              f"{c['speedup']:8.1f}x {c['err_ours']:9.1e} {c['err_base']:9.1e} "
              f"{c['ours_vs_base']:9.1e}  {'PASS' if c['pass'] else 'FAIL'}")
    print(f"(median of {repeats} rounds; err = max abs difference of the strike state "
          f"(theta, theta_dot, gamma, gamma_dot) from the reference; PASS = both <= {ACCURACY:g})")

    print("\nlinear plant vs its closed form ((11) tau, (12) u, (10) state, (6)+(5) impact):")
    for c in combos:
        if c["plant"] == "linear":
            print(f"  {c['law']:8s}: ours {c['ours_us']:7.1f} us, closed form {c['cf_us']:6.2f} us, "
                  f"ratio ours/closed form = {c['ours_over_cf']:.1f}x (closed form err {c['err_cf']:.1e})")

    print("\nwarm-up call (excluded from the timings), ms: ours / baseline")
    print("  " + "; ".join(f"{c['plant'][:3]}-{c['law']}: {c['warm_ours_s'] * 1e3:.2f} / "
                           f"{c['warm_base_s'] * 1e3:.1f}" for c in combos))


def _walks(base_params: WalkerParams, x01: float, walk_steps: int) -> list[dict]:
    walks = []
    if walk_steps:
        print(f"\n{walk_steps}-step hybrid.walk, exact law, from x0 = x01:")
        for plant in PLANTS:
            params = base_params.replace(plant=plant, torque_law="exact")
            hybrid.walk(params, laws.exact_torque, laws.impulse, 3, x0=x01)   # warm-up
            t0 = time.perf_counter()
            res = hybrid.walk(params, laws.exact_torque, laws.impulse, walk_steps, x0=x01)
            dt = time.perf_counter() - t0
            w = dict(plant=plant, steps=res.steps_walked, seconds=dt,
                     steps_per_s=res.steps_walked / dt if dt > 0 else math.nan,
                     fell=res.fell, fall_reason=res.fall_reason)
            walks.append(w)
            print(f"  {plant:9s}: {w['steps']} steps in {dt:.2f} s = {w['steps_per_s']:,.0f} steps/s "
                  f"({'fell: ' + str(res.fall_reason) if res.fell else 'no fall'})")
    return walks


def _targets(combos: list[dict]) -> dict[str, Any]:
    nl = next(c for c in combos if c["plant"] == "nonlinear" and c["law"] == "exact")
    met = nl["speedup"] >= SPEEDUP_TARGET and nl["pass"]
    print("\ntargets:")
    print(f"  nonlinear+exact speed-up over solve_ivp+brentq >= {SPEEDUP_TARGET:g}x: "
          f"{nl['speedup']:.1f}x -> {'MET' if met else 'NOT MET'}")
    ratios = ", ".join(f"{c['law']} {c['ours_over_cf']:.1f}x" for c in combos if c["plant"] == "linear")
    print(f"  linear plant, ours / closed form cost: {ratios}")
    n_pass = sum(c["pass"] for c in combos)
    print(f"  equal accuracy (strike state within {ACCURACY:g} of the reference, ours and baseline): "
          f"{n_pass}/{len(combos)} PASS")
    return dict(nonlinear_exact_speedup=nl["speedup"], speedup_target=SPEEDUP_TARGET,
                speedup_met=met,
                linear_ours_over_closed_form={c["law"]: c["ours_over_cf"]
                                              for c in combos if c["plant"] == "linear"},
                accuracy_pass=n_pass, combinations=len(combos))


def _write_json(path: str, meta: dict, compile_info: dict, ref_check: float, combos: list[dict],
                walks: list[dict], targets: dict) -> None:
    keys = ("plant", "law", "ours_us", "base_us", "speedup", "err_ours", "err_base",
            "ours_vs_base", "pass", "tol", "xtol", "brent_evals", "nfev", "u_ref", "u_ours",
            "u_base", "tau_ref", "tau_ours", "tau_base", "n_ours", "n_base", "warm_ours_s",
            "warm_base_s", "cf_us", "ours_over_cf", "err_cf")
    rows = []
    for c in combos:
        row = {k: c[k] for k in keys if k in c}
        row["xtol"] = None if not math.isfinite(row["xtol"]) else row["xtol"]
        row.update(t_ours_s=c["t_ours"], t_base_s=c["t_base"], t_cf_s=c["t_cf"] or None,
                   strike_ref=np.asarray(c["ref"]).tolist(),
                   strike_ours=c["strike_ours"].tolist(),
                   strike_base=np.asarray(c["strike_base"]).tolist())
        rows.append(row)
    out = dict(meta=meta, compile=compile_info, reference_self_check=ref_check, rows=rows,
               walks=walks, targets=targets)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    with open(path, "w") as fh:
        json.dump(out, fh, indent=2)
    print(f"wrote {path}")


def main(argv=None) -> int:
    args = _parse_args(argv)
    t_run0 = time.perf_counter()
    base_params = WalkerParams()
    beta = base_params.strike_angle
    x01 = closed_form.fixed_points(base_params)[0]
    s0 = hybrid.initial_state(base_params, x01)
    print(f"bench_core: one step from the period-1 fixed point x01 = {x01!r} "
          f"(beta={beta}, a={base_params.impulse_gain_a}, c={base_params.impulse_offset_c})")
    print(f"start state (theta, theta_dot, gamma, gamma_dot) = {s0.tolist()}")
    print(f"python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"numba {__import__('numba').__version__}, {os.cpu_count()} cpu(s); "
          f"integrator step h = {integrator.DEFAULT_STEP}")
    compile_info = _warm_up(s0, beta, not args.no_cold_compile)
    combos = _combinations(base_params)
    ref_check = _references(combos, s0, beta)
    _baseline_tolerances(combos, s0, beta)
    _warm_calls(combos, s0, beta)
    _time_rounds(combos, args.repeats, args.min_time)
    _print_table(combos, args.repeats)
    walks = _walks(base_params, x01, args.walk_steps)
    targets = _targets(combos)
    total = time.perf_counter() - t_run0
    print(f"\ntotal run time {total:.1f} s")
    if args.json:
        meta = dict(python=platform.python_version(), numpy=np.__version__,
                    scipy=scipy.__version__, numba=__import__("numba").__version__,
                    cpus=os.cpu_count(), machine=platform.machine(), repeats=args.repeats,
                    min_time_s=args.min_time, integrator_step=integrator.DEFAULT_STEP,
                    accuracy=ACCURACY, reference_tol=REF_TOL, bracket_half_width=BRACKET,
                    x01=x01, start=s0.tolist(), params=base_params.as_dict(),
                    total_run_s=total)
        _write_json(args.json, meta, compile_info, ref_check, combos, walks, targets)
    return 0 if targets["accuracy_pass"] == len(combos) else 1


if __name__ == "__main__":
    raise SystemExit(main())
