"""A node loads the integrator kernels its walk uses before it announces itself ready, and
only those: the first kernel costs a start 0.4-0.7 s (numba's target context). In the
default walk (linear plant, fixed guard, exact law: closed forms) the controller needs none
and the simulator only its swing sampler. Each case runs in a child process, so the kernels
other tests loaded do not count. The probe calls the nodes' own warm-up functions."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

_PROBE = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {root!r})
    from biped_sim.ros.environment import setup_environment
    setup_environment()
    from biped_sim.model import integrator
    from biped_sim.model.params import WalkerParams
    p = WalkerParams(plant={plant!r}, torque_law={law!r}, guard={guard!r}, noise_push={push!r})
    if {node!r} == "simulator":
        from biped_sim.ros.simulator_node import SimulatorNode
        SimulatorNode._warm_up(p)
    else:
        from biped_controller import laws
        laws.warm_up(p)
    loaded = {{name: len(f.signatures) for name, f in vars(integrator).items()
              if hasattr(f, "signatures") and f.signatures}}
    print(json.dumps(loaded))
""")


def _loaded(node: str, plant: str, law: str, guard: str = "fixed", push: float = 0.0) -> dict:
    code = _PROBE.format(root=ROOT, node=node, plant=plant, law=law, guard=guard, push=push)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])     # kernel name -> signatures


def test_the_default_walk_loads_only_the_simulators_sampler():
    assert set(_loaded("simulator", "linear", "exact")) == {"_sample"}
    assert set(_loaded("controller", "linear", "exact")) == set()


@pytest.mark.parametrize("node, plant, law, guard, push", [
    ("simulator", "nonlinear", "exact", "fixed", 0.0),
    ("simulator", "linear", "exact", "foot-contact", 0.0),
    ("simulator", "linear", "exact", "fixed", 0.05),
    ("controller", "nonlinear", "exact", "fixed", 0.0),
])
def test_a_walk_that_integrates_loads_its_kernels(node, plant, law, guard, push):
    assert _loaded(node, plant, law, guard, push), "no kernel loaded at start"
