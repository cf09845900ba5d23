"""Tracking and effort metrics from a recorded trajectory (NumPy).

The compiled loop accumulates the same metrics online (``simulation.kernel``), which is
what batches use; this module computes them from a full-rate record, for runs driven
by a Python controller and as an independent check of the kernel's accumulators.
Definitions (per axis a in {psi, phi}, e = q - q*, samples k = 0..n-1 at t_k = k dt):

* ``rms``, ``max``: over the whole run; ``rms_settled``, ``max_settled``: over t >= settle;
* ``iae`` = sum |e| dt, ``ise`` = sum e^2 dt;
* ``t_enter``: first t with |e| < band; ``t_settle``: time from which |e| stays < band
  (0 if it never leaves, NaN if it is outside at the end);
* per input: ``peak`` |u|, ``rms``, ``sat_fraction`` (share of samples with the command at
  or beyond u_max), ``energy`` = sum u^2 dt.
"""

from __future__ import annotations

import numpy as np

from twinrotor.simulation.layout import METRICS, SIGNALS

__all__ = ["metrics_from_record"]


def metrics_from_record(
    record: np.ndarray, dt: float, settle_time: float, band: float, u_max: float
) -> dict[str, float]:
    """Metrics of :data:`~twinrotor.simulation.layout.METRICS` from a full-rate record."""
    col = {name: i for i, name in enumerate(SIGNALS)}
    rows = record[:-1]  # the last row is the final state, after the last hold interval
    t = rows[:, col["t"]]
    n = rows.shape[0]
    out: dict[str, float] = {}
    for axis in ("psi", "phi"):
        e = np.abs(rows[:, col[axis]] - rows[:, col[f"{axis}_ref"]])
        settled = e[t >= settle_time]
        inside = np.flatnonzero(e < band)
        outside = np.flatnonzero(e >= band)
        if outside.size == 0:
            t_settle = 0.0
        elif outside[-1] >= n - 1:
            t_settle = float("nan")
        else:
            t_settle = (outside[-1] + 1) * dt
        out |= {
            f"e_{axis}_rms": float(np.sqrt(np.mean(e**2))),
            f"e_{axis}_max": float(e.max()),
            f"e_{axis}_rms_settled": (
                float(np.sqrt(np.mean(settled**2))) if settled.size else np.nan
            ),
            f"e_{axis}_max_settled": float(settled.max()) if settled.size else np.nan,
            f"e_{axis}_iae": float(e.sum() * dt),
            f"e_{axis}_ise": float((e**2).sum() * dt),
            f"e_{axis}_t_enter": float(t[inside[0]]) if inside.size else np.nan,
            f"e_{axis}_t_settle": t_settle,
        }
    for u_name in ("u_m", "u_t"):
        u = rows[:, col[u_name]]
        out |= {
            f"{u_name}_peak": float(np.abs(u).max()),
            f"{u_name}_rms": float(np.sqrt(np.mean(u**2))),
            f"{u_name}_sat_fraction": float(np.mean(np.abs(u) >= u_max)),
            f"{u_name}_energy": float((u**2).sum() * dt),
        }
    return {name: out[name] for name in METRICS}
