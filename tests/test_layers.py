"""The package's layers: a module imports only its own layer, the layers below it and the ground floor.

Order (README, "Package layers"; each folder's ``__init__`` says the same)::

    ground (errors, live) < motor < control < measurement < fitting < discovery < hardware < lessons
    < instructor < cli

Every ``import`` is read from the source with :mod:`ast`, including imports inside
functions (a lazy import is still a dependency) and ``importlib.import_module("...")``
with a constant name. Besides the layer order, no two modules may import each other,
directly or around a longer loop (a cycle). The checker is run on a planted copy of
the package too, so these tests are seen to fail on a bad import.
"""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "labkit"

LAYERS = ["ground", "motor", "control", "measurement", "fitting", "discovery", "hardware", "lessons", "instructor",
          "cli"]
#: the three layers that were ``identification/``: what a run recorded, fitting a model to it, finding what
#: the model lacks
IDENTIFICATION = ("labkit.measurement", "labkit.fitting", "labkit.discovery")
GROUND = {"labkit.errors", "labkit.live", "labkit.progress", "labkit.safefiles"}
#: ``labkit/__init__`` keeps the short names notebooks use, all from the motor layer.
ROOT_PACKAGE_LAYER = "motor"

#: No cycle is tolerated (the grading registry removed the last one, grading <-> grading_lessons).
KNOWN_CYCLES: set[frozenset[str]] = set()


def module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the package: dotted name -> file."""
    return {module_name(p, root): p for p in sorted(root.rglob("*.py"))}


def layer_of(name: str) -> int:
    if name == "labkit":
        return LAYERS.index(ROOT_PACKAGE_LAYER)
    if name in GROUND:
        return 0
    folder = name.split(".")[1]
    if folder not in LAYERS:
        raise AssertionError(f"{name} is in no layer: put it in one of the layer folders {LAYERS[1:]!r} "
                             f"or add it to the ground floor {sorted(GROUND)!r}.")
    return LAYERS.index(folder)


def _resolve(target: str, known: dict[str, Path]) -> str | None:
    """The labkit module a dotted import name lands in (the longest known prefix)."""
    parts = target.split(".")
    while parts:
        cand = ".".join(parts)
        if cand in known:
            return cand
        parts.pop()
    return None


def imports_of(name: str, path: Path, known: dict[str, Path]) -> list[tuple[str, int]]:
    """``(labkit module imported, line)`` for every import anywhere in the module's source."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_pkg = path.name == "__init__.py"
    out = []
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base if is_pkg else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # ``from pkg import sub`` imports the module pkg.sub when there is one
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in known else mod for a in node.names]
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "import_module" and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            targets = [node.args[0].value]
        for t in targets:
            if t == "labkit" or t.startswith("labkit."):
                r = _resolve(t, known)
                if r is not None and r != name:
                    out.append((r, node.lineno))
    return out


def import_graph(root: Path = ROOT) -> dict[str, list[tuple[str, int]]]:
    known = modules(root)
    return {n: imports_of(n, p, known) for n, p in known.items()}


def layer_violations(root: Path = ROOT) -> list[str]:
    bad = []
    for name, deps in import_graph(root).items():
        own = layer_of(name)
        for dep, line in deps:
            if layer_of(dep) > own:
                bad.append(f"{name} (layer {LAYERS[own]}) line {line} imports {dep} "
                           f"(layer {LAYERS[layer_of(dep)]}, above it)")
    return bad


def cycles(root: Path = ROOT) -> list[frozenset[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    graph = {n: sorted({d for d, _ in deps}) for n, deps in import_graph(root).items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[frozenset[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(frozenset(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return found


# --------------------------------------------------------------------------- the package itself
def test_every_module_is_in_a_layer():
    names = modules()
    assert len(names) > 40                      # the walk found the package
    for n in names:
        layer_of(n)


def test_no_module_imports_a_layer_above_its_own():
    assert layer_violations() == []


def test_no_import_cycle_between_modules():
    new = [sorted(c) for c in cycles() if c not in KNOWN_CYCLES]
    assert new == []


def test_identification_does_not_import_hardware_or_control():
    """Identification reads measurements; it needs neither a board nor a controller."""
    graph = import_graph()
    seen = 0
    for name, deps in graph.items():
        if name.startswith(IDENTIFICATION):
            seen += 1
            assert [d for d, _ in deps if d.startswith(("labkit.hardware", "labkit.control"))] == [], name
    assert seen >= 20                                  # all three layers were walked


def test_data_is_defined_in_the_measurement_layer():
    from labkit.fitting.output_error import fit_model  # noqa: F401  (the fit imports it from there)
    from labkit.measurement.data import Data, TorqueData

    assert Data.__module__ == TorqueData.__module__ == "labkit.measurement.data"


# --------------------------------------------------------------------------- the checker can fail
@pytest.fixture
def planted(tmp_path):
    copy = tmp_path / "labkit"
    shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns("__pycache__"))
    return copy


def test_a_planted_upward_import_inside_a_function_is_caught(planted):
    assert layer_violations(planted) == []
    params = planted / "motor" / "params.py"
    params.write_text(params.read_text() + "\n\ndef _planted():\n    from labkit.cli import app  # noqa\n")
    bad = layer_violations(planted)
    assert len(bad) == 1
    assert bad[0].startswith("labkit.motor.params (layer motor)") and "labkit.cli.app (layer cli" in bad[0]


def test_a_planted_relative_and_dynamic_import_are_caught(planted):
    ctl = planted / "control" / "tuning.py"
    ctl.write_text(ctl.read_text() + "\nfrom ..fitting import output_error  # noqa\n")
    sim = planted / "motor" / "sim.py"
    sim.write_text(sim.read_text() + "\nimport importlib\nimportlib.import_module('labkit.lessons.checks')\n")
    bad = layer_violations(planted)
    assert sorted(b.split(" ")[0] for b in bad) == ["labkit.control.tuning", "labkit.motor.sim"]
    assert any("imports labkit.fitting.output_error" in b for b in bad)
    assert any("imports labkit.lessons.checks" in b for b in bad)


def test_a_planted_cycle_is_caught(planted):
    before = set(cycles(planted))
    a, b = planted / "motor" / "inertia.py", planted / "motor" / "params.py"
    a.write_text(a.read_text() + "\n\ndef _planted():\n    import labkit.motor.params  # noqa\n")
    b.write_text(b.read_text() + "\n\ndef _planted():\n    import labkit.motor.inertia  # noqa\n")
    new = set(cycles(planted)) - before
    assert new == {frozenset({"labkit.motor.inertia", "labkit.motor.params"})}
