"""Draws made once up front, and the two backends that run them chunk by chunk.

Determinism: every random number of a study comes from ``numpy.random.default_rng(seed)``
in the driver, before any run starts (parameter sets, then initial states), and each
run's noise seed from ``numpy.random.SeedSequence(seed).spawn(runs)``. A chunk is a
plain call of :func:`twinrotor.simulation.batch.simulate_batch` on some rows, and a
batch run is bit-for-bit the same run made alone, so neither the chunk size nor the
backend (this machine or a Dask cluster) can change a number.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numba
import numpy as np

from twinrotor.config import SimulationConfig
from twinrotor.sampling import sample_parameter_vectors
from twinrotor.simulation import layout as L
from twinrotor.simulation.batch import simulate_batch
from twinrotor.simulation.lanes import LANES

from .settings import MonteCarloSettings

__all__ = ["ChunkOutput", "Draws", "SchedulerError", "draw", "iter_dask", "iter_local",
           "probe", "run_chunk", "side_by_side"]

_PSI, _PHI, _PSI_REF, _PHI_REF = (L.SIGNALS.index(s) for s in ("psi", "phi", "psi_ref",
                                                                "phi_ref"))


class SchedulerError(ConnectionError):
    """The Dask scheduler cannot be reached (or Dask is not installed)."""


@dataclass
class Draws:
    """Everything random about a study, drawn before the first run."""

    params: np.ndarray  # (N, VECTOR_SIZE) packed plant parameters
    initial_states: np.ndarray  # (N, 6)
    options: np.ndarray  # (N, N_OPTIONS), with per-run noise seeds, band and settle time
    noise_seeds: np.ndarray  # (N,) int64, -1 for runs without random inputs


@dataclass
class ChunkOutput:
    """What a chunk sends back: metrics, status and the decimated errors (float32)."""

    metrics: np.ndarray  # (n, N_METRICS)
    status: np.ndarray  # (n, 2) int64: code, step
    errors: np.ndarray  # (n, rows, 2) float32: e_psi, e_phi = q - q*; NaN after a failure
    wall_time: float


def draw(cfg: SimulationConfig, settings: MonteCarloSettings) -> Draws:
    """Draw the N parameter sets, initial states and noise seeds of a study."""
    n = settings.runs
    rng = np.random.default_rng(settings.seed)
    params = sample_parameter_vectors(rng, n, cfg.params, settings.spreads(),
                                      settings.distribution)
    # one xi per state entry and run whatever the spreads, so spreads never shift draws
    if settings.distribution == "uniform":
        xi = rng.uniform(-1.0, 1.0, size=(n, 6))
    else:
        xi = rng.standard_normal(size=(n, 6))
    x0 = np.asarray(cfg.initial_state) + np.asarray(settings.initial_spread_vector()) * xi
    p = cfg.params  # the stops are never perturbed
    x0[:, 0] = np.clip(x0[:, 0], p.psi_min, p.psi_max)
    x0[:, 1] = np.clip(x0[:, 1], p.phi_min, p.phi_max)
    opts = np.tile(cfg.options.to_vector(), (n, 1))
    opts[:, L.OPT_SETTLE_TIME] = settings.after
    opts[:, L.OPT_BAND] = settings.band
    if cfg.options.random:
        children = np.random.SeedSequence(settings.seed).spawn(n)
        seeds = np.array([c.generate_state(1, np.uint32)[0] for c in children], np.int64)
    else:
        seeds = np.full(n, -1, np.int64)
    opts[:, L.OPT_SEED] = seeds
    return Draws(params, x0, opts, seeds)


def record_every(cfg: SimulationConfig, points: int) -> int:
    """Decimation giving about ``points`` samples per run for the envelope."""
    return max(1, cfg.n_steps // max(1, points - 1))


def run_chunk(cfg: SimulationConfig, params: np.ndarray, initial_states: np.ndarray,
              options: np.ndarray, every: int, threads: int | None = None) -> ChunkOutput:
    """Simulate some runs (on this machine or on a Dask worker); keep only the errors.

    The controller keeps the config's nominal model; only the plant gets ``params``.
    Inputs are copied first: arrays unpickled on a worker may be read-only, a different
    numba type that would compile the batch kernel once more.
    """
    params, initial_states, options = (np.array(a, dtype=np.float64, order="C")
                                       for a in (params, initial_states, options))
    # one compiled batch at a time per process (simulate_batch's lock: a Dask worker with
    # several threads runs its chunks one after the other, each on all of numba's threads)
    res = simulate_batch(cfg, params=params, initial_states=initial_states,
                         options=options, record_every=every, threads=threads)
    rec = res.record
    errors = np.empty((*rec.shape[:2], 2), np.float32)
    errors[..., 0] = rec[..., _PSI] - rec[..., _PSI_REF]
    errors[..., 1] = rec[..., _PHI] - rec[..., _PHI_REF]
    written = np.arange(rec.shape[1]) * every  # step of each recorded row
    for r in np.flatnonzero(res.status[:, 0] != 0):
        errors[r, written >= res.status[r, 1]] = np.nan  # rows never written
    return ChunkOutput(res.metrics, res.status, errors, res.wall_time)


def probe(cfg: SimulationConfig, draws: Draws, rows: slice, steps: int,
          threads: int | None = None) -> float:
    """Wall time (s) of the first ``steps`` periods of the runs ``rows`` (at least 2):
    compiles or loads the batch kernel of the chunks (the same loop, SIMD lanes or
    scalar, for as many runs as a chunk from LANES on), and times it. Not a chunk: its
    results are dropped."""
    short = cfg.replace(duration=steps * cfg.dt)
    start = time.perf_counter()
    simulate_batch(short, params=np.array(draws.params[rows]),
                   initial_states=np.array(draws.initial_states[rows]),
                   options=np.array(draws.options[rows]), record_every=steps, threads=threads)
    return time.perf_counter() - start


def chunk_bounds(n: int, chunk: int) -> list[tuple[int, int]]:
    """[lo, hi) of each chunk; a trailing one-run chunk is merged into the one before.

    (A batch of one run hands numba read-only broadcast rows, a second signature of the
    batch kernel to compile: tens of seconds for nothing.)
    """
    bounds = [(lo, min(n, lo + chunk)) for lo in range(0, n, chunk)]
    if len(bounds) > 1 and bounds[-1][1] - bounds[-1][0] == 1 and chunk > 1:
        bounds[-2:] = [(bounds[-2][0], n)]
    return bounds


def default_chunk(n: int, workers: int, *, local: bool) -> int:
    """About 40 chunks (at least 4 per Dask worker thread). Locally, from LANES runs per
    numba thread on, whole groups of the batch's SIMD lanes (``simulation.lanes``: a
    chunk of fewer runs than a group takes the scalar loop, and a partial group computes
    its empty lanes all the same), run side by side, one chunk per thread
    (``side_by_side``); below that, at least one run per thread, each chunk on all of
    them."""
    if local:
        size = max(workers, math.ceil(n / 40))
        if n >= LANES * workers:
            size = math.ceil(size / LANES) * LANES
        return max(1, min(n, size))
    return max(min(n, 2), math.ceil(n / max(40, 4 * workers)))


def side_by_side(chunks: int, workers: int) -> bool:
    """Whether a local study runs its chunks side by side, each on one thread, rather
    than one after the other, each on all: with at least two chunks per thread. A chunk's
    time varies with its plants (cascade-robust's predictive stage re-plans only on the
    plants its supervisor hands over: 74 of the ±10 % study's 1000), and a thread that
    finishes a chunk takes the next one instead of waiting for the slowest of the
    chunk's groups."""
    return workers > 1 and chunks >= 2 * workers


def iter_local(cfg: SimulationConfig, draws: Draws, bounds: list[tuple[int, int]], every: int,
               threads: int | None = None, only: list[int] | None = None
               ) -> Iterator[tuple[int, ChunkOutput]]:
    """Chunks on this machine (those in ``only``, default all): (index, output), in order
    or, side by side (``side_by_side``), as they finish."""
    todo = list(range(len(bounds)) if only is None else only)
    workers = threads or numba.get_num_threads()
    parallel = side_by_side(len(todo), workers)

    def run(i: int) -> ChunkOutput:
        lo, hi = bounds[i]
        return run_chunk(cfg, draws.params[lo:hi], draws.initial_states[lo:hi],
                         draws.options[lo:hi], every, 1 if parallel else threads)

    if not parallel:
        for i in todo:
            yield i, run(i)
        return
    yield from _side_by_side(run, todo, workers)


def _side_by_side(run, todo: list[int], workers: int) -> Iterator[tuple[int, ChunkOutput]]:
    """``run(i)`` for each i of ``todo`` on ``workers`` daemon threads, each taking the
    next index when it is done: (i, output) as they finish. The waiting thread wakes
    every 0.1 s, so Ctrl-C is seen at once; the chunks then running finish in the
    background, their output dropped, and no new one starts."""
    pending = list(reversed(todo))
    finished: list[tuple[int, ChunkOutput | BaseException]] = []
    ready = threading.Condition()
    stop = False

    def worker() -> None:
        nonlocal stop
        while True:
            with ready:
                if stop or not pending:
                    return
                i = pending.pop()
            try:
                out: ChunkOutput | BaseException = run(i)
            except BaseException as exc:  # handed to the waiting thread
                out = exc
            with ready:
                finished.append((i, out))
                stop = stop or isinstance(out, BaseException)
                ready.notify_all()

    for _ in range(min(workers, len(todo))):
        threading.Thread(target=worker, name="twinrotor-chunk", daemon=True).start()
    try:
        for _ in todo:
            with ready:
                while not finished:
                    ready.wait(0.1)
                i, out = finished.pop(0)
            if isinstance(out, BaseException):
                raise out
            yield i, out
    finally:
        with ready:
            stop = True  # the chunks running finish in the background, no new one starts


def connect(scheduler, timeout: float = 3.0):
    """A ``dask.distributed.Client``: from an address (within ``timeout`` s) or as given.

    Returns (client, owned): ``owned`` is True when we opened it (and must close it).
    """
    try:
        from dask.distributed import Client
    except ImportError:
        raise SchedulerError(
            "the Dask backend needs dask.distributed: pip install '.[dask]' in a clone of twinrotor"
        ) from None
    if isinstance(scheduler, Client):
        return scheduler, False
    if not isinstance(scheduler, str):  # a cluster object (LocalCluster, ...)
        return Client(scheduler, timeout=f"{timeout}s"), True
    try:
        return Client(scheduler, timeout=f"{timeout}s"), True
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise SchedulerError(
            f"cannot reach the Dask scheduler at {scheduler!r} within {timeout:g} s: {exc}"
        ) from None


def n_worker_threads(client) -> int:
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # a best guess: it only sizes the chunks
        return 1


def iter_dask(client, cfg: SimulationConfig, draws: Draws, bounds: list[tuple[int, int]],
              every: int, only: list[int] | None = None) -> Iterator[tuple[int, ChunkOutput]]:
    """Chunks as they complete on a Dask cluster: (chunk index, output).

    Closing the iterator early (an error or Ctrl-C in the consumer) cancels the chunks
    not yet finished.
    """
    from dask.distributed import as_completed

    futures = {}
    for i in range(len(bounds)) if only is None else only:
        lo, hi = bounds[i]
        fut = client.submit(run_chunk, cfg, draws.params[lo:hi], draws.initial_states[lo:hi],
                            draws.options[lo:hi], every, pure=False)
        futures[fut] = i
    try:
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        pending = [f for f in futures if not f.done()]
        if pending:
            client.cancel(pending)
