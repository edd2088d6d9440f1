"""The e2e tier: background runs for the tests that declare them (see e2e_runs.py).

The runs start when the session's test loop starts. The session runs the pure tier
(tests/unit) first, meanwhile; then the tests that wait for the runs; then, once every run has
ended, the rest (the node tests and the other end-to-end tests, whose deadlines are not
shared with a loaded machine).
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest

from e2e_runs import start_all, stop_all

UNIT = Path(__file__).resolve().parents[1] / "unit"
_STATE: dict = {"runs": {}, "timeline": ""}


def _uses(item) -> tuple:
    uses = getattr(getattr(item, "module", None), "USES", {})
    return tuple(uses.get(getattr(item, "originalname", None), ()))


def pytest_collection_modifyitems(session, config, items):
    """Order: tests/unit, the tests that wait for background runs, the rest (each in the
    collected order)."""
    unit = [i for i in items if Path(i.path).parent == UNIT]
    waiting = [i for i in items if _uses(i)]
    chosen = {id(i) for i in unit + waiting}
    items[:] = unit + waiting + [i for i in items if id(i) not in chosen]


@pytest.hookimpl(wrapper=True)
def pytest_runtestloop(session):
    """Start the runs the selected tests declare; afterwards kill whatever is left."""
    scratch = None
    if not session.config.option.collectonly:
        wanted: dict = {}
        for item in session.items:
            if _uses(item):
                wanted.setdefault(item.module, set()).update(_uses(item))
        if wanted:
            scratch = Path(tempfile.mkdtemp(prefix="biped_e2e_"))
            chosen = [s for module, names in wanted.items() for s in module.scenarios(scratch)
                      if s.name in names]
            _STATE["runs"] = start_all(chosen, scratch)
    try:
        return (yield)
    finally:
        _finish()
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)


def pytest_runtest_teardown(item, nextitem):
    """After the last test that waits for a run: every run has ended (or is killed now)."""
    if _uses(item) and (nextitem is None or not _uses(nextitem)):
        _finish()


def _finish() -> None:
    if _STATE["runs"] and not _STATE["timeline"]:
        _STATE["timeline"] = stop_all(_STATE["runs"])


def pytest_terminal_summary(terminalreporter, config):
    if _STATE["timeline"] and config.option.verbose > 0:
        terminalreporter.write_sep("-", "e2e background runs (wall time from the first start)")
        terminalreporter.write_line(_STATE["timeline"])


@pytest.fixture(scope="session")
def runs():
    """name -> :class:`e2e_runs.Scenario`, started at the beginning of the session."""
    return _STATE["runs"]
