"""``simulation.lanes``: the batch in SIMD lanes gives bit for bit the runs of the scalar
batch loop (which ``test_batch.py`` checks against ``simulate``, run by run), in every
regime a run can end in; and it is used only where it applies."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import twinrotor as tr
from twinrotor.config import SimulationConfig, SimulationOptions
from twinrotor.model import layout as P
from twinrotor.sampling import sample_parameter_vectors
from twinrotor.simulation import lanes as LN
from twinrotor.simulation.batch import simulate_batch
from twinrotor.simulation.layout import STATUS_DIVERGED

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
N_RUNS = LN.LANES + 5  # a full group and a partial one


def _varied(n: int = N_RUNS):
    """Plants, starts and options that between them hit every way a run ends."""
    rng = np.random.default_rng(2026)
    params = sample_parameter_vectors(rng, n, spread=0.15)
    x0 = np.zeros((n, 6))
    x0[:, 0] = rng.uniform(-0.4, 0.6, n)
    x0[:, 1] = rng.uniform(-0.5, 0.5, n)
    x0[:, 4:6] = rng.uniform(-80.0, 150.0, (n, 2))
    x0[3, 4] = 5e8  # a main rotor far too fast for RK4 at dt: the state blows up
    x0[5, 0] = math.pi / 2  # E(q) singular: the law fails at the first sample
    x0[7, 0] = params[7, P.psi_min]  # starts on the lower stop ...
    x0[7, 4:6] = 0.0
    params[7, P.u_max] = 0.4  # ... and too little voltage to leave it against a torque
    x0[8, 1] = params[8, P.phi_max]  # yaw on its stop, moving into it
    x0[8, 3] = 0.5
    options = []
    for i in range(n):
        options.append(SimulationOptions(
            resolution_psi=(2 * math.pi / 4096) * (i % 3 == 0),
            bias_omega_m=0.5 * (i % 4 == 1),
            torque_psi=0.002 * (i % 5 == 2),
            torque_phi=-0.001 * (i % 5 == 3),
            lock=("none", "none", "psi", "phi", "both")[i % 5] if i % 7 == 4 else "none",
            record="measured" if i % 6 == 5 else "true",
            settle_time=0.5,
        ))
    options[7] = dataclasses.replace(options[7], torque_psi=-0.5)
    return params, x0, options


def _both(config, **kwargs):
    lanes = simulate_batch(config, lanes=True, threads=2, **kwargs)
    scalar = simulate_batch(config, lanes=False, threads=2, **kwargs)
    return lanes, scalar


def _assert_same(lanes, scalar):
    assert np.array_equal(lanes.status, scalar.status)
    assert np.array_equal(lanes.final_states, scalar.final_states, equal_nan=True)
    assert np.array_equal(lanes.metrics, scalar.metrics, equal_nan=True)
    if scalar.record is not None:
        assert np.array_equal(lanes.record, scalar.record, equal_nan=True)


@pytest.fixture(scope="module")
def varied_runs():
    params, x0, options = _varied()
    config = SimulationConfig(duration=1.5)
    return _both(config, params=params, initial_states=x0, options=options, record_every=7)


def test_every_way_a_run_ends_is_there(varied_runs):
    """The inputs do reach each regime: otherwise the comparison below proves little."""
    _, scalar = varied_runs
    assert scalar.status[3, 0] == STATUS_DIVERGED
    assert scalar.status[5].tolist() == [1, 0]  # singular E at sample 0
    assert scalar.ok.sum() == N_RUNS - 2
    rec = scalar.record[7]
    assert np.sum(rec[:, 1] == rec[0, 1]) > 10  # psi stays on its stop for a while
    assert len({row.tobytes() for row in scalar.final_states}) == N_RUNS
    # the rows after a failure are NaN, in both loops
    assert np.isnan(scalar.record[5, 1:]).all()
    step = scalar.status[3, 1]
    assert np.isnan(scalar.record[3, step // 7 + 1:]).all()


def test_lanes_equal_the_scalar_loop_bit_for_bit(varied_runs):
    _assert_same(*varied_runs)


def test_one_thread_runs_both_loops_outside_the_threading_layer_bit_for_bit(varied_runs):
    # threads=1: the serial kernels a Monte Carlo study runs side by side, one per thread
    params, x0, options = _varied()
    config = SimulationConfig(duration=1.5)
    kwargs = {"params": params, "initial_states": x0, "options": options, "record_every": 7}
    lanes, scalar = varied_runs
    _assert_same(simulate_batch(config, lanes=True, threads=1, **kwargs), lanes)
    _assert_same(simulate_batch(config, lanes=False, threads=1, **kwargs), scalar)


def test_per_run_references_substeps_and_chunks():
    rng = np.random.default_rng(5)
    n = 40
    refs = [tr.MultisineReference(psi_offset=0.2, psi_sines=((0.2, 0.5, float(ph)),),
                                  phi_sines=((0.4, 0.3),))
            for ph in rng.uniform(0, math.pi, n)]
    config = dataclasses.replace(SimulationConfig(duration=1.0), substeps=2,
                                 reference=refs[0])
    params = sample_parameter_vectors(rng, n, spread=0.1)
    seen = []
    lanes = simulate_batch(config, params=params, references=refs, lanes=True, chunk_size=33,
                           progress=seen.append, record_every=50)
    scalar = simulate_batch(config, params=params, references=refs, lanes=False,
                            record_every=50)
    assert seen == [33, 40]
    _assert_same(lanes, scalar)
    assert len({row.tobytes() for row in scalar.final_states}) == n


@pytest.mark.slow  # compiles the lane kernels of four more controllers
@pytest.mark.parametrize("kind", ["pid", "lqr", "cascade-plus", "cascade-robust"])
def test_other_controllers_in_lanes(kind):
    config = dataclasses.replace(tr.load_config(CONFIGS / f"{kind}.toml"), duration=0.6)
    params = sample_parameter_vectors(np.random.default_rng(9), 19, spread=0.1)
    _assert_same(*_both(config, params=params, record_every=25))


def _spy_on_the_loops(monkeypatch) -> list[str]:
    """The names of the batch loops ``simulate_batch`` calls, in order."""
    from twinrotor.simulation import batch as batch_module

    calls: list[str] = []
    for name in ("run_lanes", "run_batch_kernel"):
        real = getattr(batch_module, name)

        def spy(*args, _real=real, _name=name):
            calls.append(_name)
            return _real(*args)

        monkeypatch.setattr(batch_module, name, spy)
    return calls


def test_default_chooses_lanes_only_where_they_apply(monkeypatch):
    # more runs than a lane group, so that the default could take the lanes for any of them
    n = LN.LANES + 1
    noisy = [SimulationOptions(noise_psi=1e-3, seed=i) for i in range(n)]
    delayed = [SimulationOptions(delay_steps=2)] * n
    estimated = [SimulationOptions(estimator="derivative")] * n
    plain = [SimulationOptions(torque_psi=0.002 * (i % 3)) for i in range(n)]
    assert LN.lanes_apply(np.array([o.to_vector() for o in plain]))
    config = SimulationConfig(duration=0.2)
    calls = _spy_on_the_loops(monkeypatch)
    # where they apply, the default takes the lanes, and they give the scalar loop's runs
    default = simulate_batch(config, options=plain)
    scalar = simulate_batch(config, options=plain, lanes=False)
    assert calls == ["run_lanes", "run_batch_kernel"]
    _assert_same(default, scalar)
    assert len({row.tobytes() for row in default.final_states}) == 3
    for options in (noisy, delayed, estimated):
        assert not LN.lanes_apply(np.array([o.to_vector() for o in options]))
        with pytest.raises(ValueError, match="lanes=True"):
            simulate_batch(config, options=options, lanes=True)
        calls.clear()
        simulate_batch(config, options=options)  # the default takes the scalar loop
        assert calls == ["run_batch_kernel"]


def test_the_default_takes_lanes_for_chunks_that_fill_a_group(monkeypatch):
    calls = _spy_on_the_loops(monkeypatch)
    config = SimulationConfig(duration=0.05)
    simulate_batch(config, n_runs=LN.LANES)
    simulate_batch(config, n_runs=LN.LANES - 1)
    simulate_batch(config, n_runs=3 * LN.LANES, chunk_size=LN.LANES - 1)
    simulate_batch(config, n_runs=3, lanes=True)  # asked for: lanes, whatever the size
    assert calls == ["run_lanes", "run_batch_kernel", *["run_batch_kernel"] * 4, "run_lanes"]


def test_monte_carlo_chunks_are_whole_lane_groups_run_side_by_side():
    from twinrotor.montecarlo.engine import default_chunk, side_by_side

    for runs, threads in ((1000, 2), (200, 2), (5000, 4), (64, 1)):
        chunk = default_chunk(runs, threads, local=True)
        assert chunk % LN.LANES == 0 or chunk == runs, (runs, threads, chunk)
        # each thread a chunk of its own, as long as there are two per thread
        assert side_by_side(math.ceil(runs / chunk), threads) == (threads > 1), (runs, threads)
    assert default_chunk(20, 2, local=True) == 2  # too few runs for a group: as before


def test_a_group_whose_runs_all_fail_stops_and_reports_each():
    x0 = np.zeros((LN.LANES, 6))
    x0[:, 0] = math.pi / 2  # E(q) singular for every run: each law fails at sample 0
    lanes, scalar = _both(SimulationConfig(duration=2.0), initial_states=x0)
    _assert_same(lanes, scalar)
    assert (lanes.status == [1, 0]).all()


def test_the_compile_mute_gives_stderr_back(capfd):
    """LLVM's remarks are muted while the lane kernels compile; stderr works after."""
    import os

    with LN._quiet_llvm():
        os.write(2, b"muted\n")
    os.write(2, b"heard\n")
    err = capfd.readouterr().err
    assert "heard" in err and "muted" not in err
