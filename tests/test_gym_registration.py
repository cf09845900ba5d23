"""``import twinrotor`` registers TwinRotor-v0 whichever is imported first, and never
imports Gymnasium itself (the simulation path stays free of it)."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytest.importorskip("gymnasium")


def run(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def test_twinrotor_first_then_gymnasium():
    out = run(
        "import sys, twinrotor\n"
        "print('gymnasium' in sys.modules)\n"
        "import gymnasium\n"
        "print('TwinRotor-v0' in gymnasium.registry)\n"
    )
    assert out.splitlines() == ["False", "True"]


def test_gymnasium_first_then_twinrotor():
    out = run("import gymnasium, twinrotor\nprint('TwinRotor-v0' in gymnasium.registry)")
    assert out == "True"


def test_simulation_path_imports_no_optional_library():
    out = run(
        "import sys, twinrotor\n"
        "twinrotor.simulate(duration=0.01)\n"
        "print(sorted(m for m in ('gymnasium', 'dask', 'matplotlib', 'pandas', 'control')"
        " if m in sys.modules))\n"
    )
    assert out == "[]"
