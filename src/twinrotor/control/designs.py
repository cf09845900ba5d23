"""The built-in controller designs, by name (``CONTROLLERS``), as used in config files."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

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


def _pair_nonneg(value: object, name: str) -> Pair:
    """Like ``_pair`` but zero is allowed (a gain switched off)."""
    try:
        seq = [float(v) for v in value]  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ValueError(f"{name!r} must be a pair of numbers, got {value!r}") from None
    if len(seq) != 2:
        raise ValueError(f"{name!r} must have 2 entries [pitch/main, yaw/tail], got {value!r}")
    if not all(np.isfinite(seq)) or min(seq) < 0.0:
        raise ValueError(f"{name!r} must be non-negative and finite, got {value!r}")
    return seq[0], seq[1]


def _flag(value: object, name: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name!r} must be true or false, got {value!r}")
    return bool(value)


@dataclass(frozen=True)
class PidController(ControllerDesign):
    """Decoupled PID per axis (``control.pid``): pitch -> u_m, yaw -> u_t.

    ``kp`` (V/rad), ``ki`` (V/(rad s)), ``kd`` (V s/rad) act on e = q* - q (derivative on
    the measured angle); ``tf`` (s) is the derivative filter time constant (0: use the
    measured rates); ``tt`` (s) the back-calculation anti-windup time constant;
    ``feedforward`` adds the nominal trim voltage at q* (``twinrotor.trim``).
    """

    kp: Pair = (2.0, 1.0)
    ki: Pair = (0.5, 0.2)
    kd: Pair = (4.0, 1.0)
    tf: Pair = (0.02, 0.02)
    tt: Pair = (0.5, 0.5)
    feedforward: bool = True
    kind = dispatch.PID
    name = "pid"

    def __post_init__(self) -> None:
        for gain in ("kp", "ki", "kd", "tf"):
            object.__setattr__(self, gain, _pair_nonneg(getattr(self, gain), gain))
        object.__setattr__(self, "tt", _pair(self.tt, "tt"))
        object.__setattr__(self, "feedforward", _flag(self.feedforward, "feedforward"))

    def gains_vector(self) -> np.ndarray:
        g = [*self.kp, *self.ki, *self.kd, *self.tf, *self.tt, float(self.feedforward)]
        return np.array(g, dtype=np.float64)


class LqrDesign(NamedTuple):
    """Result of the LQR design: gain K (2x8), Riccati solution S, closed-loop poles
    (eigenvalues of A_aug - B_aug K, 1/s), the linear plant and the weights used."""

    K: np.ndarray
    S: np.ndarray
    poles: np.ndarray
    plant: object  # control.StateSpace, full-state outputs
    Q: np.ndarray
    R: np.ndarray


@dataclass(frozen=True)
class LqrController(ControllerDesign):
    """LQR with integral action (``control.lqr``) designed at the trim ``design_point``.

    Weights by Bryson's rule, Q_ii = 1 / max_i^2: ``max_angle`` (rad), ``max_rate``
    (rad/s), ``max_omega`` (rad/s), ``max_integral`` (rad s) per [pitch/main, yaw/tail],
    and R_jj = 1 / ``max_voltage``_j^2 (V). The design runs once, in Python, on the
    linearization of ``params`` (``twinrotor.linearize``); python-control is needed then.
    """

    design_point: Pair = (0.4, 0.0)
    max_angle: Pair = (0.05, 0.05)
    max_rate: Pair = (0.5, 0.5)
    max_omega: Pair = (200.0, 200.0)
    max_integral: Pair = (0.05, 0.05)
    max_voltage: Pair = (1.0, 1.0)
    kind = dispatch.LQR
    name = "lqr"

    def __post_init__(self) -> None:
        try:
            point = tuple(float(v) for v in self.design_point)
        except (TypeError, ValueError):
            point = ()
        if len(point) != 2 or not all(np.isfinite(point)):
            raise ValueError(
                f"'design_point' must be a pair [psi, phi] in rad, got {self.design_point!r}"
            )
        object.__setattr__(self, "design_point", point)
        for name in ("max_angle", "max_rate", "max_omega", "max_integral", "max_voltage"):
            object.__setattr__(self, name, _pair(getattr(self, name), name))

    @cached_property
    def design(self) -> LqrDesign:
        """Linearize at the trim of ``design_point`` and solve the LQR problem."""
        from twinrotor.control.lqr import design_lqr
        from twinrotor.linearize import linearize

        plant = linearize(*self.design_point, self.params, outputs="full")
        scales = [*self.max_angle, *self.max_rate, *self.max_omega, *self.max_integral]
        Q = np.diag(1.0 / np.square(scales))
        R = np.diag(1.0 / np.square(self.max_voltage))
        K, S, poles = design_lqr(plant.A, plant.B, Q, R)
        return LqrDesign(K=K, S=S, poles=poles, plant=plant, Q=Q, R=R)

    def gains_vector(self) -> np.ndarray:
        return np.ascontiguousarray(self.design.K, dtype=np.float64).ravel()


@dataclass(frozen=True)
class CascadePlusController(CascadeController):
    """The paper's cascade plus integral action, anti-windup, omega_dot* feed-forward and
    rotor reaction-torque compensation (``control.cascade_plus``).

    ``ki_m`` = K_I^m (1/s^3, integral of e_q; Hurwitz iff kd_m * kp_m > ki_m per axis);
    ``feedforward`` adds omega_dot*; ``reaction`` = [pitch (k_gt term), yaw (k_gm term)]
    selects which reaction torques Eq. 61 compensates; ``integral_band`` (rad) is the
    error beyond which an axis stops integrating.
    """

    ki_m: Pair = (4.0, 0.5)
    feedforward: bool = True
    reaction: tuple[bool, bool] = (True, False)
    integral_band: Pair = (0.1, 0.1)
    kind = dispatch.CASCADE_PLUS
    name = "cascade-plus"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "ki_m", _pair_nonneg(self.ki_m, "ki_m"))
        object.__setattr__(self, "integral_band", _pair(self.integral_band, "integral_band"))
        object.__setattr__(self, "feedforward", _flag(self.feedforward, "feedforward"))
        try:
            flags = tuple(self.reaction)
        except TypeError:
            flags = ()
        if len(flags) != 2:
            raise ValueError(f"'reaction' must be a pair [pitch, yaw] of booleans, got {flags!r}")
        object.__setattr__(
            self, "reaction", (_flag(flags[0], "reaction[0]"), _flag(flags[1], "reaction[1]"))
        )
        for axis in range(2):
            if self.ki_m[axis] >= self.kd_m[axis] * self.kp_m[axis]:
                raise ValueError(
                    f"ki_m[{axis}] = {self.ki_m[axis]} must be below kd_m * kp_m = "
                    f"{self.kd_m[axis] * self.kp_m[axis]:.4g} for a Hurwitz error polynomial"
                )

    def gains_vector(self) -> np.ndarray:
        g = [*super().gains_vector(), *self.ki_m, float(self.feedforward),
             float(self.reaction[0]), float(self.reaction[1]), *self.integral_band]  # fmt: skip
        return np.array(g, dtype=np.float64)


@dataclass(frozen=True)
class ProgramController(ControllerDesign):
    """Plays a voltage schedule, no feedback (``control.program``): the identification
    experiments. ``schedule`` is (n_steps + 1, 2) [u_m, u_t] in V on the controller grid
    (``control.program.sample_program``); ``file`` is where it was read from."""

    file: str = ""
    schedule: np.ndarray = field(default_factory=lambda: np.zeros((1, 2)), compare=False,
                                 repr=False)
    kind = dispatch.PROGRAM
    name = "program"

    def __post_init__(self) -> None:
        sched = np.ascontiguousarray(self.schedule, dtype=np.float64)
        if sched.ndim != 2 or sched.shape[1] != 2 or not np.isfinite(sched).all():
            raise ValueError("a program's schedule must be finite [u_m, u_t] rows")
        object.__setattr__(self, "schedule", sched)

    def gains_vector(self) -> np.ndarray:
        return np.ascontiguousarray(self.schedule.T).ravel()

    def to_table(self) -> dict[str, object]:
        return {"kind": self.name, "file": self.file}


CONTROLLERS: dict[str, type[ControllerDesign]] = {
    CascadeController.name: CascadeController,
    PidController.name: PidController,
    LqrController.name: LqrController,
    CascadePlusController.name: CascadePlusController,
    ProgramController.name: ProgramController,
}
