"""The ``program`` kind: play a voltage schedule, no feedback (identification experiments).

The gains vector is the schedule sampled on the controller grid, [u_m(t_0..t_n),
u_t(t_0..t_n)] (``ProgramController.gains_vector``): at t_k = k dt the law returns
sample k, which the loop holds over the period (zero-order hold). Past the last sample
the last value is held (the config loader refuses a file that does not cover the run).
"""

from __future__ import annotations

import numpy as np

from twinrotor.model.jit import leaf_kernel


@leaf_kernel
def program_law(t: float, gains, dt: float, diag):
    """(u_m, u_t, status 0) of the schedule packed in ``gains`` at time t."""
    n = gains.shape[0] // 2
    k = int(t / dt + 0.5)
    if k > n - 1:
        k = n - 1
    if k < 0:
        k = 0
    return gains[k], gains[n + k], 0


def sample_program(t, u_m, u_t, dt: float, duration: float, source: str = "program"):
    """The schedule (t, u_m, u_t) on the controller grid t_k = k dt, k = 0..duration/dt,
    with a zero-order hold: sample k is the last row at or before t_k. Returns an
    (n_steps + 1, 2) array; errors name the offending value."""
    t = np.asarray(t, dtype=np.float64)
    u = np.column_stack([np.asarray(u_m, dtype=np.float64), np.asarray(u_t, dtype=np.float64)])
    if t.size == 0:
        raise ValueError(f"{source}: the program has no rows")
    bad = ~np.isfinite(np.column_stack([t, u])).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{source}: row {i + 1} has a non-finite value (t = {float(t[i])!r}, "
                         f"u_m = {float(u[i, 0])!r}, u_t = {float(u[i, 1])!r})")
    steps = np.diff(t)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0))
        raise ValueError(f"{source}: time must increase, but row {i + 2} has "
                         f"t = {float(t[i + 1])!r} after t = {float(t[i])!r}")
    n_steps = round(duration / dt)
    tol = 1e-9 * max(1.0, duration)
    if t[0] > tol:
        raise ValueError(f"{source}: the program starts at t = {float(t[0])!r} s, not at 0")
    if t[-1] < (n_steps - 1) * dt - tol:
        raise ValueError(f"{source}: the program ends at t = {float(t[-1])!r} s, before the "
                         f"run's last period starts at {(n_steps - 1) * dt!r} s "
                         f"(duration {duration!r} s)")
    grid = np.arange(n_steps + 1) * dt
    index = np.searchsorted(t, grid + tol, side="right") - 1
    return np.ascontiguousarray(u[np.clip(index, 0, t.size - 1)])


def read_program(path, dt: float, duration: float):
    """Read a program CSV (columns t, u_m, u_t, header line) and sample it (``sample_program``)."""
    from pathlib import Path

    import pandas as pd

    path = Path(path)
    try:
        frame = pd.read_csv(path)
    except FileNotFoundError:
        raise ValueError(f"program file {str(path)!r} not found") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"program file {str(path)!r} is not a CSV table: {exc}") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    missing = [c for c in ("t", "u_m", "u_t") if c not in frame.columns]
    if missing:
        raise ValueError(f"program file {str(path)!r} has no column {missing[0]!r} "
                         f"(needs t, u_m, u_t; has {', '.join(frame.columns)})")
    try:
        cols = [pd.to_numeric(frame[c]).to_numpy(np.float64) for c in ("t", "u_m", "u_t")]
    except (ValueError, TypeError) as exc:
        raise ValueError(f"program file {str(path)!r}: {exc}") from None
    return sample_program(*cols, dt, duration, source=f"program file {str(path)!r}")
