"""The child processes of ``biped-walk run --processes`` (:mod:`biped_sim.app.run`): one that
started is never left behind when a later start fails, and an early end stops the children
with SIGTERM first (a node then leaves the DDS graph cleanly), SIGKILL only after a grace.
Fake children (``sleep``), no ROS graph."""
from __future__ import annotations

import signal
import subprocess
import sys

import pytest

from biped_sim.app import run


def test_a_failed_second_start_leaves_the_first_child_to_the_caller(monkeypatch):
    started, real_popen = [], subprocess.Popen

    def popen(argv, **kw):
        if started:
            raise OSError("no more processes")
        started.append(real_popen(["sleep", "30"]))
        return started[0]

    monkeypatch.setattr(run.subprocess, "Popen", popen)
    children: list = []
    with pytest.raises(OSError):
        run._start_children("params.yaml", {}, None, children)
    assert children == started and children[0].poll() is None
    run._stop_children(children)
    assert children[0].returncode == -signal.SIGTERM


def test_a_child_that_ignores_sigterm_is_killed_after_the_grace():
    code = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print(1, flush=True); time.sleep(30)"
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
    assert child.stdout.readline().strip() == b"1"          # its handler is in place
    run._stop_children([child], grace=0.5)
    assert child.returncode == -signal.SIGKILL
