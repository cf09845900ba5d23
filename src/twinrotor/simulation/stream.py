"""Long runs in chunks: the compiled run advanced span by span, its record streamed out.

``simulate_streamed`` runs ``kernel.run_span`` over consecutive spans of samples, each
filling one chunk of ``chunk_rows`` record rows in a buffer reused from chunk to chunk,
and hands every chunk to its ``sinks`` (``output.TrajectoryWriter.write``, say) as soon
as it is full. It keeps in memory only every ``keep_every``-th row (the record of the
:class:`~twinrotor.simulation.run.Result` it returns) and takes the metrics from the
kernel's online accumulators, so that it needs chunk_rows + rows / keep_every rows of
memory whatever the duration. The spans carry every state of the loop (``start_run``),
so the rows, the metrics and the final state equal those of one ``run_kernel`` call bit
for bit (tests/test_stream.py).

``simulate_long`` is what ``simulate`` does for a record of more than
:data:`MAX_RECORD_ROWS` rows, or when asked for a ``record_file``.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from twinrotor.config import SimulationConfig
from twinrotor.simulation import layout as L
from twinrotor.simulation.kernel import run_span, start_run
from twinrotor.simulation.online_metrics import finish_metrics
from twinrotor.simulation.run import MAX_RECORD_ROWS, Result, _raise_on_status, kernel_inputs

__all__ = ["CHUNK_ROWS", "MAX_RECORD_ROWS", "simulate_long", "simulate_streamed"]

CHUNK_ROWS = 1 << 16  # record rows per chunk (output.BLOCK_ROWS: write_result's row groups)

Sink = Callable[[int, np.ndarray], None]


def simulate_streamed(cfg: SimulationConfig, *, record_every: int = 1, keep_every: int = 1,
                      sinks: Sequence[Sink] = (), chunk_rows: int | None = None) -> Result:
    """Run ``cfg`` in chunks of ``chunk_rows`` record rows (default :data:`CHUNK_ROWS`).

    Each chunk goes to every sink as ``sink(first_row, block)``: rows first_row,
    first_row + 1, ... of the record (one row per ``record_every`` samples), in order.
    ``block`` is a buffer reused for the next chunk (copy what you keep), and a sink must
    not draw from numba's generator (the run's noise continues there between chunks).
    The returned Result holds every ``keep_every``-th row of the record
    (``result.record_every`` = record_every * keep_every samples apart), the metrics of the
    whole run and its final state. Raises as ``simulate`` does when the run fails.
    """
    chunk_rows = CHUNK_ROWS if chunk_rows is None else chunk_rows
    for name, value in (("record_every", record_every), ("keep_every", keep_every),
                        ("chunk_rows", chunk_rows)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    n, dt, substeps = cfg.n_steps, cfg.dt, cfg.substeps
    rows = n // record_every + 1
    buffer = np.empty((min(chunk_rows, rows), L.N_SIGNALS))
    kept = np.empty(((rows - 1) // keep_every + 1, L.N_SIGNALS))
    x = np.array(cfg.initial_state, dtype=np.float64)
    p, ctrl, reference, opts = kernel_inputs(cfg)
    start = time.perf_counter()  # one step on copies: compiles or loads the kernels
    run_span(0, 1, x.copy(), p, (*ctrl[:3], ctrl[3].copy()), reference, (dt, 1, substeps), opts,
             0, buffer, start_run(opts))
    jit = time.perf_counter() - start
    wall = 0.0
    carry = start_run(opts)  # seeds the generator: nothing else may draw from it until the end
    for r0 in range(0, rows, chunk_rows):
        r1 = min(rows, r0 + chunk_rows)
        k1 = r1 * record_every if r1 < rows else n + 1
        block = buffer[:r1 - r0]
        start = time.perf_counter()
        status, step = run_span(r0 * record_every, k1, x, p, ctrl, reference, (dt, n, substeps),
                                opts, record_every, block, carry)
        wall += time.perf_counter() - start
        _raise_on_status(status, step, dt, x)
        first = -(-r0 // keep_every)
        taken = block[first * keep_every - r0::keep_every]
        kept[first:first + taken.shape[0]] = taken
        for sink in sinks:
            sink(r0, block)
    metrics = np.empty(L.N_METRICS)
    finish_metrics(carry[1], n, dt, metrics)
    metric_values = dict(zip(L.METRICS, metrics.tolist(), strict=True))
    return Result(cfg, kept, metric_values, x, wall, jit, record_every=record_every * keep_every)


def simulate_long(cfg: SimulationConfig, record_every: int, record_file: str | Path | None,
                  max_rows: int = MAX_RECORD_ROWS) -> Result:
    """``simulate`` for a record of more than ``max_rows`` rows, or with a
    ``record_file``: the full record streamed to that Parquet file (written under a
    temporary name, renamed when complete), at most ``max_rows`` evenly spaced rows of it
    in memory; without a file a warning says what was kept."""
    from twinrotor.output import TrajectoryWriter

    rows = cfg.n_steps // record_every + 1
    keep_every = math.ceil(rows / max_rows)
    if record_file is None:
        warnings.warn(
            f"simulate: the record has {rows} rows, more than the {max_rows} kept in "
            f"memory: result.record holds every {keep_every}th of them (result.record_every "
            f"= {keep_every * record_every} samples); pass record_file='run.parquet' to keep "
            "them all on disk", stacklevel=3)
        return simulate_streamed(cfg, record_every=record_every, keep_every=keep_every)
    path = Path(record_file)
    if path.suffix != ".parquet":
        raise ValueError(f"record_file must name a .parquet file, got {str(record_file)!r}")
    tmp = path.with_name(f".tmp-{path.name}")
    try:
        with TrajectoryWriter(cfg, parquet=tmp) as writer:
            result = simulate_streamed(cfg, record_every=record_every, keep_every=keep_every,
                                       sinks=(writer.write,))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    result.record_file = path
    return result
