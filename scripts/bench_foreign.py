#!/usr/bin/env python3
"""Foreign readers against the walk: crashes, messages missing from the bag, the walk rate.

Issue 9: a reliable keep_all subscriber in another process (``ros2 topic echo``, a
visualisation bridge) that dies, stalls or is slow must never crash the simulator, block the
walk, or cost the recorder a message. Each run here is the real ``biped-walk run --json --bag``
(one process, or ``--processes``) with ``scripts/foreign_reader.py`` attached from another
process, by turns (``--attach``) ``before`` the run (subscribed before it starts) and
``during`` it (started once the bag holds 1/10 of a reader-less run's bag):

- ``kill``: the reader is SIGKILLed once the walk is about 1/3 through (the bag has reached a
  third of the size of a reader-less run's, and the reader has matched ``joint_states``);
- ``stall``: ``foreign_reader.py --stall`` (subscribes, never takes a message);
- ``slow``: ``foreign_reader.py --sleep 0.02`` (20 ms in every callback), interleaved with runs
  without a reader (``none``), so the walk rate with and without it is measured side by side.

Per run: crash (exit code != 0, a traceback on stderr, or no end within ``--run-timeout``),
steps walked against ``--steps``, and messages missing: per topic, the run report's
``published`` against its ``recorded`` and against the bag's own count
(``biped-walk info BAG --json``). A run that printed no report (a traceback) is compared with
the reader-less run of the same mode instead, i.e. with what a complete walk publishes (the
walk is deterministic), so its "missing" counts what the crash cost. A run is clean when it
did not crash, walked every step, and lost nothing (and, for ``kill``, the reader had matched
and the run was still going when it was killed). Walk rate = steps walked / (last
``step_summary`` - first ``joint_states``, log times in the bag). The slow reader's ratio is
the rate while it is attached: from the first step after it matched the walk's writers to the
end, against the mean rate of the reader-less runs just before and just after it over the
same steps (the machine's speed drifts by 20-30 % over minutes: a run is compared with its
neighbours), per run, then the median, per attach time and over both (a reader started
"before" still matches only once the walk's participants exist; a walk of 1000 steps now
takes 2-3 s, and some ended before it matched). Targets: 0 crashes, 0 missing, rate with the
slow reader >= 90% of the rate without.

    .venv/bin/python scripts/bench_foreign.py [--runs 10] [--steps 1000] [--real-time 0]
        [--variants kill,stall,slow] [--modes one,processes] [--attach before,during]
        [--rate-pairs 3] [--json OUT] [--keep DIR]

Exit code 0 when every run with a reader was clean and every rate ratio >= 90%.
Domain ids 100-103 (one per run, in turn; ``--domains``): no test of the suite uses them, so
the bench may run beside ``make test`` (tests/e2e/test_foreign_readers.py calls this harness with
its own ids 81, 85-87 and 6). A run that hears another stack on its domain is marked CROSSTALK (the
reader saw two writers of ``joint_states``, or the bag holds more than the run published), not
counted as clean. Every process here is started by this script and
ended by its pid (the run's node processes are in the run's own session: killed with it).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from biped_sim.bag import contract  # noqa: E402
from biped_sim.bag.reader import iter_messages  # noqa: E402

CLI = [sys.executable, "-m", "biped_sim.app.cli"]
READER = [sys.executable, str(ROOT / "scripts" / "foreign_reader.py")]
MODES = {"one": [], "processes": ["--processes"]}
READERS = {"none": None, "kill": [], "stall": ["--stall"], "slow": ["--sleep", "0.02"],
           # the slow reader attached and detached by turns (scripts/bench_attach.py)
           "toggle": ["--sleep", "0.02", "--toggle", "3,3"]}
DOMAINS = (100, 101, 102, 103)  # ids no test of the suite uses (the e2e test passes its own)
KEEP_BAGS = False           # --keep: the bags of failed runs stay beside their logs
ATTACH_AT = 0.1            # --attach during: the reader starts at this fraction of the bag
START_DEADLINE = 60.0       # s for the reader to subscribe / the walk to reach the kill point


def child_env(domain: int) -> dict:
    """The environment of every process started here: loopback DDS, the domain id, this tree
    first on the import path (so the bench measures the tree it sits in)."""
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONPATH=path, PYTHONUNBUFFERED="1", AMENT_PREFIX_PATH=sys.prefix)


class Reader:
    """``foreign_reader.py`` as a child process; its JSON-line events, read by a thread."""

    def __init__(self, args: list[str], domain: int, log: Path, env: Optional[dict] = None):
        self.events: list[dict] = []
        self._cond = threading.Condition()
        self._err = open(log, "w")
        self.proc = subprocess.Popen([*READER, *args], stdout=subprocess.PIPE, stderr=self._err,
                                     text=True, env=dict(child_env(domain), **(env or {})),
                                     start_new_session=True)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            ev["_t"] = time.monotonic()           # when this process read it
            with self._cond:
                self.events.append(ev)
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def last(self, event: str) -> Optional[dict]:
        with self._cond:
            return next((e for e in reversed(self.events) if e.get("event") == event), None)

    def wait_for(self, event: str, timeout: float) -> Optional[dict]:
        """The first ``event`` line (None if the reader exited or ``timeout`` passed)."""
        t_end = time.monotonic() + timeout
        with self._cond:
            while True:
                found = next((e for e in self.events if e.get("event") == event), None)
                left = t_end - time.monotonic()
                if found or left <= 0 or (self.proc.poll() is not None
                                          and not self._thread.is_alive()):
                    return found
                self._cond.wait(min(left, 0.1))

    def max_writers(self, topic: str = "joint_states") -> int:
        """The most writers of ``topic`` the reader was matched with at once."""
        with self._cond:
            return max((e["topics"].get(topic, 0) for e in self.events
                        if e.get("event") == "matched"), default=0)

    def matched(self, topic: str = "joint_states") -> bool:
        """Has the reader matched a writer of ``topic`` (at any time so far)?"""
        return self.matched_at(topic) is not None

    def matched_at(self, topic: str = "joint_states") -> Optional[float]:
        """When (time.monotonic) the reader first matched a writer of ``topic``, or None."""
        with self._cond:
            return next((e["_t"] for e in self.events if e.get("event") == "matched"
                         and e["topics"].get(topic, 0) > 0), None)

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)

    def finish(self, timeout: float = 10.0) -> Optional[dict]:
        """SIGTERM (if still running); its ``exit`` event (None after a SIGKILL)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._thread.join(timeout=5.0)
        self._err.close()
        return self.last("exit")


@dataclass
class Result:
    """One run and what it did."""

    variant: str
    mode: str
    steps: int
    attach: str = ""                                     # the reader came "before" / "during"
    returncode: Optional[int] = None
    hang: bool = False
    traceback: bool = False
    error: str = ""
    steps_walked: int = 0
    state: str = ""
    message: str = ""                                    # the report's message
    missing_bag: dict = field(default_factory=dict)      # topic -> expected - count in the bag
    missing_report: dict = field(default_factory=dict)   # topic -> published - recorded
    expected_from: str = ""                              # "report" or "baseline"
    walk_s: Optional[float] = None
    rate: Optional[float] = None                         # steps walked / walk_s
    wall_s: Optional[float] = None
    reader_matched: Optional[bool] = None
    matched_after_s: Optional[float] = None              # run start -> reader matched it
    killed_at_bytes: Optional[int] = None
    killed_mid_run: Optional[bool] = None                # the run was still going at the kill
    bag_bytes: int = 0                                   # the bag's final size
    domain: int = 0
    crosstalk: str = ""                                  # why we think another stack was there
    reader_received: Optional[int] = None                # joint_states the reader took
    published: dict = field(default_factory=dict)
    step_ns: list = field(default_factory=list)          # the step summaries' log times (ns)
    matched_wall_ns: Optional[int] = None                # the reader matched, wall clock (ns)
    toggles: list = field(default_factory=list)          # (on / off, wall ns): --toggle

    def rate_from(self, k0: int) -> Optional[float]:
        """Steps/s from step ``k0`` to the last one (log times of the step summaries)."""
        t = self.step_ns
        if k0 < 0 or len(t) - k0 < 2 or t[-1] <= t[k0]:
            return None
        return (len(t) - 1 - k0) / ((t[-1] - t[k0]) / 1e9)

    @property
    def attached_step(self) -> Optional[int]:
        """The first step that began after the reader matched (None: it never matched)."""
        if self.matched_wall_ns is None:
            return None
        return next((k for k, t in enumerate(self.step_ns) if t >= self.matched_wall_ns), None)

    @property
    def crashed(self) -> bool:
        return self.hang or self.traceback or self.returncode != 0

    @property
    def n_missing(self) -> int:
        """Messages lost (published, not in the bag / not recorded); extras are crosstalk."""
        return sum(max(n, 0) for n in [*self.missing_bag.values(), *self.missing_report.values()])

    @property
    def ok(self) -> bool:
        return (not self.crashed and self.n_missing == 0 and not self.crosstalk and self.steps_walked == self.steps
                and self.expected_from == "report" and self.killed_mid_run is not False
                and self.reader_matched is not False)


def _kill_session(pr: subprocess.Popen) -> None:
    """SIGKILL a run started in its own session: its group and its direct children (the node
    processes of a --processes run start sessions of their own)."""
    kids = subprocess.run(["pgrep", "-P", str(pr.pid)], capture_output=True, text=True).stdout
    try:
        os.killpg(pr.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    for pid in kids.split():
        try:
            os.kill(int(pid), signal.SIGKILL)
        except ProcessLookupError:
            pass
    pr.wait()


def _bag_size(bag: Path) -> int:
    return bag.stat().st_size if bag.exists() else 0


def _wait_bag(pr, bag: Path, min_bytes: int, also=lambda: True) -> None:
    """Until the bag holds ``min_bytes`` and ``also()``, the run ended, or the deadline."""
    t_end = time.monotonic() + START_DEADLINE
    while pr.poll() is None and time.monotonic() < t_end:
        if _bag_size(bag) >= min_bytes and also():
            return
        time.sleep(0.01)


def _start_reader(variant: str, domain: int, log: Path, env: Optional[dict] = None) -> Reader:
    """The foreign reader of ``variant`` (``env``: extra environment), once it subscribed."""
    reader = Reader(READERS[variant], domain, log, env)
    if reader.wait_for("subscribed", START_DEADLINE) is None:
        reader.finish()
        raise RuntimeError(f"the foreign reader did not subscribe within {START_DEADLINE} s: "
                           f"{log.read_text()[-2000:]}")
    return reader


def _kill_reader_mid_run(pr, reader: Reader, bag: Path, kill_bytes: int, res: Result) -> None:
    """SIGKILL the reader once the bag holds ``kill_bytes`` and the reader has matched
    ``joint_states`` (a condition with a deadline, never a fixed sleep)."""
    _wait_bag(pr, bag, kill_bytes, reader.matched)
    res.reader_matched = reader.matched()
    res.killed_at_bytes = _bag_size(bag)
    res.killed_mid_run = pr.poll() is None
    reader.kill()


def run_walk(variant: str, mode: str, steps: int, domain: int, work: Path, *,
             real_time: float = 0.0, kill_bytes: int = 0, attach: str = "before",
             attach_bytes: int = 1, timeout: float = 180.0, baseline: Optional[dict] = None,
             extra=(), run_env: Optional[dict] = None,
             reader_env: Optional[dict] = None) -> Result:
    """One ``biped-walk run`` with the foreign reader of ``variant``, attached ``before`` the
    run starts or ``during`` it (once the bag holds ``attach_bytes``); the result."""
    name = f"{variant}-{mode}-{domain}-{time.monotonic_ns()}"
    bag = work / f"{name}.mcap"
    res = Result(variant, mode, steps, attach=attach if READERS[variant] is not None else "",
                 domain=domain)
    reader = None
    if READERS[variant] is not None and attach == "before":
        reader = _start_reader(variant, domain, work / f"{name}.reader.err", reader_env)
    argv = [*CLI, "run", "--json", "--domain-id", str(domain), "--steps", str(steps),
            "--law", "exact", "--bag", str(bag), "--no-progress", *MODES[mode],
            *(["--real-time", str(real_time)] if real_time else []), *extra]
    out, err = open(work / f"{name}.out", "w+"), open(work / f"{name}.err", "w+")
    t_run = time.monotonic()
    pr = subprocess.Popen(argv, stdout=out, stderr=err, text=True,
                          env=dict(child_env(domain), **(run_env or {})), start_new_session=True)
    try:
        if READERS[variant] is not None and attach == "during":
            _wait_bag(pr, bag, attach_bytes)
            reader = _start_reader(variant, domain, work / f"{name}.reader.err", reader_env)
        if variant == "kill":
            _kill_reader_mid_run(pr, reader, bag, kill_bytes, res)
        try:
            res.returncode = pr.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            res.hang = True
            _kill_session(pr)
            res.returncode = pr.returncode
    finally:
        if pr.poll() is None:
            _kill_session(pr)
        if reader is not None:
            if res.reader_matched is None:
                res.reader_matched = reader.matched()
            t_match = reader.matched_at()
            if reader.max_writers() > 1:
                res.crosstalk = f"{reader.max_writers()} joint_states writers on domain {domain}"
            res.matched_after_s = None if t_match is None else max(t_match - t_run, 0.0)
            if t_match is not None:          # monotonic -> wall clock, the bag's log times
                res.matched_wall_ns = time.time_ns() - int((time.monotonic() - t_match) * 1e9)
            ev = reader.finish()
            res.toggles = [(e["event"], e["wall_ns"]) for e in reader.events
                           if e.get("event") in ("on", "off")]
            if ev is not None:
                res.reader_received = ev["received"].get("joint_states")
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
        out.close()
        err.close()
    evaluate(res, stdout, stderr, bag, baseline)
    return res


def _norm(topic: str) -> str:
    return topic.lstrip("/")


def _unrecorded() -> set[str]:
    """Topics of the contract the recorder does not store (e.g. its own acknowledgements)."""
    return {_norm(t.name) for t in contract.topics() if not getattr(t, "recorded", True)}


def bag_counts(bag: Path) -> Optional[dict]:
    """Per-topic message counts of ``bag`` as ``biped-walk info BAG --json`` prints them."""
    if not bag.exists():
        return None
    p = subprocess.run([*CLI, "info", str(bag), "--json"], capture_output=True, text=True,
                       env=child_env(DOMAINS[0]), timeout=120)     # no DDS: the domain is irrelevant
    if p.returncode != 0:
        return None
    return {_norm(t["topic"]): int(t["count"]) for t in json.loads(p.stdout)["topics"]}


def walk_span(bag: Path) -> tuple[Optional[float], list[int]]:
    """Wall seconds from the first ``joint_states`` to the last ``step_summary``, and the
    step summaries' log times (ns)."""
    first, steps = None, []
    try:
        for topic, _type, log, _pub, _data in iter_messages(str(bag),
                                                            ["/joint_states", "/step_summary"]):
            if topic == "/joint_states" and first is None:
                first = log
            if topic == "/step_summary":
                steps.append(log)
    except Exception:               # an unreadable bag: no span (the counts say why)
        return None, []
    last = steps[-1] if steps else None
    span = None if first is None or last is None or last <= first else (last - first) / 1e9
    return span, steps


def evaluate(res: Result, stdout: str, stderr: str, bag: Path, baseline: Optional[dict]) -> None:
    """Fill in ``res`` from the run's stdout (its JSON report), stderr and bag."""
    res.traceback = "Traceback (most recent call last)" in stderr
    lines = [ln for ln in stderr.splitlines() if "error" in ln.lower()]
    res.error = (lines[-1].strip() if lines else "")[:200]
    report = None
    try:
        report = json.loads(stdout)
    except ValueError:
        pass
    published = None
    if isinstance(report, dict):
        res.steps_walked = int(report.get("steps_walked") or 0)
        res.state = str(report.get("state"))
        res.message = str(report.get("message") or "")
        res.wall_s = report.get("wall_s")
        published = {_norm(k): int(v) for k, v in (report.get("published") or {}).items()
                     if _norm(k) not in _unrecorded()}
        recorded = {_norm(k): int(v) for k, v in (report.get("recorded") or {}).items()}
        res.missing_report = {t: n - recorded.get(t, 0) for t, n in published.items()
                              if n != recorded.get(t, 0)}
        res.expected_from = "report" if published else ""
    if not published and baseline:
        published, res.expected_from = dict(baseline), "baseline"
    res.published = published or {}
    counts = bag_counts(bag) or {}
    if not isinstance(report, dict):      # no report (a traceback): the steps the bag holds
        res.steps_walked = counts.get("step_summary", 0)
    res.missing_bag = {t: n - counts.get(t, 0) for t, n in (published or {}).items()
                       if n != counts.get(t, 0)}
    if not published and not counts:
        res.missing_bag = {"(no report, no bag)": 1}
    extra = {t: -n for t, n in {**res.missing_report, **res.missing_bag}.items() if n < 0}
    if extra and not res.crosstalk:
        res.crosstalk = (f"more in the bag than the run published ({extra}): another publisher "
                         f"on domain {res.domain}?")
    res.bag_bytes = _bag_size(bag)
    res.walk_s, res.step_ns = walk_span(bag)
    if res.walk_s:
        res.rate = res.steps_walked / res.walk_s
    if res.ok or res.variant == "none" or not KEEP_BAGS:
        bag.unlink(missing_ok=True)


# -- the bench ---------------------------------------------------------------------------------
def row(r: Result, i: int) -> str:
    missing = ",".join(f"{t}:{n}" for t, n in {**r.missing_report, **r.missing_bag}.items())
    rate = f"{r.rate:8.1f}" if r.rate else "       -"
    walk = f"{r.walk_s:6.2f}" if r.walk_s else "     -"
    crash = "HANG" if r.hang else ("yes" if r.crashed else "no")
    matched = {None: "-", True: "yes", False: "NO"}[r.reader_matched]
    if r.matched_after_s is not None:
        matched = f"{r.matched_after_s:.1f}s"
    note = "" if r.ok else (r.error or f"{r.state}: {r.message}")
    if r.crosstalk:
        note = f"CROSSTALK: {r.crosstalk}; " + note
    if r.killed_mid_run is False:
        note = "the run had ended before the kill; " + note
    return (f"{r.variant:5} {r.attach:6} {r.mode:9} {i:3} {str(r.returncode):>4} {crash:5} "
            f"{r.steps_walked:6}/{r.steps:<6} {r.n_missing:8} {walk} {rate} "
            f"{matched:7} {str(r.reader_received if r.reader_received is not None else '-'):>8} "
            f"{missing[:40]:40} {note}")


HEADER = (f"{'var':5} {'attach':6} {'mode':9} {'run':>3} {'exit':>4} {'crash':5} {'steps':>13} {'missing':>8} "
          f"{'walk s':>6} {'steps/s':>8} {'matched':7} {'rd js':>8} {'missing per topic':40} error")


def summary(results: list[Result]) -> list[str]:
    lines = ["", f"{'variant':7} {'attach':6} {'mode':9} {'runs':>4} {'crashes':>7} {'incomplete':>10} "
                 f"{'with loss':>9} {'missing':>8} {'crosstalk':>9} {'median steps/s':>14}"]
    keys = sorted({(r.variant, r.attach, r.mode) for r in results},
                  key=lambda k: (list(READERS).index(k[0]), k[1], list(MODES).index(k[2])))
    for v, att, m in keys:
        rs = [r for r in results if (r.variant, r.attach, r.mode) == (v, att, m)]
        rates = [r.rate for r in rs if r.rate]
        med = f"{statistics.median(rates):14.1f}" if rates else f"{'-':>14}"
        lines.append(f"{v:7} {att:6} {m:9} {len(rs):4} {sum(r.crashed for r in rs):7} "
                     f"{sum(r.steps_walked != r.steps for r in rs):10} "
                     f"{sum(r.n_missing > 0 for r in rs):9} {sum(r.n_missing for r in rs):8} "
                     f"{sum(bool(r.crosstalk) for r in rs):9} {med}")
    return lines


def attached_ratio(run: Result, none: list[Result]) -> Optional[float]:
    """The slow run's rate from the first step after its reader matched to its end, over the
    mean rate of ``none`` (its reader-less neighbours) over the same steps (None: never
    matched, crashed)."""
    k0 = run.attached_step
    if k0 is None or run.crashed or run.crosstalk:
        return None
    mine = run.rate_from(k0)
    theirs = [r for n in none if (r := n.rate_from(k0)) is not None]
    return mine / statistics.mean(theirs) if mine and theirs else None


def neighbours(results: list[Result], run: Result) -> list[Result]:
    """The reader-less runs of ``run``'s mode just before and just after it. The machine's
    speed drifts by 20-30 % over minutes (a shared host): a slow run is compared with the runs
    made beside it, not with the median of the whole bench."""
    i = next(j for j, r in enumerate(results) if r is run)

    def usable(r: Result) -> bool:
        return r.variant == "none" and r.mode == run.mode and bool(r.rate) and not r.crosstalk
    before = next((r for r in reversed(results[:i]) if usable(r)), None)
    after = next((r for r in results[i + 1:] if usable(r)), None)
    return [r for r in (before, after) if r is not None]


def run_ratios(results: list[Result], mode: str, attach: Optional[str] = None) -> tuple[list, int]:
    """The :func:`attached_ratio` of each slow run of ``mode`` (and ``attach``, None: both),
    and how many slow runs there were."""
    runs = [r for r in results if r.variant == "slow" and r.mode == mode
            and (attach is None or r.attach == attach)]
    return [x for r in runs if (x := attached_ratio(r, neighbours(results, r))) is not None], len(runs)


def rate_ratios(results: list[Result]) -> dict[str, tuple[Optional[float], int, int]]:
    """Per mode and attach time, and per mode over both: (the median of the runs'
    :func:`attached_ratio`, runs with a ratio, runs); a run whose reader never matched, or
    that crashed, has none, and then the ratio is n/a (not measured with a reader attached)."""
    out = {}
    for m in MODES:
        for att in ("before", "during", None):
            ratios, n = run_ratios(results, m, att)
            if n:
                out[f"{m}, attached {att or 'before or during'}"] = (
                    statistics.median(ratios) if ratios and len(ratios) == n else None, len(ratios), n)
    return out


class Bench:
    """The runs of one bench invocation, in order, on ``--domains`` in turn."""

    def __init__(self, args, work: Path):
        self.args, self.work = args, work
        self.results: list[Result] = []
        self.baseline: dict[str, Result] = {}
        self._n = 0

    def walk(self, variant: str, mode: str, **kw) -> Result:
        """One run; the reader attaches before / during it by turns (``--attach``)."""
        a = self.args
        domain = a.domains[self._n % len(a.domains)]
        self._n += 1
        base = self.baseline.get(mode)
        same = [r for r in self.results if r.variant == variant and r.mode == mode]
        if base is not None:
            kw.update(attach=a.attach[len(same) % len(a.attach)],
                      attach_bytes=max(int(base.bag_bytes * ATTACH_AT), 1))
        res = run_walk(variant, mode, a.steps, domain, self.work, real_time=a.real_time,
                       timeout=a.run_timeout, baseline=base.published if base else None,
                       run_env=a.run_env, **kw)
        self.results.append(res)
        print(row(res, len(same) + 1), flush=True)
        return res

    def run(self) -> None:
        a = self.args
        print(f"bench_foreign: {a.steps} steps per run, real-time {a.real_time or 'unpaced'}, "
              f"tree {ROOT}" + (f", run env {a.run_env}" if a.run_env else ""), flush=True)
        print(HEADER, flush=True)
        for mode in a.modes:
            base = self.walk("none", mode)
            for _ in range(2):           # another stack on the domain: once more, on the next
                if not base.crosstalk:
                    break
                base = self.walk("none", mode)
            if base.crashed or not base.published or base.crosstalk:
                raise SystemExit(f"the run without a foreign reader failed ({mode}): {base.error}")
            self.baseline[mode] = base
            if "slow" in a.variants:
                for _ in range(a.rate_pairs):
                    self.walk("slow", mode)
                    self.walk("none", mode)
            if "stall" in a.variants:
                for _ in range(a.variant_runs):
                    self.walk("stall", mode)
            if "kill" in a.variants:     # at a fraction of the reader-less run's bag size
                for _ in range(a.runs):
                    self.walk("kill", mode, kill_bytes=max(int(base.bag_bytes * a.kill_at), 1))


def parse_domains(p: argparse.ArgumentParser, text: str) -> list[int]:
    """``--domains`` (comma-separated ids, each checked as the CLI's ``--domain-id``) as a
    list, or ``p.error`` (exit 2) naming it."""
    from biped_sim.app.cli.common import domain_id_type
    try:
        domains = [domain_id_type(d) for d in text.split(",") if d]
    except argparse.ArgumentTypeError as exc:
        p.error(f"--domains {text!r}: {exc}")
    if not domains:
        p.error(f"--domains {text!r}: give domain ids, comma-separated")
    return domains


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=10, help="SIGKILL runs per mode (default 10)")
    p.add_argument("--steps", type=int, default=1000, help="steps per run (default 1000)")
    p.add_argument("--real-time", type=float, default=0.0,
                   help="biped-walk run --real-time (default 0: unpaced)")
    p.add_argument("--variants", default="kill,stall,slow",
                   help="comma-separated: kill, stall, slow (default all)")
    p.add_argument("--modes", default="one,processes", help="one, processes (default both)")
    p.add_argument("--rate-pairs", type=int, default=3,
                   help="slow-reader / no-reader run pairs per mode for the rate (default 3)")
    p.add_argument("--variant-runs", type=int, default=2, help="stall runs per mode (default 2)")
    p.add_argument("--attach", default="before,during",
                   help="when the reader attaches, by turns: before (subscribed before the run "
                        "starts), during (at 1/10 of the bag) (default before,during)")
    p.add_argument("--kill-at", type=float, default=1 / 3,
                   help="SIGKILL the reader at this fraction of the final bag size (default 1/3)")
    p.add_argument("--run-timeout", type=float, default=180.0,
                   help="wall seconds a run may take before it counts as a hang (default 180)")
    p.add_argument("--domains", default=",".join(map(str, DOMAINS)),
                   help="ROS domain ids to use in turn (default %(default)s)")
    p.add_argument("--run-env", action="append", default=[], metavar="NAME=VALUE",
                   help="an environment variable for biped-walk run only, not the reader "
                        "(e.g. a Fast DDS profile to try); repeatable")
    p.add_argument("--json", metavar="OUT", help="write every result to this JSON file")
    p.add_argument("--keep", metavar="DIR",
                   help="keep every run's stdout/stderr (and the bags of failed runs) in DIR")
    args = p.parse_args(argv)
    args.variants = [v for v in args.variants.split(",") if v]
    args.modes = [m for m in args.modes.split(",") if m]
    args.attach = [t for t in args.attach.split(",") if t]
    args.domains = parse_domains(p, args.domains)
    if any("=" not in kv for kv in args.run_env):
        p.error("--run-env takes NAME=VALUE")
    args.run_env = dict(kv.split("=", 1) for kv in args.run_env)
    bad = [v for v in args.variants if v not in ("kill", "stall", "slow")] + \
          [m for m in args.modes if m not in MODES] + \
          [t for t in args.attach if t not in ("before", "during")]
    if not args.attach:
        bad.append("(no --attach)")
    if bad:
        p.error(f"unknown variant or mode: {bad}")
    return args


def main(argv=None) -> int:
    global KEEP_BAGS
    args = parse_args(argv)
    KEEP_BAGS = bool(args.keep)
    with tempfile.TemporaryDirectory(prefix="bench_foreign_") as tmp:
        work = Path(args.keep) if args.keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        bench = Bench(args, work)
        try:
            bench.run()
        finally:
            results = bench.results
            for line in summary(results):
                print(line)
            ratios = rate_ratios(results)
            for mode, (ratio, n, runs) in ratios.items():
                each = run_ratios(results, *mode.split(", attached "))[0] \
                    if "before or during" not in mode else []
                text = (f"{100 * ratio:.1f}%" if ratio is not None else
                        f"n/a ({runs - n} of {runs} runs unmatched or crashed)") + \
                    (f" (runs: {', '.join(f'{100 * x:.1f}' for x in each)})" if each else "")
                print(f"walk rate with a slow foreign reader attached / without, over the same "
                      f"steps ({mode}): {text} (target >= 90%)")
            kills = [r for r in results if r.variant == "kill"]
            if kills:
                print(f"SIGKILLed reader: {sum(r.crashed for r in kills)} crashes, "
                      f"{sum(r.n_missing for r in kills)} messages missing, "
                      f"{sum(not r.ok for r in kills)} of {len(kills)} runs not clean"
                      f" ({sum(bool(r.crosstalk) for r in kills)} with crosstalk)")
            if args.json:
                Path(args.json).write_text(json.dumps(
                    [dict(asdict(r), crashed=r.crashed, ok=r.ok) for r in results], indent=1))
    bad = [r for r in results if r.variant != "none" and not r.ok]
    ratio_bad = [m for m, (q, _n, _runs) in rate_ratios(results).items() if q is None or q < 0.9]
    return 1 if bad or ratio_bad else 0


if __name__ == "__main__":
    sys.exit(main())
