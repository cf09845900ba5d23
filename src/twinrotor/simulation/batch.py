"""Many runs at once: ``simulate_batch`` runs N closed loops in parallel over the cores.

Each run has its own plant parameter vector, initial state, controller gains,
reference and options (noise, delay, disturbances, seed); everything not given is
taken from the base config. The controller kind and the timing (dt, duration,
substeps) are shared. Metrics are accumulated inside the compiled loop, so memory is
O(N) unless trajectories are asked for, and then only every ``record_every``-th sample
is kept: 10,000 runs x 400 s with metrics only need a few MB.

Every run goes through the same compiled kernels as :func:`simulate`, so a batch gives
bit-for-bit the same numbers as the same runs made one by one: either ``run_kernel``
itself, one run after the other in each thread, or, where it applies (runs without noise,
input delay or rate estimator), the same period's kernels on ``simulation.lanes.LANES``
runs side by side, which LLVM turns into SIMD code (2.7-3.1x less CPU time for the 1000-run
benchmark, ``benchmarks/bench_lanes.py``).
"""

from __future__ import annotations

import dataclasses
import functools
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from twinrotor._checks import MAX_STEPS, short_repr, thread_count, whole_number
from twinrotor.config import SimulationConfig, SimulationOptions
from twinrotor.control.base import ControllerDesign
from twinrotor.control.dispatch import STATE_SIZE, Law
from twinrotor.parameters import VECTOR_SIZE, Parameters, check_parameter_rows
from twinrotor.references import VECTOR_SIZE as REF_SIZE
from twinrotor.references import Reference
from twinrotor.simulation import layout as L
from twinrotor.simulation.blas import ONE_BLAS_THREAD
from twinrotor.simulation.kernel import run_batch_kernel, run_batch_serial
from twinrotor.simulation.lanes import LANES, lanes_apply, run_lanes
from twinrotor.simulation.run import resolve_config

__all__ = ["BatchResult", "check_gain_rows", "simulate_batch"]


@dataclass
class BatchResult:
    """Per-run metrics (N, n_metrics), final states (N, 6), status (N, 2) = (code, step)
    and, if asked for, decimated records (N, n_rows, n_signals)."""

    config: SimulationConfig
    metrics: np.ndarray
    final_states: np.ndarray
    status: np.ndarray
    record: np.ndarray | None
    wall_time: float

    @property
    def n_runs(self) -> int:
        return self.metrics.shape[0]

    @property
    def ok(self) -> np.ndarray:
        """Boolean mask of the runs that finished (no divergence, no controller error)."""
        return self.status[:, 0] == 0

    def metrics_frame(self):  # -> pandas.DataFrame
        """Metrics by name, one row per run, with ``status`` and ``failed_at`` (s)."""
        import pandas as pd

        frame = pd.DataFrame(self.metrics, columns=list(L.METRICS))
        frame.insert(0, "status", self.status[:, 0])
        failed_at = np.where(self.ok, np.nan, self.status[:, 1] * self.config.dt)
        frame.insert(1, "failed_at", failed_at)
        return frame


def _rows(values: Any, n: int, width: int, what: str, pack: Callable | None = None
          ) -> np.ndarray:
    """An (n, width) float64 array from a single row, n rows, or objects packed by ``pack``."""
    if pack is not None and isinstance(values, Sequence) and values and not isinstance(
        values[0], int | float | np.floating | np.ndarray | Sequence
    ):
        values = [pack(v) for v in values]
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 1:
        arr = np.broadcast_to(arr, (n, arr.shape[0]))
    if arr.shape != (n, width):
        raise ValueError(f"{what} must have shape ({n}, {width}) or ({width},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        row, col = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{what}[{row}, {col}] must be finite, got {arr[row, col]!r}")
    # a fresh, writeable C array: broadcast views are read-only, and a read-only array is a
    # different numba signature (a second compile of the batch kernel)
    return np.array(arr, dtype=np.float64, order="C")


# numba's workqueue threading layer must not be entered from two threads at once: one
# compiled batch at a time per process (a Dask worker's threads, or a batch still running
# in the background after Ctrl-C, wait for it)
_KERNEL_LOCK = threading.Lock()


def _interruptible(kernel: Callable, args: tuple, threads: int) -> None:
    """``kernel(*args)`` on ``threads`` numba threads, in a thread of its own that this
    one waits for, so that Ctrl-C (and any signal handler) is seen within a fraction of a
    second even while one compiled call runs for hours (the kernels release the GIL).
    On an interrupt the call finishes in the background, its output dropped. A serial
    kernel (one thread) stays outside numba's threading layer and its lock."""
    outcome: list[BaseException] = []

    def work() -> None:
        try:
            if threads == 1:
                with ONE_BLAS_THREAD:
                    kernel(*args)
                return
            with _KERNEL_LOCK, ONE_BLAS_THREAD:
                before = numba.get_num_threads()
                numba.set_num_threads(threads)  # a setting of the calling thread
                try:
                    kernel(*args)
                finally:
                    numba.set_num_threads(before)
        except BaseException as exc:  # handed to the waiting thread
            outcome.append(exc)

    if threading.current_thread() is not threading.main_thread():
        work()  # signals reach the main thread only: nothing to wait for here
    else:
        worker = threading.Thread(target=work, name="twinrotor-batch", daemon=True)
        worker.start()
        while worker.is_alive():
            worker.join(0.1)
    if outcome:
        raise outcome[0]


def check_gain_rows(design: ControllerDesign, gains: np.ndarray) -> None:
    """Every distinct row of ``gains`` as its design would take it (the same checks as a
    ``[controller]`` table: positive gains, a Hurwitz integral, ...), or a ValueError
    naming the row. The rows of a design whose vector is its keys in order (cascade,
    pid, cascade-plus, cascade-robust) are read back into the design; an LQR gain matrix
    or a program's schedule only has to be finite."""
    from twinrotor.config_tables import keys_of

    names = _VECTOR_KEYS.get(design.name, [f.name for f in keys_of(type(design))])
    try:
        packs = np.array_equal(_gains_of(design, names, design.gains_vector()),
                               design.gains_vector())
    except (TypeError, ValueError):
        packs = False
    if not packs:
        return  # not a vector of its keys (lqr: K; program: the schedule)
    rows, first = np.unique(gains, axis=0, return_index=True)
    for row, i in sorted(zip(rows, first, strict=True), key=lambda pair: pair[1]):
        try:
            _gains_of(design, names, row)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"gains[{i}] ({design.name}): {exc}") from None


#: the keys in the order of a design's gains vector, where it is not their declaration's
_VECTOR_KEYS = {"cascade-robust": [
    "kp_e", "kd_m", "kp_m", "observer_time", "rotor_observer_time", "ki_m", "aw_gain",
    "torque_limit", "rotor_limit", "integral_limit", "feedforward", "error_limit",
    "coulomb_band", "reaction_zero", "zero_floor", "reaction_feedforward", "reaction_limit",
    "horizon", "segment", "model_step", "error_every", "smooth_weight", "iterations",
    "offset_gain", "supervise_after", "switch_error", "saturation_hold", "fallback_error",
    "fit_gravity", "plan_latency", "observer_ramp"]}


def _gains_of(design: ControllerDesign, names: list[str], row: np.ndarray) -> np.ndarray:
    """``row`` read as ``design``'s keys ``names`` in order (pairs take two entries, a
    flag 0 or 1), built into that design (its own checks) and packed again."""
    values, at = {}, 0
    for name in names:
        current = getattr(design, name)
        width = len(current) if isinstance(current, tuple) else 1
        entries = [float(v) for v in row[at:at + width]]
        if isinstance(current, tuple):
            if isinstance(current[0], bool):
                entries = [_flag(v, name) for v in entries]
            values[name] = tuple(entries)
        elif isinstance(current, bool):
            values[name] = _flag(entries[0], name)
        elif isinstance(current, int):
            values[name] = int(entries[0]) if entries[0].is_integer() else entries[0]
        else:
            values[name] = entries[0]
        at += width
    if at != row.size:
        return np.array([])
    return dataclasses.replace(design, **values).gains_vector()


def _flag(value: float, name: str) -> bool:
    if value not in (0.0, 1.0):
        raise ValueError(f"{name!r} must be 0 or 1 (false or true), got {value!r}")
    return value == 1.0


def simulate_batch(
    config: SimulationConfig | str | Path | dict[str, Any] | None = None,
    *,
    n_runs: int | None = None,
    params: Sequence[Parameters] | np.ndarray | None = None,
    initial_states: np.ndarray | None = None,
    gains: np.ndarray | None = None,
    references: Sequence[Reference] | np.ndarray | None = None,
    options: Sequence[SimulationOptions] | np.ndarray | None = None,
    controller_params: Sequence[Parameters] | np.ndarray | None = None,
    duration: float | None = None,
    record_every: int = 0,
    threads: int | None = None,
    chunk_size: int | None = None,
    progress: Callable[[int], None] | None = None,
    lanes: bool | None = None,
) -> BatchResult:
    """Run N closed loops of ``config`` with per-run overrides, in parallel.

    N is ``n_runs`` or the length of the first per-run argument given. ``params`` and
    ``controller_params`` are Parameters or packed vectors (the controller keeps the
    config's nominal model unless told otherwise); ``references`` share one kind.
    ``record_every`` > 0 keeps every n-th sample of each run. ``threads`` caps numba's
    threads (with 1, the calling thread runs the batch outside numba's threading layer,
    so that several batches can run at once from Python threads); runs are processed in
    chunks of ``chunk_size`` and ``progress(k)`` is called with the number of runs
    finished after each chunk.

    ``lanes`` chooses the loop: ``simulation.lanes`` (several runs side by side in SIMD
    lanes, about 3x faster) or one run after the other (``kernel.run_batch_kernel``). Both
    give bit for bit the same results. By default (None) the lanes are used where they
    apply (runs without noise, delay or rate estimator: ``lanes.lanes_apply``) and a chunk
    holds at least ``lanes.LANES`` runs; True raises a ValueError where they do not apply.
    """
    cfg = resolve_config(config, duration=duration)
    for name, value in (("params", params), ("initial_states", initial_states),
                        ("gains", gains), ("references", references), ("options", options),
                        ("controller_params", controller_params)):
        if value is not None and (isinstance(value, str) or np.ndim(value) == 0):
            raise ValueError(f"{name} must be one row or a sequence of rows, got "
                             f"{short_repr(value)}")
    given = [a for a in (params, initial_states, gains, references, options, controller_params)
             if a is not None]
    if n_runs is None:
        lengths = [len(a) for a in given if np.ndim(a) == 2 or not np.isscalar(a[0])]
        n_runs = lengths[0] if lengths else 1
    n = whole_number(n_runs, "n_runs")
    whole_number(record_every, "record_every", 0, MAX_STEPS)
    threads = thread_count(threads)
    if chunk_size is not None:
        whole_number(chunk_size, "chunk_size")
    if progress is not None and not callable(progress):
        raise ValueError(f"progress must be a callable (runs finished) or None, got "
                         f"{short_repr(progress)}")
    if lanes is not None and not isinstance(lanes, bool):
        raise ValueError(f"lanes must be True, False or None, got {short_repr(lanes)}")
    ctrl = cfg.controller
    p = _rows(cfg.params.to_vector() if params is None else params, n, VECTOR_SIZE, "params",
              Parameters.to_vector)
    p_ctrl = _rows(ctrl.params_vector() if controller_params is None else controller_params,
                   n, VECTOR_SIZE, "controller_params", Parameters.to_vector)
    for name, given_rows, rows in (("params", params, p), ("controller_params",
                                                           controller_params, p_ctrl)):
        if given_rows is not None:  # the rules of Parameters, on every row
            check_parameter_rows(rows, name)
    x0 = _rows(cfg.initial_state if initial_states is None else initial_states, n, 6,
               "initial_states")
    g = _rows(ctrl.gains_vector() if gains is None else gains, n, ctrl.gains_vector().size,
              "gains")
    if gains is not None:
        check_gain_rows(ctrl, g)
    if references is not None and not isinstance(references, np.ndarray):
        if not all(isinstance(r, Reference) for r in references):
            raise ValueError("references must be Reference objects or packed vectors, got "
                             f"{short_repr(references)}")
        kinds = {r.kind for r in references}
        if kinds != {cfg.reference.kind}:
            raise ValueError("all references of a batch must be of the config's kind")
    refs = _rows(cfg.reference.to_vector() if references is None else references, n, REF_SIZE,
                 "references", lambda ref: ref.to_vector())  # the subclass's method
    opts = _rows(cfg.options.to_vector() if options is None else options, n, L.N_OPTIONS,
                 "options", SimulationOptions.to_vector)
    cstate = np.array(np.broadcast_to(ctrl.initial_state(), (n, STATE_SIZE)), order="C")

    steps = cfg.n_steps
    n_rec = steps // record_every + 1 if record_every else 1
    # NaN rows where a run never got to (it failed before): not leftover memory
    record = np.full((n if record_every else 1, n_rec, L.N_SIGNALS), np.nan)
    metrics = np.full((n, L.N_METRICS), np.nan)
    x_final = np.empty((n, 6))
    status = np.zeros((n, 2), dtype=np.int64)
    chunk = chunk_size or n
    # by default, lanes where they apply and a chunk fills a group: a group of fewer runs
    # computes its empty lanes all the same (2 runs in lanes cost what 32 do)
    use_lanes = lanes_apply(opts) and min(chunk, n) >= LANES if lanes is None else bool(lanes)
    if use_lanes and not lanes_apply(opts):
        raise ValueError("lanes=True needs runs without noise (seed < 0), without an input "
                         "delay and with the exact rates ([estimator] kind = \"exact\")")
    shared = bool(np.all(refs == refs[0]))
    workers = threads or numba.get_num_threads()
    start = time.perf_counter()
    for lo in range(0, n, chunk):
        hi = min(n, lo + chunk)
        sl = slice(lo, hi)
        common = (x0[sl], p[sl], Law(ctrl.kind), g[sl], p_ctrl[sl], cstate[sl],
                  cfg.reference.kind, refs[sl])
        rest = ((cfg.dt, steps, cfg.substeps), record_every, opts[sl],
                record[sl] if record_every else record, metrics[sl], x_final[sl], status[sl])
        args = (*common, shared, *rest) if use_lanes else (*common, *rest)
        if workers == 1:  # outside the threading layer: batches may run side by side
            kernel = functools.partial(run_lanes, serial=True) if use_lanes else run_batch_serial
        else:
            kernel = run_lanes if use_lanes else run_batch_kernel
        _interruptible(kernel, args, workers)
        if progress is not None:
            progress(hi)
    wall = time.perf_counter() - start
    return BatchResult(cfg, metrics, x_final, status, record if record_every else None, wall)
