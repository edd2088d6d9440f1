"""Foreign readers cannot hurt the walk (issue 9): ``biped-walk run`` with a stranger attached.

A reliable keep_all subscriber in another process (``scripts/foreign_reader.py``, what
``ros2 topic echo`` or a visualisation bridge is to the stack) subscribes to every topic of
the contract before the run starts; then it is SIGKILLed mid-run (one process and
``--processes``), or it stalls (never takes a message), or it is slow (20 ms a callback), or it
is slow and comes and goes (subscribes for 3 s, unsubscribes for 3 s, by turns). In
every case the run walks every step, exits 0 without a traceback, and the bag holds every
message the run published (the run report's ``published`` against its ``recorded`` and
against ``biped-walk info BAG --json``). The five runs go concurrently, each on its own
domain id (81, 85-87, 6), paced (``--real-time 50``) so the walk lasts long enough for the reader to
match it on a loaded machine; the kill waits for a condition (the reader matched
``joint_states`` and the bag holds about a third of its final size), never a fixed sleep. A
run that hears another stack on its domain fails as CROSSTALK, naming the domain.

The harness is ``scripts/bench_foreign.py`` (the acceptance bench runs the same
``run_walk`` 20+ times, unpaced, and measures the walk rate).
"""
from __future__ import annotations

import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

import bench_foreign  # noqa: E402

STEPS = 400
PACE = 50.0                  # sim s per wall s: ~10 s of walking, 2500 joint_states a second
KILL_BYTES = 1_000_000       # about a third of the bag (~7.6 kB a step)
#: the reader talks UDP on loopback, not shared memory: see the comment in the profile (a
#: SIGKILLed shared-memory reader can hang Fast DDS 2.14's writer, an open defect of issue 9)
#: (SYSTEM_DEFAULT: rmw then adds no transport of its own; the profile keeps it on 127.0.0.1)
READER_ENV = {"FASTRTPS_DEFAULT_PROFILES_FILE": str(Path(__file__).with_name("udp_loopback_reader.xml")),
              "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}
#: name -> (variant, mode, domain id)
#: (81, 85-87: the ids of the 80-89 range that no other test uses, and 6, so nothing else of
#: the suite publishes on them)
CASES = {"killed-one-process": ("kill", "one", 81),
         "killed-processes": ("kill", "processes", 85),
         "stalled": ("stall", "one", 86),
         "slow": ("slow", "processes", 87),
         "toggling": ("toggle", "one", 6)}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """Every case, run concurrently (they spend their time paced or waiting on DDS)."""
    work = tmp_path_factory.mktemp("foreign")

    def one(case):
        variant, mode, domain = CASES[case]
        return bench_foreign.run_walk(variant, mode, STEPS, domain, work, real_time=PACE,
                                      kill_bytes=KILL_BYTES, attach="before", timeout=120.0,
                                      reader_env=READER_ENV)

    with ThreadPoolExecutor(max_workers=len(CASES)) as pool:
        futures = {case: pool.submit(one, case) for case in CASES}
        return {case: f.result() for case, f in futures.items()}


def _describe(r) -> str:
    return (f"exit {r.returncode}, state {r.state!r} ({r.message}), steps {r.steps_walked}/"
            f"{r.steps}, error {r.error!r}, missing in the report {r.missing_report}, "
            f"missing in the bag {r.missing_bag}")


@pytest.mark.parametrize("case", list(CASES))
def test_foreign_reader_does_not_hurt_the_walk(results, case):
    r = results[case]
    assert not r.crosstalk, f"{case}: another stack on domain {r.domain}: {r.crosstalk}"
    assert r.reader_matched, f"{case}: the foreign reader never matched joint_states " \
                             f"(the case tested nothing): {_describe(r)}"
    if r.variant == "kill":
        assert r.killed_mid_run, f"{case}: the walk had ended before the reader was killed " \
                                 f"(bag at {r.killed_at_bytes} bytes): {_describe(r)}"
    assert not r.hang, f"{case}: the run did not end within 120 s: {_describe(r)}"
    assert not r.traceback, f"{case}: a traceback on stderr: {_describe(r)}"
    assert r.returncode == 0, f"{case}: {_describe(r)}"
    assert r.state == "done" and r.steps_walked == STEPS, f"{case}: {_describe(r)}"
    assert r.expected_from == "report" and r.published, f"{case}: no published counts: " \
                                                        f"{_describe(r)}"
    assert r.published.get("joint_states", 0) > STEPS, r.published
    assert r.missing_report == {}, f"{case}: published != recorded: {_describe(r)}"
    assert r.missing_bag == {}, f"{case}: published != in the bag: {_describe(r)}"


def test_the_slow_reader_took_messages(results):
    """The slow case is a real reader: it took messages (and fewer than were published, at
    20 ms each over a walk of a few seconds), so the walk ran with a slow reader attached."""
    r = results["slow"]
    assert r.reader_received is not None and r.reader_received > 0, _describe(r)
    assert r.reader_received < r.published.get("joint_states", 0), (r.reader_received,
                                                                    r.published)


def test_the_toggling_reader_detached_in_the_middle_of_the_walk(results):
    """The toggling case tested what it says: the reader matched the walk, and it destroyed
    its subscriptions between the walk's first and last step summary (its toggles are
    3 s apart; the paced walk lasts about 10 s)."""
    r = results["toggling"]
    assert r.step_ns, _describe(r)
    inside = [kind for kind, t in r.toggles if r.step_ns[0] < t < r.step_ns[-1]]
    # detached, then attached again, both while the walk went on (3 s apart: ~10 s of walk)
    assert ["off", "on"] in [inside[i:i + 2] for i in range(len(inside))], \
        (r.toggles, r.step_ns[0], r.step_ns[-1])
    assert r.reader_received is not None and r.reader_received > 0, _describe(r)
