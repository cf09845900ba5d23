"""``simulate``: one closed-loop run, compiled, returning a :class:`Result`."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twinrotor._checks import STATE_NAMES
from twinrotor.config import SimulationConfig, from_dict, load_config
from twinrotor.control.base import STATUS_MESSAGES, ControllerError
from twinrotor.metrics import metrics_from_record
from twinrotor.model.plant import rk4_step, saturate
from twinrotor.references import MAX_SINES, reference_on_grid
from twinrotor.simulation import layout as L
from twinrotor.simulation.kernel import run_kernel

__all__ = ["Result", "SimulationDiverged", "resolve_config", "simulate"]


class SimulationDiverged(RuntimeError):
    """The state stopped being finite (or left |x| < 1e9); the message says when and which."""


@dataclass
class Result:
    """A finished run: the record (one row per controller sample), metrics and config.

    ``result["psi"]`` is a column by name (see ``SIGNALS``); ``to_dataframe()`` gives
    them all as a pandas DataFrame.
    """

    config: SimulationConfig
    record: np.ndarray
    metrics: dict[str, float]
    final_state: np.ndarray
    wall_time: float
    jit_time: float = 0.0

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
    controller: Callable[[float, np.ndarray], np.ndarray] | None = None,
    record_every: int = 1,
) -> Result:
    """Simulate one closed-loop run; by default the paper's Section 4 scenario over 400 s.

    ``config`` is a :class:`SimulationConfig`, a TOML file or a dict of tables; the
    keywords override it. ``controller`` replaces the config's compiled controller by any
    sampled Python controller (see ``twinrotor.control.base``), run in a Python loop
    around the compiled plant step (about 100x slower). ``record_every`` keeps every
    n-th sample. Raises SimulationDiverged if the state blows up.
    """
    cfg = resolve_config(config, duration=duration, dt=dt, preset=preset)
    if controller is not None:
        return _simulate_python(cfg, controller)
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise ValueError(f"record_every must be an integer >= 1, got {record_every!r}")
    n = cfg.n_steps
    record = np.empty((n // record_every + 1, L.N_SIGNALS))
    metrics = np.empty(L.N_METRICS)
    x = np.array(cfg.initial_state, dtype=np.float64)
    ctrl = cfg.controller
    p, kind, gains = cfg.params.to_vector(), ctrl.kind, ctrl.gains_vector()
    p_ctrl = ctrl.params_vector()
    ref_kind, ref, opts = cfg.reference.kind, cfg.reference.to_vector(), cfg.options.to_vector()
    start = time.perf_counter()  # one step on copies: compiles or loads the kernel
    run_kernel(x.copy(), p, kind, gains, p_ctrl, ctrl.initial_state(), ref_kind, ref,
               cfg.dt, 1, cfg.substeps, 0, opts, record, np.empty(L.N_METRICS))
    jit = time.perf_counter() - start
    start = time.perf_counter()
    status, step = run_kernel(x, p, kind, gains, p_ctrl, ctrl.initial_state(),
                              ref_kind, ref, cfg.dt, n, cfg.substeps, record_every, opts,
                              record, metrics)
    wall = time.perf_counter() - start
    _raise_on_status(status, step, cfg.dt, x)
    metric_values = dict(zip(L.METRICS, metrics.tolist(), strict=True))
    return Result(cfg, record, metric_values, x, wall, jit)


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


def _simulate_python(cfg: SimulationConfig, controller: Callable) -> Result:
    """The same timing as the compiled loop, with a Python controller (no noise/delay)."""
    if cfg.options.random or cfg.options.delay_steps:
        raise ValueError("noise, random torques and delay need a compiled controller")
    if hasattr(controller, "reset"):
        controller.reset()
    p = cfg.params.to_vector()
    n, dt, h = cfg.n_steps, cfg.dt, cfg.dt / cfg.substeps
    x = np.array(cfg.initial_state, dtype=np.float64)
    record = np.full((n + 1, L.N_SIGNALS), np.nan)
    ref = np.empty(6)
    phasors = np.empty((2 * MAX_SINES, 4))
    work = np.empty((5, 6))
    ref_vec = cfg.reference.to_vector()
    tau = cfg.options.torque_psi, cfg.options.torque_phi
    start = time.perf_counter()
    for k in range(n + 1):
        t = k * dt
        reference_on_grid(cfg.reference.kind, k, dt, ref_vec, phasors, ref)
        u = np.asarray(controller(t, x.copy()), dtype=np.float64)
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise ValueError(f"controller returned {u!r} at t = {t:.6g} s; expected 2 finite volts")
        u_m = saturate(u[0], cfg.params.u_max)
        u_t = saturate(u[1], cfg.params.u_max)
        diag = getattr(controller, "diagnostics", np.full(4, np.nan))
        record[k] = (t, *x, *ref[:4], diag[0], diag[1], u_m, u_t, diag[2], diag[3])
        if k == n:
            break
        for _ in range(cfg.substeps):
            rk4_step(x, u_m, u_t, p, tau[0], tau[1], h, work)
        if not np.all(np.abs(x) < L.DIVERGENCE_LIMIT):
            _raise_on_status(L.STATUS_DIVERGED, k + 1, dt, x)
    wall = time.perf_counter() - start
    metrics = metrics_from_record(
        record, dt, cfg.options.settle_time, cfg.options.band, cfg.params.u_max
    )
    return Result(cfg, record, metrics, x, wall)
