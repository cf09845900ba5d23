"""The built-in controller designs, by name (``CONTROLLERS``), as used in config files."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twinrotor.control import dispatch
from twinrotor.control.base import ControllerDesign

Pair = tuple[float, float]


def _pair(value: object, name: str) -> Pair:
    try:
        seq = [float(v) for v in value]  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ValueError(f"gain {name!r} must be a pair of numbers, got {value!r}") from None
    if len(seq) != 2:
        raise ValueError(f"gain {name!r} must have 2 entries [pitch/main, yaw/tail], got {value!r}")
    if not all(np.isfinite(seq)) or min(seq) <= 0.0:
        raise ValueError(f"gain {name!r} must be positive and finite, got {value!r}")
    return seq[0], seq[1]


@dataclass(frozen=True)
class CascadeController(ControllerDesign):
    """The paper's cascade (Eqs. 55-64) with the gains of Eqs. 69-70 by default.

    ``kp_e`` = K_P^e (1/s, inner loop); ``kd_m`` = K_D^m (1/s), ``kp_m`` = K_P^m (1/s^2).
    """

    kp_e: Pair = (10.5, 6.2)
    kd_m: Pair = (8.2, 3.85)
    kp_m: Pair = (13.2, 2.205)
    kind = dispatch.CASCADE
    name = "cascade"

    def __post_init__(self) -> None:
        for gain in ("kp_e", "kd_m", "kp_m"):
            object.__setattr__(self, gain, _pair(getattr(self, gain), gain))

    def gains_vector(self) -> np.ndarray:
        return np.array([*self.kp_e, *self.kd_m, *self.kp_m], dtype=np.float64)


CONTROLLERS: dict[str, type[ControllerDesign]] = {
    CascadeController.name: CascadeController,
}
