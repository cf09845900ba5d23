"""Input checks shared by the public wrappers: clear errors that name the offender."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

STATE_NAMES = ("psi", "phi", "dpsi", "dphi", "omega_m", "omega_t")
VOLTAGE_NAMES = ("u_m", "u_t")


def as_vector(value: object, names: Sequence[str], what: str) -> np.ndarray:
    """``value`` as a finite float64 vector with one entry per name, or a ValueError."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be numeric, got {value!r}") from None
    if arr.ndim != 1 or arr.shape[0] != len(names):
        raise ValueError(
            f"{what} must have {len(names)} entries [{', '.join(names)}], "
            f"got shape {arr.shape}"
        )
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{what}[{i}] ({names[i]}) must be finite, got {arr[i]!r}")
    return np.ascontiguousarray(arr)


def positive_number(value: object, name: str) -> float:
    """``value`` as a positive finite float, or a ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return value
