"""The layered layout of issue 8, checked: imports point one way and the pure layers stay pure.

Layers, left to right: ``model(0) < theory(1) < bag(2) < ros(3) < app(4)``; a module may import
from its own layer or from layers to its left only. ``biped_controller.laws`` counts as
theory-level, ``biped_controller.controller_node`` as ros-level, and only ``biped_sim.app``
imports ``biped_controller``. The import graph is read from the source (every ``import`` and
``from ... import``, function-local ones too), so it sees imports that a test run never executes.
Each checker is also run on a small synthetic package with known faults (``test_checker_*``),
so that a checker that finds nothing is known to be able to find something.
"""
from __future__ import annotations

import ast
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Optional

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("biped_sim", "biped_controller")
LAYERS = ("model", "theory", "bag", "ros", "app")
LEVEL_OF = {**{f"biped_sim.{name}": level for level, name in enumerate(LAYERS)},
            "biped_controller.laws": LAYERS.index("theory"),
            "biped_controller.controller_node": LAYERS.index("ros"),
            # ``python -m biped_sim.cli`` of earlier releases: an entry point, app level
            "biped_sim.cli": LAYERS.index("app")}
UNLAYERED = ("biped_sim", "biped_controller")       # the (empty) top-level package modules
PURE = ("biped_sim.model", "biped_sim.theory", "biped_sim.bag", "biped_controller.laws")
FORBIDDEN_IN_PURE = ("rclpy", "matplotlib")
MAX_FUNCTION_LINES = 80


# -- the source tree -------------------------------------------------------------------------
def module_files(root: Path, packages=PACKAGES) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` file of ``packages`` under ``root``."""
    out = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _parse(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _base_package(module: str, path: Path, level: int) -> str:
    """The package a relative import of ``level`` dots in ``module`` starts from."""
    parts = module.split(".")
    if path.name != "__init__.py":
        parts = parts[:-1]
    return ".".join(parts[:len(parts) - (level - 1)])


def imported_names(module: str, path: Path, known) -> list[tuple[str, int]]:
    """Every name imported anywhere in ``module``, resolved to a module where it is one.

    ``import a.b.c`` gives ``a.b.c``; ``from a.b import c`` gives ``a.b.c`` when that is a
    module of ``known`` (our own), else ``a.b``; relative imports are made absolute. External
    names are kept as written (``numpy``, ``matplotlib.pyplot``). Returns (name, line) pairs.
    """
    out = []
    for node in ast.walk(_parse(path)):
        if isinstance(node, ast.Import):
            out += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = _base_package(module, path, node.level)
                base = f"{pkg}.{base}" if base else pkg
            for alias in node.names:
                full = f"{base}.{alias.name}"
                out.append((full if full in known else base, node.lineno))
    return out


def import_graph(root: Path) -> tuple[dict[str, set[str]], dict[str, list[tuple[str, int]]]]:
    """(internal edges module -> modules, all imported names with lines per module)."""
    files = module_files(root)
    graph: dict[str, set[str]] = {m: set() for m in files}
    names = {}
    for module, path in files.items():
        names[module] = imported_names(module, path, files)
        for name, _line in names[module]:
            target = _known_prefix(name, files)
            if target is not None and target != module:
                graph[module].add(target)
    return graph, names


def _known_prefix(name: str, known) -> Optional[str]:
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in known:
            return candidate
    return None


def level(module: str) -> Optional[int]:
    """The layer of ``module`` (0 model .. 4 app), or None for the top-level packages."""
    best = _known_prefix(module, LEVEL_OF)
    return None if best is None else LEVEL_OF[best]


# -- the checkers (each returns a list of offences, empty when the tree is clean) -----------
def unlayered_modules(graph) -> list[str]:
    return [f"{m}: in no layer ({', '.join(LAYERS)})" for m in sorted(graph)
            if level(m) is None and m not in UNLAYERED]


def upward_edges(graph) -> list[str]:
    """Edges to a layer to the right, and imports of biped_controller from outside app."""
    bad = []
    for src in sorted(graph):
        for dst in sorted(graph[src]):
            ls, ld = level(src), level(dst)
            if ls is not None and ld is not None and ld > ls:
                bad.append(f"{src} ({LAYERS[ls]}) -> {dst} ({LAYERS[ld]})")
            elif (dst.startswith("biped_controller") and not src.startswith("biped_controller")
                  and not src.startswith("biped_sim.app")):
                bad.append(f"{src} -> {dst} (only biped_sim.app imports biped_controller)")
    return bad


def forbidden_imports(names) -> list[str]:
    """rclpy or matplotlib named by an import anywhere in a pure module (even in a function)."""
    bad = []
    for module in sorted(names):
        if _known_prefix(module, PURE) is None:
            continue
        for name, line in names[module]:
            if name.split(".")[0] in FORBIDDEN_IN_PURE:
                bad.append(f"{module}:{line} imports {name}")
    return bad


def cycles(graph) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def cycle_text(graph, component: list[str]) -> str:
    inside = set(component)
    edges = [f"{a} -> {b}" for a in component for b in sorted(graph[a]) if b in inside]
    return "cycle: " + "; ".join(edges)


def long_functions(root: Path, limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """Functions and methods (nested ones too) longer than ``limit`` lines, def to last line."""
    bad = []
    for path in sorted(module_files(root).values()):
        for node in ast.walk(_parse(path)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    bad.append(f"{path.relative_to(root)}:{node.lineno} {node.name}() {n} lines")
    return bad


def _is_module(name: str, known) -> bool:
    if name in known:
        return True
    if name.split(".")[0] in PACKAGES:
        return False
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def one_letter_aliases(paths, known) -> list[str]:
    """``import x as C`` and ``from a import mod as P`` (``mod`` a module) in ``paths``."""
    bad = []
    for path in sorted(paths):
        for node in ast.walk(_parse(path)):
            if isinstance(node, ast.Import):
                bad += [f"{path}:{node.lineno} import {a.name} as {a.asname}"
                        for a in node.names if a.asname and len(a.asname) == 1]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                bad += [f"{path}:{node.lineno} from {node.module} import {a.name} as {a.asname}"
                        for a in node.names if a.asname and len(a.asname) == 1
                        and _is_module(f"{node.module}.{a.name}", known)]
    return bad


# -- the real tree ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tree():
    graph, names = import_graph(ROOT)
    return graph, names


def test_every_module_is_in_a_layer(tree):
    graph, _ = tree
    assert len(graph) > 30, sorted(graph)          # the walk found the package
    bad = unlayered_modules(graph)
    assert not bad, "\n".join(bad)


def test_no_import_points_up_the_layers(tree):
    graph, _ = tree
    bad = upward_edges(graph)
    assert not bad, "imports up the layers model < theory < bag < ros < app:\n" + "\n".join(bad)


def test_pure_layers_name_neither_rclpy_nor_matplotlib(tree):
    _, names = tree
    bad = forbidden_imports(names)
    assert not bad, "\n".join(bad)


def test_the_import_graph_has_no_cycle(tree):
    graph, _ = tree
    found = cycles(graph)
    assert not found, "\n".join(cycle_text(graph, c) for c in found)


def test_no_library_function_is_longer_than_80_lines():
    bad = long_functions(ROOT)
    assert not bad, f"{len(bad)} functions over {MAX_FUNCTION_LINES} lines:\n" + "\n".join(bad)


def test_no_one_letter_module_aliases():
    files = module_files(ROOT)
    paths = list(files.values()) + sorted((ROOT / "tests").rglob("*.py"))
    bad = one_letter_aliases(paths, files)
    assert not bad, "\n".join(bad)


_PROBE = """
import importlib, json, os, sys
before = dict(os.environ)
for name in sys.argv[1:]:
    importlib.import_module(name)
after = dict(os.environ)
print(json.dumps(dict(
    loaded=sorted(m for m in sys.modules if m.split(".")[0] in {forbidden!r}),
    environ=sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k)))))
"""


def probe_imports(modules, path: Optional[Path] = None) -> dict[str, list[str]]:
    """Import ``modules`` in a fresh interpreter (``path`` first on its sys.path); the
    rclpy/matplotlib modules it then holds and the os.environ keys the imports changed. The
    variables the stack sets itself are removed from its environment first, so that a
    ``setdefault`` on import shows."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("ROS_", "AMENT_", "RMW_", "MPL", "FASTRTPS", "FASTDDS"))}
    if path is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(path), env.get("PYTHONPATH", "")])
    probe = _PROBE.format(forbidden=set(FORBIDDEN_IN_PURE))
    r = subprocess.run([sys.executable, "-c", probe, *modules], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("package", PURE)
def test_pure_package_imports_in_a_fresh_interpreter(package):
    """Every module of ``package``: no rclpy, no matplotlib, os.environ as it was."""
    modules = sorted(m for m in module_files(ROOT) if m == package or m.startswith(package + "."))
    assert modules, package
    seen = probe_imports(modules)
    assert not seen["loaded"], f"importing {package} loaded {seen['loaded']}"
    assert not seen["environ"], f"importing {package} changed os.environ {seen['environ']}"


# -- the checkers find what they should --------------------------------------------------------
SYNTHETIC = {
    "biped_sim/__init__.py": "",
    "biped_sim/model/__init__.py": "",
    "biped_sim/model/low.py": "from biped_sim.app import top\n\n\ndef ok():\n    return top\n",
    "biped_sim/theory/__init__.py": "",
    "biped_sim/theory/pure.py": "def f():\n    import matplotlib.pyplot as plt\n    return plt\n",
    "biped_sim/bag/__init__.py": "",
    "biped_sim/bag/uses_laws.py": "from biped_controller import laws\n",
    "biped_sim/ros/__init__.py": "",
    "biped_sim/ros/node.py": "from ..model import low\n",
    "biped_sim/app/__init__.py": "",
    "biped_sim/app/top.py": ("import biped_sim.model.low\n"
                             "from biped_controller import controller_node\n"),
    "biped_sim/stray.py": "",
    "biped_controller/__init__.py": "",
    "biped_controller/laws.py": "from biped_sim.ros import node\nimport numpy as N\n",
    "biped_controller/controller_node.py": ("from . import laws\n"
                                            "from biped_sim.bag import uses_laws as U\n"),
}


@pytest.fixture
def synthetic(tmp_path):
    for rel, text in SYNTHETIC.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    return tmp_path


def test_checker_resolves_imports(synthetic):
    graph, _ = import_graph(synthetic)
    assert graph["biped_controller.controller_node"] == {"biped_controller.laws",
                                                         "biped_sim.bag.uses_laws"}
    assert graph["biped_sim.ros.node"] == {"biped_sim.model.low"}          # relative, two dots
    assert graph["biped_sim.app.top"] == {"biped_sim.model.low", "biped_controller.controller_node"}


def test_checker_flags_upward_edges_and_unlayered_modules(synthetic):
    graph, names = import_graph(synthetic)
    assert upward_edges(graph) == [
        "biped_controller.laws (theory) -> biped_sim.ros.node (ros)",
        "biped_sim.bag.uses_laws -> biped_controller.laws (only biped_sim.app imports "
        "biped_controller)",
        "biped_sim.model.low (model) -> biped_sim.app.top (app)",
    ]
    assert unlayered_modules(graph) == [
        "biped_sim.stray: in no layer (model, theory, bag, ros, app)"]
    assert forbidden_imports(names) == ["biped_sim.theory.pure:2 imports matplotlib.pyplot"]


def test_checker_flags_a_cycle(synthetic):
    graph, _ = import_graph(synthetic)
    found = cycles(graph)
    assert len(found) == 1 and {"biped_sim.app.top", "biped_sim.model.low"} <= set(found[0]), found
    text = cycle_text(graph, found[0])
    assert "biped_sim.app.top -> biped_sim.model.low" in text, text
    assert "biped_sim.model.low -> biped_sim.app.top" in text, text
    assert cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}, "d": set()}) == [["a", "b"]]
    assert cycle_text({"a": {"b"}, "b": {"a", "c"}}, ["a", "b"]) == "cycle: a -> b; b -> a"
    assert cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_checker_flags_a_long_function(synthetic):
    body = "".join(f"    x{i} = {i}\n" for i in range(79))
    (synthetic / "biped_sim/model/long.py").write_text(
        f"def fits():\n{body}\n\ndef too_long():\n{body}    return 0\n")
    bad = long_functions(synthetic)
    assert bad == [f"biped_sim{os.sep}model{os.sep}long.py:83 too_long() 81 lines"], bad


def test_checker_flags_one_letter_module_aliases(synthetic):
    files = module_files(synthetic)
    bad = one_letter_aliases(files.values(), files)
    assert [b.split(" ", 1)[1] for b in bad] == [
        "from biped_sim.bag import uses_laws as U", "import numpy as N"], bad
    ok = synthetic / "ok.py"
    ok.write_text("from math import pi as P\nimport numpy as np\n")   # P is a constant
    assert one_letter_aliases([ok], files) == []


def test_checker_sees_rclpy_and_environ_changes_on_import(tmp_path):
    """A module that sets the stack's environment and imports rclpy and matplotlib when it
    is imported: the probe must report all three (the fresh-interpreter test is worth nothing
    if it cannot)."""
    (tmp_path / "impure_probe_target.py").write_text(
        "import os\nos.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')\n"
        "import rclpy\nimport matplotlib\n")
    seen = probe_imports(["impure_probe_target"], tmp_path)
    assert "rclpy" in seen["loaded"] and "matplotlib" in seen["loaded"], seen
    assert seen["environ"] == ["ROS_AUTOMATIC_DISCOVERY_RANGE"], seen
