"""``simulate``: one closed-loop run, compiled, returning a :class:`Result`."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twinrotor._checks import STATE_NAMES
from twinrotor.config import SimulationConfig, from_dict, load_config
from twinrotor.control.base import STATUS_MESSAGES, ControllerDesign, ControllerError
from twinrotor.control.designs import CONTROLLERS
from twinrotor.simulation import layout as L
from twinrotor.simulation.kernel import run_kernel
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

__all__ = ["MAX_RECORD_ROWS", "Result", "SimulationDiverged", "kernel_inputs", "resolve_config",
           "simulate"]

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
    config: SimulationConfig | str | Path | dict[str, Any] | None = None,
    *,
    duration: float | None = None,
    dt: float | None = None,
    preset: str | None = None,
) -> SimulationConfig:
    """A validated config from an object, a TOML path or a dict, with keyword overrides."""
    if config is None:
        config = SimulationConfig()
    elif isinstance(config, str | Path):
        config = load_config(config)
    elif isinstance(config, dict):
        config = from_dict(config)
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
    rows as without it, and no warning. Shorter runs without ``record_file`` are done as
    before, in one call, the whole record in memory. A Python controller's run keeps
    every sample in memory (it is about 100x slower: long runs are for compiled ones).
    """
    cfg = resolve_config(config, duration=duration, dt=dt, preset=preset)
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise ValueError(f"record_every must be an integer >= 1, got {record_every!r}")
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
    n = cfg.n_steps
    if record_file is not None or n // record_every + 1 > MAX_RECORD_ROWS:
        from twinrotor.simulation.stream import simulate_long

        return simulate_long(cfg, record_every, record_file, MAX_RECORD_ROWS)
    record = np.empty((n // record_every + 1, L.N_SIGNALS))
    metrics = np.empty(L.N_METRICS)
    x = np.array(cfg.initial_state, dtype=np.float64)
    p, ctrl, reference, opts = kernel_inputs(cfg)
    start = time.perf_counter()  # one step on copies: compiles or loads the kernel
    run_kernel(x.copy(), p, (*ctrl[:3], ctrl[3].copy()), reference, (cfg.dt, 1, cfg.substeps), opts,
               (0, record, np.empty(L.N_METRICS)))
    jit = time.perf_counter() - start
    start = time.perf_counter()
    status, step = run_kernel(x, p, ctrl, reference, (cfg.dt, n, cfg.substeps), opts,
                              (record_every, record, metrics))
    wall = time.perf_counter() - start
    _raise_on_status(status, step, cfg.dt, x)
    metric_values = dict(zip(L.METRICS, metrics.tolist(), strict=True))
    return Result(cfg, record, metric_values, x, wall, jit, record_every=record_every)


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
    controller = (ctrl.kind, ctrl.gains_vector(), ctrl.params_vector(), ctrl.initial_state())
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
