"""Reading a rig's log: the columns a rig measures, its time grid, the experiment's metadata.

A log is a trajectory file as ``twinrotor simulate`` writes it (CSV or Parquet). The
required columns are ``t, psi, phi, omega_m, omega_t, u_m, u_t`` (rates are never needed:
a rig measures angles, not rates). The metadata (dt, lock) comes from the
``config.toml`` next to the log or from the experiment's name; every problem is a
one-line ValueError naming the file.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twinrotor.identify.experiments import EXPERIMENTS, Experiment

__all__ = ["REQUIRED", "Log", "read_log"]

REQUIRED = ("t", "psi", "phi", "omega_m", "omega_t", "u_m", "u_t")


@dataclass
class Log:
    """One experiment's log: samples on a regular grid t_k = k dt, and its metadata."""

    path: str
    data: dict[str, np.ndarray]
    dt: float
    lock: str
    substeps: int
    experiment: Experiment

    @property
    def n_steps(self) -> int:
        return self.data["t"].size - 1

    @property
    def duration(self) -> float:
        return self.n_steps * self.dt


def _read_table(path: Path) -> dict[str, np.ndarray]:
    import pandas as pd

    if not path.is_file():
        raise ValueError(f"log {str(path)!r} not found")
    try:
        frame = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
    except Exception as exc:
        raise ValueError(f"log {str(path)!r} cannot be read: {exc}".splitlines()[0]) from None
    missing = [c for c in REQUIRED if c not in frame.columns]
    if missing:
        raise ValueError(f"log {str(path)!r} has no column {missing[0]!r} "
                         f"(required: {', '.join(REQUIRED)})")
    out = {}
    for c in REQUIRED:
        try:
            out[c] = pd.to_numeric(frame[c]).to_numpy(np.float64)
        except (ValueError, TypeError):
            raise ValueError(f"log {str(path)!r}: column {c!r} is not numeric") from None
    return out


def _metadata(path: Path) -> dict:
    cfg = path.parent / "config.toml"
    if not cfg.is_file():
        return {}
    try:
        with cfg.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{cfg}: not valid TOML: {exc}") from None
    sim, model = data.get("simulation", {}), data.get("model", {})
    kind = data.get("controller", {}).get("kind")
    return {k: v for k, v in (("dt", sim.get("dt")), ("lock", model.get("lock")),
                              ("substeps", sim.get("substeps")), ("controller", kind))
            if v is not None}


def _infer_experiment(lock: str, data: dict[str, np.ndarray], path: Path,
                      controller: str | None) -> Experiment:
    powered = bool(np.any(data["u_m"] != 0.0) or np.any(data["u_t"] != 0.0))
    name = {"both": "rotors", "psi": "yaw"}.get(lock)
    if lock == "phi":
        name = "pitch-thrust" if powered else "pitch-swing"
    if lock == "none" and controller is not None:  # open loop: the program; else closed
        name = "yaw-free" if controller == "program" else "coupled"
    if name is None:
        raise ValueError(f"log {str(path)!r}: cannot tell its experiment from lock = {lock!r}; "
                         f"pass --experiment ({', '.join(EXPERIMENTS)})")
    return EXPERIMENTS[name]


def read_log(path: str | Path, experiment: str | None = None) -> Log:
    """Read and check one log (see the module docstring)."""
    path = Path(path)
    data = _read_table(path)
    n = data["t"].size
    if n < 10:
        raise ValueError(f"log {str(path)!r} has {n} rows; too short to identify anything")
    bad = ~np.all(np.isfinite(np.column_stack([data[c] for c in REQUIRED])), axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        cols = [c for c in REQUIRED if not np.isfinite(data[c][i])]
        raise ValueError(f"log {str(path)!r}: {int(bad.sum())} rows with NaN or inf, the first "
                         f"at row {i + 1} (t = {data['t'][i]!r}, column {cols[0]!r})")
    t = data["t"]
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        i = int(np.argmax(steps <= 0.0))
        raise ValueError(f"log {str(path)!r}: time does not increase at row {i + 2} "
                         f"(t = {float(t[i + 1])!r} after {float(t[i])!r})")
    meta = _metadata(path)
    dt = float(meta.get("dt", np.median(steps)))
    grid = t[0] + dt * np.arange(n)
    off = np.abs(t - grid) > 1e-6 * dt + 1e-9 * np.abs(t)
    if off.any():
        i = int(np.argmax(off))
        raise ValueError(f"log {str(path)!r}: irregular time grid: row {i + 1} has t = "
                         f"{float(t[i])!r}, expected {float(grid[i])!r} (dt = {dt!r} s)")
    if t[0] != 0.0:
        raise ValueError(f"log {str(path)!r}: time starts at {float(t[0])!r} s, not at 0")
    if experiment is not None and experiment not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {experiment!r} (known: {', '.join(EXPERIMENTS)})")
    exp = EXPERIMENTS[experiment] if experiment else None
    lock = meta.get("lock", exp.lock if exp else None)
    if lock is None:
        raise ValueError(f"log {str(path)!r}: no config.toml beside it says the lock; "
                         f"pass --experiment ({', '.join(EXPERIMENTS)})")
    exp = exp or _infer_experiment(lock, data, path, meta.get("controller"))
    if lock != exp.lock:
        raise ValueError(f"log {str(path)!r} was recorded with lock = {lock!r}, but the "
                         f"{exp.name!r} experiment needs lock = {exp.lock!r}")
    constant = all(np.all(data[u] == data[u][0]) for u in ("u_m", "u_t"))
    moves = max(np.ptp(data[c]) for c in exp.channels)
    if constant and (exp.name != "pitch-swing" or moves < 0.01):
        raise ValueError(f"log {str(path)!r} has no excitation: the voltages are constant "
                         f"(u_m = {data['u_m'][0]!r} V, u_t = {data['u_t'][0]!r} V)"
                         + (" and the beam does not swing" if exp.name == "pitch-swing" else ""))
    return Log(str(path), data, dt, lock, int(meta.get("substeps", 1)), exp)
