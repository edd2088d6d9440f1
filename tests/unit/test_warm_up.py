"""A node loads the compiled code its walk uses before it announces itself ready, and only
that: the first kernel costs a start 0.4-0.7 s (numba's target context), importing numba
0.25-0.35 s more. The default walk (linear plant, fixed guard, exact law, no noise) is
closed forms: neither node imports numba. Each case runs in a child process, so the kernels
other tests loaded do not count. The probe imports the node's module and calls its warm-up
function (the one the node calls at start and on a live update)."""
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
    from biped_sim.model import hybrid
    from biped_sim.model.params import WalkerParams
    p = WalkerParams(plant={plant!r}, torque_law={law!r}, guard={guard!r}, noise_push={push!r},
                     noise_sensor_theta={sensor!r})
    if {node!r} == "simulator":
        import biped_sim.ros.simulator_node
        hybrid.warm_up(p)
    else:
        import biped_controller.controller_node
        from biped_controller import laws
        laws.warm_up(p)
    loaded = {{name: len(f.signatures) for m in ("dop853", "draws")
              for name, f in vars(sys.modules.get("biped_sim.model." + m, json)).items()
              if hasattr(f, "signatures") and f.signatures}}
    loaded["numba imported"] = "numba" in sys.modules
    print(json.dumps(loaded))
""")


def _loaded(node: str, plant: str, law: str, guard: str = "fixed", push: float = 0.0,
            sensor: float = 0.0) -> dict:
    code = _PROBE.format(root=ROOT, node=node, plant=plant, law=law, guard=guard, push=push,
                         sensor=sensor)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])     # kernel name -> signatures


@pytest.mark.parametrize("node", ["simulator", "controller"])
def test_the_default_walk_never_imports_numba(node):
    assert _loaded(node, "linear", "exact") == {"numba imported": False}


def test_a_noisy_walk_loads_the_generator():
    assert {"xi", "xi_pair"} <= set(_loaded("controller", "linear", "exact", sensor=0.01))
    assert {"xi", "xi_pair", "_push_jump", "_integrate_to_guard"} <= set(
        _loaded("simulator", "linear", "exact", push=0.05))


@pytest.mark.parametrize("node, plant, law, guard, push", [
    ("simulator", "nonlinear", "exact", "fixed", 0.0),
    ("simulator", "linear", "exact", "foot-contact", 0.0),
    ("simulator", "linear", "exact", "fixed", 0.05),
    ("controller", "nonlinear", "exact", "fixed", 0.0),
])
def test_a_walk_that_integrates_loads_its_kernels(node, plant, law, guard, push):
    loaded = _loaded(node, plant, law, guard, push)
    assert loaded.pop("numba imported") and loaded, "no kernel loaded at start"
