"""``simulate_batch``: bit-for-bit equal to the same runs made one by one with ``simulate``,
bounded memory (metrics only, decimated records), and input errors that name the argument."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import twinrotor as tr
from twinrotor.config import SimulationConfig, SimulationOptions
from twinrotor.control.designs import CascadeController
from twinrotor.parameters import Parameters
from twinrotor.sampling import sample_parameter_vectors
from twinrotor.simulation import layout as L
from twinrotor.simulation.batch import simulate_batch

DURATION = 3.0  # s: 3000 steps per run, enough for the start-up transient and the noise
N_RUNS = 6


def _per_run_inputs(n: int = N_RUNS):
    """Different parameter vectors, initial states, gains and noise seeds for every run."""
    rng = np.random.default_rng(12345)
    params = sample_parameter_vectors(rng, n, spread=0.1)
    x0 = np.zeros((n, 6))
    x0[:, 0] = rng.uniform(-0.3, 0.5, n)
    x0[:, 1] = rng.uniform(-0.5, 0.5, n)
    x0[:, 2:4] = rng.uniform(-0.2, 0.2, (n, 2))
    x0[:, 4:6] = rng.uniform(-50.0, 150.0, (n, 2))
    x0[0] = 0.0  # the paper's start: at rest
    nominal = CascadeController().gains_vector()
    gains = nominal * rng.uniform(0.7, 1.3, (n, nominal.size))
    options = [
        SimulationOptions(noise_psi=1e-3 * (i % 3), noise_omega=0.5 * (i % 2), seed=i)
        for i in range(n)
    ]
    return params, x0, gains, options


def _one_config(base: SimulationConfig, params, x0, gains, options) -> SimulationConfig:
    controller = CascadeController(kp_e=tuple(gains[0:2]), kd_m=tuple(gains[2:4]),
                                   kp_m=tuple(gains[4:6]))
    return dataclasses.replace(base, params=Parameters.from_vector(params), controller=controller,
                               initial_state=tuple(float(v) for v in x0), options=options)


@pytest.fixture(scope="module")
def inputs():
    return _per_run_inputs()


@pytest.fixture(scope="module")
def base() -> SimulationConfig:
    return SimulationConfig(duration=DURATION)


@pytest.fixture(scope="module")
def one_by_one(inputs, base):
    params, x0, gains, options = inputs
    return [tr.simulate(_one_config(base, params[i], x0[i], gains[i], options[i]))
            for i in range(N_RUNS)]


@pytest.fixture(scope="module")
def batch(inputs, base):
    params, x0, gains, options = inputs
    return simulate_batch(base, params=params, initial_states=x0, gains=gains, options=options,
                          record_every=1, threads=2)


def test_inputs_really_differ(inputs, one_by_one):
    params, x0, gains, options = inputs
    for arr in (params, x0, gains):
        assert len({row.tobytes() for row in arr}) == N_RUNS
    assert len({o.to_vector().tobytes() for o in options}) == N_RUNS
    finals = {r.final_state.tobytes() for r in one_by_one}
    assert len(finals) == N_RUNS


def test_batch_equals_runs_one_by_one_bit_for_bit(batch, one_by_one):
    assert batch.n_runs == N_RUNS
    assert batch.ok.all(), batch.status
    assert batch.record.shape == (N_RUNS, round(DURATION / 1e-3) + 1, L.N_SIGNALS)
    for i, single in enumerate(one_by_one):
        assert np.array_equal(batch.record[i], single.record), f"record of run {i}"
        assert np.array_equal(batch.final_states[i], single.final_state), f"final state {i}"
        expected = np.array([single.metrics[name] for name in L.METRICS])
        assert np.array_equal(batch.metrics[i], expected, equal_nan=True), f"metrics of run {i}"


def test_noise_is_per_run_and_reproducible(inputs, base, batch):
    """Same seeds, other thread count and chunking: the same numbers (the noise stream
    belongs to the run, not to the thread that happens to execute it)."""
    params, x0, gains, options = inputs
    seen = []
    again = simulate_batch(base, params=params, initial_states=x0, gains=gains,
                           options=options, record_every=1, threads=1, chunk_size=4,
                           progress=seen.append)
    assert seen == [4, N_RUNS]
    assert np.array_equal(again.record, batch.record)
    assert np.array_equal(again.metrics, batch.metrics, equal_nan=True)
    # the noisy runs do see noise: run 1 (noise on psi) differs from its noiseless twin
    quiet = [dataclasses.replace(o, noise_psi=0.0, noise_omega=0.0) for o in options]
    clean = simulate_batch(base, params=params, initial_states=x0, gains=gains, options=quiet)
    assert not np.array_equal(clean.final_states[1], batch.final_states[1])
    assert np.array_equal(clean.final_states[0], batch.final_states[0])  # run 0: no noise


def test_metrics_only_keeps_no_record(inputs, base, batch):
    params, x0, gains, options = inputs
    out = simulate_batch(base, params=params, initial_states=x0, gains=gains, options=options)
    assert out.record is None
    assert out.metrics.shape == (N_RUNS, L.N_METRICS)
    assert out.final_states.shape == (N_RUNS, 6)
    assert out.status.shape == (N_RUNS, 2)
    assert np.array_equal(out.metrics, batch.metrics, equal_nan=True)
    assert np.array_equal(out.final_states, batch.final_states)


@pytest.mark.parametrize("every", [7, 1000])
def test_decimated_record_is_every_nth_row(inputs, base, batch, one_by_one, every):
    params, x0, gains, options = inputs
    out = simulate_batch(base, params=params, initial_states=x0, gains=gains, options=options,
                         record_every=every)
    assert out.record.shape[1] == round(DURATION / 1e-3) // every + 1
    assert np.array_equal(out.record, batch.record[:, ::every])
    assert np.array_equal(out.metrics, batch.metrics, equal_nan=True)
    single = tr.simulate(one_by_one[2].config, record_every=every)
    assert np.array_equal(single.record, one_by_one[2].record[::every])


def test_defaults_broadcast_from_the_config(base):
    out = simulate_batch(base, n_runs=3, record_every=50)
    single = tr.simulate(base, record_every=50)
    for i in range(3):
        assert np.array_equal(out.record[i], single.record)


def test_a_failing_run_is_reported_and_leaves_the_others_alone(base):
    """psi = pi/2 makes E(q) singular: simulate raises, the batch marks that run only."""
    x0 = np.zeros((3, 6))
    x0[1, 0] = math.pi / 2
    out = simulate_batch(base, initial_states=x0)
    assert out.ok.tolist() == [True, False, True]
    assert out.status[1].tolist() == [1, 0]
    frame = out.metrics_frame()  # failed_at: the failing sample's time, NaN if finished
    assert frame["failed_at"][1] == 0.0 and frame["failed_at"][[0, 2]].isna().all()
    assert frame["status"].tolist() == [0, 1, 0]
    assert np.array_equal(out.final_states[0], out.final_states[2])
    with pytest.raises(tr.ControllerError, match="singular"):
        tr.simulate(dataclasses.replace(base, initial_state=tuple(x0[1])))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_runs": 0}, "n_runs"),
        ({"n_runs": -2}, "n_runs"),
        ({"n_runs": 2.5}, "n_runs"),
        ({"n_runs": 3, "initial_states": np.zeros((2, 6))}, "initial_states"),
        ({"initial_states": np.zeros((2, 5))}, "initial_states"),
        ({"initial_states": np.array([[0.0, np.nan, 0, 0, 0, 0]])}, "initial_states"),
        ({"n_runs": 2, "params": np.zeros((2, 3))}, "params"),
        ({"params": np.full((2, Parameters().to_vector().size), np.inf)}, "params"),
        ({"n_runs": 2, "gains": np.ones((2, 5))}, "gains"),
        ({"gains": np.array([[1.0, 2, 3, np.nan, 5, 6]])}, "gains"),
        ({"n_runs": 2, "options": np.zeros((2, 3))}, "options"),
        ({"n_runs": 2, "controller_params": np.zeros(4)}, "controller_params"),
        ({"n_runs": 2, "record_every": -1}, "record_every"),
        ({"n_runs": 2, "record_every": 1.5}, "record_every"),
        ({"references": [tr.StepReference()]}, "references"),
    ],
)
def test_bad_input_names_the_argument(base, kwargs, name):
    with pytest.raises(ValueError, match=name):
        simulate_batch(base, **kwargs)


def test_a_noise_seed_gives_its_own_stream_seed_zero_included(base):
    """Runs seeded 0, 7, 0 on one plant: the two seeded 0 are the same run, the one seeded
    7 another, and each is ``simulate`` seeded the same (twice over, in another order)."""
    short = dataclasses.replace(base, duration=0.3)
    seeds = [0, 7, 0]
    options = [SimulationOptions(noise_psi=1e-3, noise_omega=0.5, seed=s) for s in seeds]
    out = simulate_batch(short, options=options, record_every=1, threads=1)
    assert np.array_equal(out.record[0], out.record[2])
    assert not np.array_equal(out.record[0], out.record[1])
    for i in (1, 0, 2):
        alone = tr.simulate(dataclasses.replace(short, options=options[i]))
        assert np.array_equal(out.record[i], alone.record), f"run {i} (seed {seeds[i]})"


def test_blas_stays_on_one_thread_until_the_last_running_batch_ends():
    # two batches side by side (montecarlo's chunks): the first to end must not give
    # OpenBLAS its threads back while the other still re-plans
    from threadpoolctl import threadpool_info

    from twinrotor.simulation.blas import ONE_BLAS_THREAD

    def blas_threads() -> set[int]:
        return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}

    before = blas_threads()
    ONE_BLAS_THREAD.acquire()
    with ONE_BLAS_THREAD:
        assert blas_threads() == {1}
    assert blas_threads() == {1}  # the first batch still runs
    ONE_BLAS_THREAD.release()
    assert blas_threads() == before
