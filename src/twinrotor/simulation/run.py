"""``simulate``: one closed-loop run, compiled, returning a :class:`Result`."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twinrotor._checks import MAX_STEPS, STATE_NAMES, short_repr, whole_number
from twinrotor.config import ConfigError, SimulationConfig, from_dict, load_config
from twinrotor.control.base import STATUS_MESSAGES, ControllerDesign, ControllerError
from twinrotor.control.designs import CONTROLLERS
from twinrotor.control.dispatch import Law
from twinrotor.simulation import layout as L
from twinrotor.simulation.blas import ONE_BLAS_THREAD, plans_ahead
from twinrotor.simulation.kernel import run_span, start_run
from twinrotor.simulation.online_metrics import accumulate, finish_metrics, new_accumulators
from twinrotor.simulation.step import (
    SCRATCH_DIAG,
    SCRATCH_MEASURED,
    actuate_and_advance,
    estimate_rates,
    new_scratch,
    seed_noise,
    sense,
)

__all__ = ["CHUNK_ROWS", "MAX_RECORD_ROWS", "Result", "SimulationDiverged", "kernel_inputs",
           "resolve_config", "simulate", "simulate_long", "simulate_streamed"]

MAX_RECORD_ROWS = 1 << 21  # simulate keeps at most this many rows in memory (285 MB)


class SimulationDiverged(RuntimeError):
    """The state stopped being finite (or left |x| < 1e9); the message says when and which."""


@dataclass
class Result:
    """A finished run: the record (one row per ``record_every`` controller samples),
    metrics and config.

    ``result["psi"]`` is a column by name (see ``SIGNALS``); ``to_dataframe()`` gives
    them all as a pandas DataFrame. ``record_file``: the Parquet file holding the full
    record of a run streamed to disk (``simulate(record_file=...)``), else None.
    """

    config: SimulationConfig
    record: np.ndarray
    metrics: dict[str, float]
    final_state: np.ndarray
    wall_time: float
    jit_time: float = 0.0
    record_every: int = 1
    record_file: Path | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.record[:, L.SIGNALS.index(name)]
        except ValueError:
            raise KeyError(f"no signal {name!r}; signals: {', '.join(L.SIGNALS)}") from None

    @property
    def t(self) -> np.ndarray:
        return self["t"]

    def to_dataframe(self):  # -> pandas.DataFrame
        import pandas as pd

        return pd.DataFrame(self.record, columns=list(L.SIGNALS))


def resolve_config(
    config: SimulationConfig | str | Path | list | tuple | dict[str, Any] | None = None,
    *,
    duration: float | None = None,
    dt: float | None = None,
    preset: str | None = None,
) -> SimulationConfig:
    """A validated config from an object, a TOML path (or a list of them, laid over each
    other in order) or a dict, with keyword overrides."""
    if config is None or (isinstance(config, list | tuple) and not config):
        config = SimulationConfig()
    elif isinstance(config, str | Path | list | tuple):
        config = load_config(config)
    elif isinstance(config, dict):
        config = from_dict(config)
    elif not isinstance(config, SimulationConfig):
        raise ConfigError("config must be a SimulationConfig, a TOML file's path (or a list "
                          f"of them) or a dict of tables, got {short_repr(config)}")
    if duration is not None or dt is not None or preset is not None:
        config = config.replace(duration=duration, dt=dt, preset=preset)
    return config


def simulate(
    config: SimulationConfig | str | Path | dict[str, Any] | None = None,
    *,
    duration: float | None = None,
    dt: float | None = None,
    preset: str | None = None,
    controller: str | ControllerDesign | Callable[[float, np.ndarray], np.ndarray] | None = None,
    record_every: int = 1,
    record_file: str | Path | None = None,
    overwrite: bool = False,
) -> Result:
    """Simulate one closed-loop run; by default the paper's Section 4 scenario over 400 s.

    ``config`` is a :class:`SimulationConfig`, a TOML file or a dict of tables; the
    keywords override it. ``controller`` replaces the config's controller: by a compiled
    one, given by name (``"lqr"``: the paper's or default gains) or as a design object, or
    by any sampled Python controller (see ``twinrotor.control.base``), called inside the
    compiled loop's own period (same sensors, delay and disturbances; about 100x
    slower). ``record_every`` keeps every n-th sample. Raises SimulationDiverged if the
    state blows up.

    Long runs (compiled controllers): memory stays bounded whatever the duration.
    ``result.record`` never holds more than :data:`MAX_RECORD_ROWS` rows (2**21 =
    2,097,152, 285 MB: 2097 s at the default 1 ms). A longer record (n_steps //
    record_every + 1 rows) is run in chunks and ``result.record`` keeps every k-th of its
    rows, the fewest that fit (so ``result.record_every`` = k * record_every samples
    apart), with a warning; the metrics are those of every sample all the same
    (accumulated as the run goes). Give
    ``record_file="run.parquet"`` to stream the full record to that Parquet file (the
    columns of ``trajectory.parquet``, written under a temporary name and renamed when
    complete; ``result.record_file`` is its path); ``result.record`` then holds the same
    rows as without it, and no warning. An existing ``record_file`` is never replaced
    unless ``overwrite=True`` (FileExistsError before the run). Shorter runs without
    ``record_file`` are done as before, in one call, the whole record in memory. A Python
    controller's run keeps every sample in memory (it is about 100x slower: long runs are
    for compiled ones).
    """
    cfg = resolve_config(config, duration=duration, dt=dt, preset=preset)
    whole_number(record_every, "record_every", 1, MAX_STEPS)
    if record_file is not None and not isinstance(record_file, str | os.PathLike):
        raise ValueError(f"record_file must be a path, got {short_repr(record_file)}")
    if isinstance(controller, str | ControllerDesign):
        cfg = dataclasses.replace(cfg, controller=_design(controller, cfg))
    elif controller is not None:
        if not callable(controller):
            raise TypeError(
                f"controller must be a controller name ({', '.join(CONTROLLERS)}), a "
                f"ControllerDesign or a callable (t, x) -> [u_m, u_t]; got {controller!r}"
            )
        if record_file is not None:
            raise ValueError("record_file needs a compiled controller (a name or a "
                             "ControllerDesign), not a Python callable")
        return _simulate_python(cfg, controller, record_every)
    rows = cfg.n_steps // record_every + 1
    if record_file is not None or rows > MAX_RECORD_ROWS:
        return simulate_long(cfg, record_every, record_file, MAX_RECORD_ROWS, overwrite)
    # one chunk holding the whole record: the kernels twinrotor simulate runs, the record
    # filled in place
    return _run_in_chunks(cfg, record_every, 1, (), rows)


def _design(controller: str | ControllerDesign, cfg: SimulationConfig) -> ControllerDesign:
    """A compiled design from its name (the paper's gains, the config's plant as its
    model) or as given."""
    if isinstance(controller, ControllerDesign):
        return controller
    if controller not in CONTROLLERS:
        raise ValueError(
            f"controller {controller!r} is unknown (known: {', '.join(CONTROLLERS)})"
        )
    return CONTROLLERS[controller](params=cfg.params)


def _raise_on_status(status: int, step: int, dt: float, x: np.ndarray) -> None:
    if status == 0:
        return
    t = step * dt
    if status == L.STATUS_DIVERGED:
        bad = [
            f"{name} = {float(value):.6g}"
            for name, value in zip(STATE_NAMES, x, strict=True)
            if not abs(value) < L.DIVERGENCE_LIMIT
        ]
        raise SimulationDiverged(
            f"simulation diverged at t = {t:.6g} s: {', '.join(bad)} "
            f"(state {np.array2string(x, precision=4)})"
        )
    raise ControllerError(f"t = {t:.6g} s, psi = {x[0]:.6g} rad: {STATUS_MESSAGES[status]}")


def kernel_inputs(cfg: SimulationConfig) -> tuple[np.ndarray, tuple, tuple, np.ndarray]:
    """(plant vector, controller tuple, reference tuple, options vector) of ``cfg``, as
    ``run_kernel`` and ``closed_loop_period`` take them."""
    ctrl = cfg.controller
    controller = (Law(ctrl.kind), ctrl.gains_vector(), ctrl.params_vector(), ctrl.initial_state())
    reference = (cfg.reference.kind, cfg.reference.to_vector())
    return cfg.params.to_vector(), controller, reference, cfg.options.to_vector()


def _simulate_python(cfg: SimulationConfig, controller: Callable, record_every: int) -> Result:
    """The compiled loop's period (``step.sense``, ``step.estimate_rates``, then
    ``controller``, then ``step.actuate_and_advance``), a Python controller in the middle.

    Noise, quantization, delay and disturbances are those of the compiled loop, drawn
    from the same generator in the same order, so ``design.sampled(...)`` here gives the
    compiled run bit for bit. What it cannot do: batches and Monte Carlo (compiled
    controllers only), and speed (a Python call per period, about 100x slower).
    """
    if hasattr(controller, "reset"):
        controller.reset()
    p, _, reference, opts = kernel_inputs(cfg)
    n, dt, substeps = cfg.n_steps, cfg.dt, cfg.substeps
    x = np.array(cfg.initial_state, dtype=np.float64)
    record = np.empty((n + 1, L.N_SIGNALS))
    scratch = new_scratch(int(opts[L.OPT_DELAY_STEPS]))
    measured, diag = scratch[SCRATCH_MEASURED], scratch[SCRATCH_DIAG]
    noisy = bool(opts[L.OPT_SEED] >= 0.0)
    if noisy:
        seed_noise(int(opts[L.OPT_SEED]))
    acc = new_accumulators()
    settle, band, u_max = cfg.options.settle_time, cfg.options.band, cfg.params.u_max
    start = time.perf_counter()
    for k in range(n + 1):
        t = k * dt
        sense(k, x, reference, dt, opts, noisy, scratch)
        estimate_rates(k, dt, opts, scratch)
        u = np.asarray(controller(t, measured.copy()), dtype=np.float64)
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise ValueError(f"controller returned {u!r} at t = {t:.6g} s; expected 2 finite volts")
        diag[:] = getattr(controller, "diagnostics", np.nan)
        status = actuate_and_advance(k, float(u[0]), float(u[1]), x, p, dt, substeps, opts,
                                     noisy, scratch, record[k], k < n)
        if status != L.STATUS_OK:
            _raise_on_status(status, k + 1, dt, x)
        if k < n:
            accumulate(acc, k, record[k], u_max, settle, band)
    wall = time.perf_counter() - start
    metrics = np.empty(L.N_METRICS)
    finish_metrics(acc, n, dt, metrics)
    metric_values = dict(zip(L.METRICS, metrics.tolist(), strict=True))
    return Result(cfg, record[::record_every].copy(), metric_values, x, wall,
                  record_every=record_every)


# --- long runs in chunks ------------------------------------------------------------------
# Long runs in chunks: the compiled run advanced span by span, its record streamed out.
#
# ``simulate_streamed`` runs ``kernel.run_span`` over consecutive spans of samples, each
# filling one chunk of ``chunk_rows`` record rows in a buffer reused from chunk to chunk,
# and hands every chunk to its ``sinks`` (``trajectory.TrajectoryWriter.write``, say) as soon
# as it is full. It keeps in memory only every ``keep_every``-th row (the record of the
# :class:`~twinrotor.simulation.run.Result` it returns) and takes the metrics from the
# kernel's online accumulators, so that it needs chunk_rows + rows / keep_every rows of
# memory whatever the duration. The spans carry every state of the loop (``start_run``),
# so the rows, the metrics and the final state equal those of one ``run_kernel`` call bit
# for bit (tests/test_stream.py).
#
# ``simulate_long`` is what ``simulate`` does for a record of more than
# :data:`MAX_RECORD_ROWS` rows, or when asked for a ``record_file``.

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
        whole_number(value, name, 1, MAX_STEPS)
    return _run_in_chunks(cfg, record_every, keep_every, sinks, chunk_rows)


def _run_in_chunks(cfg: SimulationConfig, record_every: int, keep_every: int,
                   sinks: Sequence[Sink], chunk_rows: int) -> Result:
    """``simulate_streamed`` on checked arguments (and ``simulate``'s one-chunk run)."""
    n, dt, substeps = cfg.n_steps, cfg.dt, cfg.substeps
    rows = n // record_every + 1
    kept = np.empty(((rows - 1) // keep_every + 1, L.N_SIGNALS))
    # one chunk keeping every row: the run writes straight into the record it returns
    whole = keep_every == 1 and chunk_rows >= rows
    buffer = kept if whole else np.empty((min(chunk_rows, rows), L.N_SIGNALS))
    x = np.array(cfg.initial_state, dtype=np.float64)
    p, ctrl, reference, opts = kernel_inputs(cfg)
    start = time.perf_counter()  # one step on copies: compiles or loads the kernels
    run_span(0, 1, x.copy(), p, (*ctrl[:3], ctrl[3].copy()), reference, (dt, 1, substeps), opts,
             0, buffer, start_run(opts))
    jit = time.perf_counter() - start
    wall = 0.0
    carry = start_run(opts)  # seeds the generator: nothing else may draw from it until the end
    with ONE_BLAS_THREAD if plans_ahead(cfg.controller) else contextlib.nullcontext():
        for r0 in range(0, rows, chunk_rows):
            r1 = min(rows, r0 + chunk_rows)
            k1 = r1 * record_every if r1 < rows else n + 1
            block = buffer[:r1 - r0]
            start = time.perf_counter()
            status, step = run_span(r0 * record_every, k1, x, p, ctrl, reference,
                                    (dt, n, substeps), opts, record_every, block, carry)
            wall += time.perf_counter() - start
            _raise_on_status(status, step, dt, x)
            if not whole:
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
                  max_rows: int = MAX_RECORD_ROWS, overwrite: bool = False) -> Result:
    """``simulate`` for a record of more than ``max_rows`` rows, or with a
    ``record_file``: the full record streamed to that Parquet file (written under a
    temporary name, renamed when complete), at most ``max_rows`` evenly spaced rows of it
    in memory; without a file a warning says what was kept."""
    from twinrotor.trajectory import TrajectoryWriter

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
    if path.exists() and not overwrite:
        raise FileExistsError(f"record_file {str(path)!r} already exists (pass overwrite=True "
                              "to replace it)")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"record_file {str(path)!r}: folder {str(path.parent)!r} "
                                "does not exist")
    # a name of our own beside the target (never a file of the user's), renamed when done
    fd, name = tempfile.mkstemp(prefix=f".tmp-{path.name}.", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        with TrajectoryWriter(cfg, parquet=tmp, background=True) as writer:
            result = simulate_streamed(cfg, record_every=record_every, keep_every=keep_every,
                                       sinks=(writer.write,))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    result.record_file = path
    return result
