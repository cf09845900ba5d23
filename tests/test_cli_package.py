"""The CLI package: one module per subcommand, no import cycles, --version, python -m."""

from __future__ import annotations

import ast
import importlib.metadata
import subprocess
import sys
from pathlib import Path

import twinrotor
from twinrotor import cli

PACKAGE = Path(cli.__file__).parent


def _imports(path: Path) -> list[str]:
    """Every module named by an import statement anywhere in ``path`` (any depth)."""
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
            names += [f"{node.module}.{a.name}" for a in node.names]
    return names


def test_no_subcommand_module_imports_the_package_or_a_sibling_command():
    commands = {p.stem for p in PACKAGE.glob("*.py")} - {"__init__", "__main__", "_common"}
    assert {"simulate", "compare", "montecarlo"} <= commands
    for path in PACKAGE.glob("*.py"):
        if path.stem in ("__init__", "__main__"):
            continue
        for name in _imports(path):
            assert name not in ("twinrotor.cli", "twinrotor.cli.main"), (path.name, name)
            if name.startswith("twinrotor.cli."):
                assert name.split(".")[2] == "_common", (path.name, name)


def test_each_command_registers_through_add_parser():
    assert [f.__module__ for f in cli.COMMANDS] == [
        "twinrotor.cli.simulate", "twinrotor.cli.compare", "twinrotor.cli.montecarlo",
        "twinrotor.identify.cli", "twinrotor.identify.cli", "twinrotor.rig.cli",
        "twinrotor.rig.cli", "twinrotor.app.cli"]
    parser = cli.build_parser()
    assert {"simulate", "compare", "montecarlo", "experiment", "identify", "twin", "run",
            "app"} <= set(parser._subparsers._group_actions[0]
                                                        .choices)


def test_version_matches_the_installed_metadata():
    expected = importlib.metadata.version("twinrotor")
    assert twinrotor.__version__ == expected
    for argv in (["-m", "twinrotor", "--version"], ["-m", "twinrotor.cli", "--version"]):
        proc = subprocess.run([sys.executable, *argv], capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.strip() == f"twinrotor {expected}"


def test_python_dash_m_twinrotor_is_the_cli():
    proc = subprocess.run([sys.executable, "-m", "twinrotor", "--help"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0
    assert "simulate,compare,montecarlo,experiment,identify,twin,run,app" in proc.stdout
