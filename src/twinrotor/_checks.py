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


#: the most controller periods a run may take: its steps are counted in int64 and a run
#: of 1e12 periods (32 years of simulated time at 1 ms) already computes for days
MAX_STEPS = 10**12
#: the most controller periods an input delay may span: its delay line holds one
#: (u_m, u_t) pair (16 bytes) a period, per run (2**20: 16 MB, 1049 s at 1 ms)
MAX_DELAY_STEPS = 2**20
#: the most bytes a configuration file may hold (a TOML config is a few KB)
MAX_CONFIG_BYTES = 16 * 2**20


def whole_number(value: object, name: str, minimum: int = 1,
                 maximum: int | None = None) -> int:
    """``value`` as an int in [minimum, maximum], or a ValueError naming ``name``."""
    ok = not isinstance(value, bool) and isinstance(value, int | np.integer)
    if ok and value >= minimum and (maximum is None or value <= maximum):
        return int(value)
    bound = f">= {minimum}" if maximum is None else f"from {minimum} to {maximum:,}"
    raise ValueError(f"{name} must be an integer {bound}, got {short_repr(value)}")


def periods(span: float, dt: float, what: str, most: int = MAX_STEPS,
            of: str = "a run may take") -> float:
    """``span / dt`` (s / s), checked to be at most ``most`` periods (ValueError naming
    ``what``, the span, dt and the count, before anything of that size is allocated)."""
    count = span / dt
    if not count <= most:  # NaN and inf included
        size = (f"is {count:.3g} periods of dt = {dt!r} s" if count < float("inf")
                else f"holds more periods of dt = {dt!r} s than a float can count")
        raise ValueError(f"{what} = {span!r} s {size}, more than the {most:.3g} {of}")
    return count


def thread_count(threads: object) -> int | None:
    """``threads`` (numba threads of a batch or study) checked: None or 1..NUMBA_NUM_THREADS."""
    import numba

    most = numba.config.NUMBA_NUM_THREADS
    if threads is None:
        return None
    if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or not (
            1 <= threads <= most):
        raise ValueError(f"threads = {short_repr(threads)}: this machine runs 1 to {most} numba "
                         f"threads (NUMBA_NUM_THREADS = {most})")
    return int(threads)


def read_capped(path, what: str, limit: int = MAX_CONFIG_BYTES,
                why: str = "not a configuration (a TOML config is a few KB)") -> bytes:
    """The bytes of ``path``, refusing (ValueError naming the file, then ``why``) one that
    holds more than ``limit``: a huge file, or a device like /dev/zero that never ends.
    Read errors (missing file, a folder) are raised as the OSError they are."""
    with open(path, "rb") as fh:
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise ValueError(f"{what} {str(path)!r} holds more than {limit // 2**20} MB: {why}")
    return data


def short_repr(value: object, most: int = 60) -> str:
    """``repr(value)`` on one line, cut to ``most`` characters."""
    text = " ".join(repr(value).split())
    return text if len(text) <= most else text[:most - 3] + "..."
