"""Data flows one way: the import graph of the package, read from the sources with ``ast``.

model <- control <- simulation <- studies and front ends. These tests read every
module's imports (function-level ones included, since a cycle hidden inside a function is
still a cycle) and check the layering rules and the absence of import cycles.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "twinrotor"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p) for p in PACKAGE.rglob("*.py")}


def _imports(path: Path) -> set[str]:
    """The package's modules that ``path`` imports (``from pkg import submodule`` counts
    as the submodule; the root package's re-exports are not a dependency)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                found.add(sub if sub in MODULES else node.module)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return {name for name in found if name.startswith("twinrotor.")}


GRAPH = {_module_name(p): _imports(p) for p in PACKAGE.rglob("*.py")}


def _closure(module: str) -> set[str]:
    seen, todo = set(), [module]
    while todo:
        for dep in GRAPH.get(todo.pop(), ()):
            # "from twinrotor.x import y" may name a module y or an attribute of x
            dep = dep if dep in GRAPH else dep.rsplit(".", 1)[0]
            if dep not in seen:
                seen.add(dep)
                todo.append(dep)
    return seen


@pytest.mark.parametrize("module", sorted(m for m in GRAPH if m.startswith("twinrotor.model")))
def test_the_model_depends_on_nothing_above_it(module):
    above = {m for m in _closure(module) if not m.startswith(("twinrotor.model",
                                                                "twinrotor.parameters",
                                                                "twinrotor._"))}
    assert not above, f"{module} imports {sorted(above)}"


@pytest.mark.parametrize("module", ["twinrotor.trim", "twinrotor.control.pid",
                                    "twinrotor.control.lqr"])
def test_trim_and_the_baselines_do_not_depend_on_the_cascade(module):
    assert "twinrotor.control.cascade" not in _closure(module)


def test_there_are_no_import_cycles():
    cycles = sorted(m for m in GRAPH if m in _closure(m))
    assert not cycles, f"import cycles through {cycles}"


def test_every_controller_state_fits_the_shared_state_vector():
    import importlib

    from twinrotor.control.dispatch import STATE_SIZE

    laws = [m for m in GRAPH if m.startswith("twinrotor.control.") and "STATE_SLOTS" in
            (PACKAGE.parent / (m.replace(".", "/") + ".py")).read_text()]
    assert {"twinrotor.control.pid", "twinrotor.control.lqr"} <= set(laws)
    for name in laws:
        slots = importlib.import_module(name).STATE_SLOTS
        assert 0 < slots <= STATE_SIZE, f"{name} needs {slots} cstate slots of {STATE_SIZE}"
