"""A measured log laid over the page's plots, so a class compares the rig with the run.

A log is what ``twinrotor run`` writes (its folder, or the ``trajectory.csv`` in it), what
``twinrotor simulate`` writes, or any CSV or Parquet table with a column ``t`` (s) and
some of the plotted signals: ``psi, phi`` (rad), ``psi_ref, phi_ref`` (then the errors
are plotted too), ``u_m, u_t`` (V), ``omega_m, omega_t`` (rad/s). Columns it lacks are
left out of the plots. When it holds the angles, their references and the voltages on a
regular time grid, the metrics table gets a column for it, with the definitions of
``twinrotor.metrics`` (the same as a run's). Every problem is a one-line ValueError
naming the log; nothing here touches a widget.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twinrotor import Parameters
from twinrotor._checks import read_capped
from twinrotor.app.runs import CURVE_BUCKETS, minmax_decimate
from twinrotor.config import SimulationOptions
from twinrotor.metrics import metrics_from_record
from twinrotor.simulation.layout import SIGNALS

__all__ = ["MAX_LOG_BYTES", "MEASURED", "MeasuredLog", "read_measured"]

#: the plotted signals a log may hold (errors are made from an angle and its reference)
MEASURED = ("psi", "phi", "e_psi", "e_phi", "u_m", "u_t", "omega_m", "omega_t")
_READ = ("t", "psi", "phi", "psi_ref", "phi_ref", "u_m", "u_t", "omega_m", "omega_t")
_FOR_METRICS = ("psi", "phi", "psi_ref", "phi_ref", "u_m", "u_t")
MAX_LOG_BYTES = 512 * 2**20  # a 400 s run at 1 kHz with every column is about 90 MB
LOG_FILES = ("trajectory.csv", "trajectory.parquet")  # looked for in a folder, in order
_TOO_BIG = "the app reads logs up to that size (decimate it first)"


@dataclass(frozen=True)
class MeasuredLog:
    """A log as the plots show it: curves decimated like a run's (min-max per bucket)."""

    name: str
    curves: dict[str, np.ndarray]  # signal and "t_" + signal, for the signals it has
    duration: float  # s, its last t
    rows: int
    metrics: dict[str, float] | None  # None: the log lacks what the metrics need

    @property
    def signals(self) -> tuple[str, ...]:
        return tuple(name for name in MEASURED if name in self.curves)


def _log_file(path: Path) -> Path:
    if path.is_dir():
        for name in LOG_FILES:
            if (path / name).is_file():
                return path / name
        raise ValueError(f"log folder {str(path)!r} holds no {' or '.join(LOG_FILES)}")
    if not path.is_file():
        raise ValueError(f"log {str(path)!r} not found")
    return path


def _table(content: bytes, name: str):
    import pandas as pd

    try:
        if name.endswith(".parquet"):
            return pd.read_parquet(io.BytesIO(content))
        return pd.read_csv(io.BytesIO(content))
    except Exception as exc:  # pandas and pyarrow raise many kinds: one line names the log
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"log {name!r} cannot be read as a table: {reason}") from None


def _columns(frame, name: str) -> dict[str, np.ndarray]:
    import pandas as pd

    if "t" not in frame.columns:
        raise ValueError(f"log {name!r} has no column 't' (columns: "
                         f"{', '.join(map(str, frame.columns[:12]))})")  # fmt: skip
    out = {}
    for col in _READ:
        if col in frame.columns:
            try:
                out[col] = pd.to_numeric(frame[col]).to_numpy(np.float64)
            except (ValueError, TypeError):
                raise ValueError(f"log {name!r}: column {col!r} is not numeric") from None
    if not any(c in out for c in ("psi", "phi", "u_m", "u_t", "omega_m", "omega_t")):
        raise ValueError(f"log {name!r} has none of the plotted signals "
                         "(psi, phi, u_m, u_t, omega_m, omega_t)")  # fmt: skip
    t = out["t"]
    if t.size < 2:
        raise ValueError(f"log {name!r} has {t.size} rows; nothing to plot")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        bad = int(np.argmax(~np.isfinite(t) | np.append(False, np.diff(t) <= 0.0)))
        raise ValueError(f"log {name!r}: t does not increase at row {bad + 1} "
                         f"(t = {float(t[bad])!r})")
    return out


def _metrics(cols: dict[str, np.ndarray], settle_time: float, band: float,
             u_max: float) -> dict[str, float] | None:  # fmt: skip
    """The run metrics of the log, or None when it lacks a column they need, holds a NaN
    there, or is not on a regular grid (their sums are over samples times dt)."""
    if any(c not in cols or not np.all(np.isfinite(cols[c])) for c in _FOR_METRICS):
        return None
    t = cols["t"]
    dt = float(np.median(np.diff(t)))
    if np.max(np.abs(np.diff(t) - dt)) > 1e-6 * dt:
        return None
    record = np.full((t.size, len(SIGNALS)), np.nan)
    for i, signal in enumerate(SIGNALS):
        if signal in cols:
            record[:, i] = cols[signal]
    return metrics_from_record(record, dt, settle_time, band, u_max)


_DEFAULTS = SimulationOptions()


def read_measured(source: str | Path | bytes, name: str | None = None, *,
                  settle_time: float = _DEFAULTS.settle_time, band: float = _DEFAULTS.band,
                  u_max: float = Parameters.u_max) -> MeasuredLog:  # fmt: skip
    """Read a log: a path (a folder holding ``trajectory.csv``/``.parquet``, or the file)
    or the bytes of an uploaded file, then ``name`` is its file name (its ending says
    Parquet or CSV). ``settle_time``, ``band`` and ``u_max`` are the run's, for the
    metrics (see the module docstring)."""
    if isinstance(source, bytes | bytearray):
        label = name or "uploaded log"
        content = bytes(source)
        if len(content) > MAX_LOG_BYTES:
            raise ValueError(f"log {label!r} holds more than {MAX_LOG_BYTES // 2**20} MB: "
                             f"{_TOO_BIG}")
    else:
        path = _log_file(Path(source))
        label = name or str(path)
        content = read_capped(path, "log", MAX_LOG_BYTES, _TOO_BIG)
    cols = _columns(_table(content, label), label)
    for axis in ("psi", "phi"):
        if axis in cols and f"{axis}_ref" in cols:
            cols[f"e_{axis}"] = cols[f"{axis}_ref"] - cols[axis]
    curves: dict[str, np.ndarray] = {}  # a NaN (a sample the rig missed) is a gap
    for signal in MEASURED:
        if signal in cols:
            curves["t_" + signal], curves[signal] = minmax_decimate(cols["t"], cols[signal],
                                                                    CURVE_BUCKETS)
    return MeasuredLog(label, curves, float(cols["t"][-1]), int(cols["t"].size),
                       _metrics(cols, settle_time, band, u_max))
