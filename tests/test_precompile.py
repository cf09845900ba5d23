"""The cold-start helper (``simulation.precompile``): what it compiles is what the run loop
then loads, and it never outlives the command that started it."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

import twinrotor
from twinrotor.config import SimulationConfig
from twinrotor.simulation import precompile
from twinrotor.simulation.run import resolve_config

# each test compiles kernels into an empty cache in fresh processes: `.ci/run` runs them
pytestmark = pytest.mark.slow

# the kernels the helper compiles, as numba names their cache files
CALLEES = ("estimate_rates", "rk4_step_from", "terms_of", "accumulate", "finish_metrics")
LANE_PHASES = ("_advance", "_control")


def _env(cache) -> dict[str, str]:
    return {**os.environ, "NUMBA_CACHE_DIR": str(cache), "NUMBA_DEBUG_CACHE": "1"}


NOISY = {"sensors": {"noise_psi": 1e-4}}
# (config, the run: of one call as twinrotor simulate / compare, or a batch as twinrotor
# montecarlo; whether it is a batch, what it must load, the loop it compiles itself)
RUNS = {
    "cascade": ({"controller": {"kind": "cascade"}},
                "twinrotor.simulate({'controller': {'kind': 'cascade'}}, duration=0.01)",
                False, (*CALLEES, "cascade_law_sharing"), "span_loop"),
    "cascade-robust noisy batch": (
        {"controller": {"kind": "cascade-robust"}, **NOISY},
        f"twinrotor.simulate_batch({{'controller': {{'kind': 'cascade-robust'}}, **{NOISY}}}, "
        "n_runs=2, duration=0.01)",
        True, (*CALLEES, "cascade_robust_law"), "span_loop"),
    "cascade-robust batch in lanes": (
        {"controller": {"kind": "cascade-robust"}},
        "twinrotor.simulate_batch({'controller': {'kind': 'cascade-robust'}}, n_runs=40, "
        "duration=0.01)",
        True, LANE_PHASES, "_run_group"),
}


@pytest.mark.parametrize("case", sorted(RUNS))
def test_a_run_after_the_helper_loads_its_kernels_instead_of_compiling_them(tmp_path, case):
    config, run, batch, loaded_names, loop = RUNS[case]
    cfg = resolve_config(config, duration=0.01)
    spec = json.dumps(precompile.helper_spec(cfg, batch=40 if batch else 0))
    subprocess.run([sys.executable, "-m", "twinrotor.simulation.precompile"], input=spec,
                   text=True, check=True, capture_output=True, env=_env(tmp_path))
    out = subprocess.run([sys.executable, "-c", "import twinrotor; " + run],
                         text=True, check=True, capture_output=True,
                         env=_env(tmp_path)).stdout
    for name in loaded_names:
        loaded = re.search(rf"data loaded from .*\.{name}-\d+\.", out)
        saved = re.search(rf"data saved to .*\.{name}-\d+\.", out)
        assert loaded and not saved, f"{name}: the run compiled it again"
    assert re.search(rf"data saved to .*\.{loop}-\d+\.", out)  # the loop itself: compiled


def test_no_helper_on_a_warm_cache():
    twinrotor.simulate(duration=0.01)  # the loop is now in this cache
    assert not precompile.cache_is_cold()
    assert precompile.start_helper(SimulationConfig(duration=0.01)) is None


def test_another_installs_kernels_do_not_make_this_one_warm(tmp_path):
    """A checkout and a pip install of the same sources share the cache folder, each
    with a subfolder of its own: the other's compiled loop must not stop the helper."""
    code = ("import pathlib, numba; from twinrotor.simulation import precompile; "
            "other = pathlib.Path(numba.config.CACHE_DIR) / 'simulation_0123abcd'; "
            "other.mkdir(); (other / 'kernel.span_loop-77.py311.nbi').write_bytes(b''); "
            "print(precompile.cache_is_cold())")
    out = subprocess.run([sys.executable, "-c", code], text=True, check=True,
                         capture_output=True, env=_env(tmp_path)).stdout
    assert out.strip() == "True"


def test_the_helper_has_the_law_of_every_design():
    from twinrotor.control.designs import LqrController, PidController

    cascade = SimulationConfig().controller
    spec = precompile.helper_spec(SimulationConfig(),
                                  [PidController(), cascade, LqrController()])
    assert [law["kind"] for law in spec["laws"]] == [0, 1, 2]  # cascade, PID, LQR, once each
    assert len(spec["laws"][2]["gains"]) == LqrController().gains_vector().size


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="the helper needs a second core")
def test_the_helper_is_stopped_when_the_command_ends(monkeypatch):
    monkeypatch.setattr(precompile, "cache_is_cold", lambda lanes=False: True)  # as if empty
    started = []
    real = precompile.start_helper

    def spy(cfg, controllers=(), batch=0):
        started.append(real(cfg, controllers, batch))
        return started[-1]

    monkeypatch.setattr(precompile, "start_helper", spy)
    with precompile.compile_in_parallel(SimulationConfig(duration=0.01)):
        assert started[0] is not None and started[0].poll() is None  # working
    assert started[0].returncode is not None  # stopped with the block
