"""The built-in controller designs, by name (``CONTROLLERS``), as used in config files."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Annotated, NamedTuple

import numpy as np

from twinrotor._schema import key
from twinrotor.control import dispatch
from twinrotor.control.base import ControllerDesign
from twinrotor.control.cascade_robust import MAX_SEGMENTS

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

    kp_e: Annotated[Pair, key("K_P^e, inner rotor-speed loop [main, tail] (Eq. 56)",
                              "1/s")] = (10.5, 6.2)
    kd_m: Annotated[Pair, key("K_D^m, outer loop [pitch, yaw] (Eq. 62)", "1/s")] = (8.2, 3.85)
    kp_m: Annotated[Pair, key("K_P^m, outer loop [pitch, yaw] (Eq. 62)", "1/s^2")] = (13.2,
                                                                                      2.205)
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


def _check_hurwitz(ki_m: Pair, kd_m: Pair, kp_m: Pair) -> None:
    """e''' + K_D e'' + K_P e' + K_I e = 0 is Hurwitz iff K_D K_P > K_I (per axis)."""
    for axis in range(2):
        if ki_m[axis] >= kd_m[axis] * kp_m[axis]:
            raise ValueError(
                f"ki_m[{axis}] = {ki_m[axis]} must be below kd_m * kp_m = "
                f"{kd_m[axis] * kp_m[axis]:.4g} for a Hurwitz error polynomial"
            )


def _flag(value: object, name: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name!r} must be true or false, got {value!r}")
    return bool(value)


def _flag_pair(value: object, name: str) -> tuple[bool, bool]:
    """A pair of booleans [pitch, yaw], or ValueError naming ``name``."""
    try:
        flags = tuple(value)  # type: ignore[arg-type]
    except TypeError:
        flags = ()
    if len(flags) != 2:
        raise ValueError(f"{name!r} must be a pair [pitch, yaw] of booleans, got {value!r}")
    return _flag(flags[0], f"{name}[0]"), _flag(flags[1], f"{name}[1]")


@dataclass(frozen=True)
class PidController(ControllerDesign):
    """Decoupled PID per axis (``control.pid``): pitch -> u_m, yaw -> u_t.

    ``kp`` (V/rad), ``ki`` (V/(rad s)), ``kd`` (V s/rad) act on e = q* - q (derivative on
    the measured angle); ``tf`` (s) is the derivative filter time constant (0: use the
    measured rates); ``tt`` (s) the back-calculation anti-windup time constant;
    ``feedforward`` adds the nominal trim voltage at q* (``twinrotor.trim``).
    """

    kp: Annotated[Pair, key("proportional gain [pitch, yaw]", "V/rad")] = (2.0, 1.0)
    ki: Annotated[Pair, key("integral gain [pitch, yaw]", "V/(rad s)")] = (0.5, 0.2)
    kd: Annotated[Pair, key("derivative gain [pitch, yaw]", "V s/rad")] = (4.0, 1.0)
    tf: Annotated[Pair, key("derivative filter time constant (0: measured rates)", "s")] = (
        0.02, 0.02)
    tt: Annotated[Pair, key("back-calculation anti-windup time constant", "s")] = (0.5, 0.5)
    feedforward: Annotated[bool, key("add the nominal trim voltage at q*")] = True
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

    design_point: Annotated[Pair, key("trim [psi, phi] the design linearizes at", "rad")] = (
        0.4, 0.0)
    max_angle: Annotated[Pair, key("Bryson scale of the angle errors", "rad")] = (0.05, 0.05)
    max_rate: Annotated[Pair, key("Bryson scale of the rate errors", "rad/s")] = (0.5, 0.5)
    max_omega: Annotated[Pair, key("Bryson scale of the rotor-speed deviations",
                                   "rad/s")] = (200.0, 200.0)
    max_integral: Annotated[Pair, key("Bryson scale of the error integrals", "rad s")] = (
        0.05, 0.05)
    max_voltage: Annotated[Pair, key("Bryson scale of the voltages", "V")] = (1.0, 1.0)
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

    ki_m: Annotated[Pair, key("K_I^m, integral of e_q [pitch, yaw]; below kd_m * kp_m",
                              "1/s^3")] = (4.0, 0.5)
    feedforward: Annotated[bool, key("add the omega_dot* feed-forward")] = True
    reaction: Annotated[tuple[bool, bool], key(
        "compensate the reaction torques [pitch: k_gt term, yaw: k_gm term]")] = (True, False)
    integral_band: Annotated[Pair, key("error beyond which an axis stops integrating",
                                       "rad")] = (0.1, 0.1)
    kind = dispatch.CASCADE_PLUS
    name = "cascade-plus"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "ki_m", _pair_nonneg(self.ki_m, "ki_m"))
        object.__setattr__(self, "integral_band", _pair(self.integral_band, "integral_band"))
        object.__setattr__(self, "feedforward", _flag(self.feedforward, "feedforward"))
        object.__setattr__(self, "reaction", _flag_pair(self.reaction, "reaction"))
        _check_hurwitz(self.ki_m, self.kd_m, self.kp_m)

    def gains_vector(self) -> np.ndarray:
        g = [*super().gains_vector(), *self.ki_m, float(self.feedforward),
             float(self.reaction[0]), float(self.reaction[1]), *self.integral_band]  # fmt: skip
        return np.array(g, dtype=np.float64)


def _positive(value: object, name: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name!r} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name!r} must be positive and finite, got {value!r}")
    return v


@dataclass(frozen=True)
class CascadeRobustController(CascadeController):
    """The paper's cascade plus disturbance observers on both loops (``control.cascade_robust``).

    ``observer_time`` (s): time constant of the lumped-torque observer per axis [pitch,
    yaw] (0: off); ``observer_ramp``: per axis, a second-order observer of the same time
    constant that also estimates the torque's rate (the module's torque observers);
    ``rotor_observer_time`` (s): the same for the rotor-speed observer [main, tail] (0: off);
    ``ki_m`` (1/s^3): integral of e_q (0: off; Hurwitz iff
    kd_m * kp_m > ki_m); ``aw_gain`` (V/rad): back-calculation gain of that integrator;
    ``torque_limit`` (N m), ``rotor_limit`` (rad/s^2), ``integral_limit`` (rad s): clamps
    of the estimates and integrals; ``feedforward``: omega_dot* along the reference;
    ``error_limit`` (rad): clamp of e_q under K_P^m (saturated PD); ``coulomb_band``
    (rad/s): smoothing of sgn(q_dot) in D (0: as printed); ``reaction_feedforward``: the
    rotor reaction torques of the feed-forward's omega_dot* in Eq. 61, each clamped to
    +-``reaction_limit`` (N m); ``reaction_zero`` (rad/s, 0: off) and ``zero_floor``: the
    outer loop and torque observers slowed by clamp(z / reaction_zero, zero_floor, 1), z
    the reaction-torque zero at the measured rotor speeds (the module's reaction-zero
    schedule and reaction feed-forward).
    ``horizon`` (s, 0: off) ... ``saturation_hold`` (s): the supervised receding horizon
    of the predictive stage, which takes over from ``supervise_after`` on where the law's
    error exceeds ``switch_error`` (rad) without saturated voltages, and hands back to the
    law for good beyond ``fallback_error`` (rad) (see ``control.horizon``); with ``fit_gravity``, it
    plans on the gravity torque fitted to the law's torque estimates (the gravity fit).
    """

    observer_time: Annotated[Pair, key("lumped-torque observer time constant [pitch, yaw] "
                                       "(0: off)", "s")] = (0.5, 0.2)
    observer_ramp: Annotated[tuple[bool, bool], key(
        "torque observer that also tracks the torque's rate [pitch, yaw] (a second-order "
        "observer: no lag behind a torque error that changes along the reference)")] = (
        False, False)
    rotor_observer_time: Annotated[Pair, key("rotor-speed observer time constant [main, tail] "
                                             "(0: off)", "s")] = (0.05, 0.05)
    ki_m: Annotated[Pair, key("K_I^m, integral of e_q (0: off); below kd_m * kp_m",
                              "1/s^3")] = (0.0, 0.0)
    aw_gain: Annotated[Pair, key("back-calculation gain of the integrator", "V/rad")] = (1.0,
                                                                                       1.0)
    torque_limit: Annotated[float, key("clamp of the torque estimates", "N m", gt=0)] = 1.0
    rotor_limit: Annotated[float, key("clamp of the rotor-acceleration estimates", "rad/s^2",
                                      gt=0)] = 2000.0
    integral_limit: Annotated[float, key("clamp of the error integrals", "rad s", gt=0)] = 0.5
    feedforward: Annotated[bool, key("add the omega_dot* feed-forward along the reference")] = (
        True)
    error_limit: Annotated[Pair, key("clamp of e_q under K_P^m (saturated PD)", "rad")] = (0.1,
                                                                                           0.2)
    coulomb_band: Annotated[float, key("smoothing of sgn(q_dot) in D (0: as printed)", "rad/s",
                                       ge=0)] = 0.0
    reaction_feedforward: Annotated[bool, key("add the rotor reaction torques of the "
                                              "feed-forward's omega_dot* to Eq. 61")] = True
    reaction_limit: Annotated[float, key("clamp of each reaction torque of that feed-forward",
                                         "N m", gt=0)] = 0.002
    reaction_zero: Annotated[float, key("slow the outer loops and torque observers by "
                                        "z / reaction_zero while the reaction-torque zero z is "
                                        "below it (0: off)", "rad/s", ge=0)] = 6.0
    zero_floor: Annotated[float, key("smallest slow-down factor of that schedule", gt=0,
                                     le=1)] = 0.4
    horizon: Annotated[float, key("receding horizon of the predictive stage (0: off)", "s",
                                  ge=0)] = 3.0
    segment: Annotated[float, key("length of one planned voltage pair, also the re-planning "
                                  "period", "s", gt=0)] = 0.05
    model_step: Annotated[float, key("RK4 step of the planning model", "s", gt=0)] = 0.01
    error_every: Annotated[int, key("model steps between the plan's error samples", ge=1)] = 2
    smooth_weight: Annotated[float, key("cost weight of each planned voltage change", "rad/V",
                                        ge=0)] = 0.03
    iterations: Annotated[int, key("Levenberg-Marquardt steps per re-plan", ge=1)] = 3
    offset_gain: Annotated[float, key("share of a segment's misprediction the acceleration "
                                      "offsets learn", gt=0, le=1)] = 0.2
    supervise_after: Annotated[float, key("time from which the supervisor may start the "
                                          "predictive stage", "s", ge=0)] = 15.0
    switch_error: Annotated[float, key("tracking error (either angle) that starts the "
                                       "predictive stage", "rad", gt=0)] = 0.003
    saturation_hold: Annotated[float, key("no start within this time after the law's voltage "
                                          "saturated", "s", ge=0)] = 1.0
    fallback_error: Annotated[float, key("tracking error that hands the plant back to the law "
                                         "for good", "rad", gt=0)] = 0.5
    fit_gravity: Annotated[bool, key("fit the gravity torque's two coefficients to the law's "
                                     "torque estimates and plan on the fitted model")] = True
    plan_latency: Annotated[float, key(
        "time a re-plan takes to arrive: the loop holds the last plan meanwhile (0: at "
        "once; on a real-time rig the plans are computed beside the loop, set it to "
        "their measured time so that a simulation predicts the rig)", "s", ge=0)] = 0.0
    kind = dispatch.CASCADE_ROBUST
    name = "cascade-robust"

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("observer_time", "rotor_observer_time", "ki_m"):
            object.__setattr__(self, name, _pair_nonneg(getattr(self, name), name))
        object.__setattr__(self, "aw_gain", _pair(self.aw_gain, "aw_gain"))
        object.__setattr__(self, "observer_ramp", _flag_pair(self.observer_ramp, "observer_ramp"))
        object.__setattr__(self, "error_limit", _pair(self.error_limit, "error_limit"))
        if not (np.isfinite(float(self.coulomb_band)) and float(self.coulomb_band) >= 0.0):
            raise ValueError(f"'coulomb_band' must be >= 0 and finite, got {self.coulomb_band!r}")
        object.__setattr__(self, "coulomb_band", float(self.coulomb_band))
        for name in ("torque_limit", "rotor_limit", "integral_limit", "reaction_limit"):
            object.__setattr__(self, name, _positive(getattr(self, name), name))
        object.__setattr__(self, "feedforward", _flag(self.feedforward, "feedforward"))
        object.__setattr__(self, "reaction_feedforward",
                           _flag(self.reaction_feedforward, "reaction_feedforward"))
        object.__setattr__(self, "fit_gravity", _flag(self.fit_gravity, "fit_gravity"))
        zero = float(self.reaction_zero)
        if not (np.isfinite(zero) and zero >= 0.0):
            raise ValueError(f"'reaction_zero' must be >= 0 and finite, got {self.reaction_zero!r}")
        floor = float(self.zero_floor)
        if not 0.0 < floor <= 1.0:
            raise ValueError(f"'zero_floor' must be in (0, 1], got {self.zero_floor!r}")
        object.__setattr__(self, "reaction_zero", zero)
        object.__setattr__(self, "zero_floor", floor)
        _check_hurwitz(self.ki_m, self.kd_m, self.kp_m)
        self._check_predictive()

    def _check_predictive(self) -> None:
        """The predictive stage's settings: finite, in range, and a plan that fits ``cstate``."""
        for name in ("horizon", "supervise_after", "saturation_hold", "smooth_weight",
                     "plan_latency"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name!r} must be >= 0 and finite, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        for name in ("segment", "model_step", "switch_error", "fallback_error"):
            object.__setattr__(self, name, _positive(getattr(self, name), name))
        for name in ("error_every", "iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"{name!r} must be a whole number >= 1, got {v!r}")
            object.__setattr__(self, name, int(v))
        gain = float(self.offset_gain)
        if not 0.0 < gain <= 1.0:
            raise ValueError(f"'offset_gain' must be in (0, 1], got {self.offset_gain!r}")
        object.__setattr__(self, "offset_gain", gain)
        if self.horizon == 0.0:
            return
        if self.plan_latency >= self.segment:
            raise ValueError(f"'plan_latency' must be shorter than 'segment' (a plan must "
                             f"arrive within its segment), got {self.plan_latency!r} >= "
                             f"{self.segment!r}")
        segments = self.horizon / self.segment
        if not np.isfinite(segments) or abs(segments - round(segments)) > 1e-9 * segments or not (
                1 <= round(segments) <= MAX_SEGMENTS):
            raise ValueError(
                f"'horizon' / 'segment' must be a whole number of segments from 1 to "
                f"{MAX_SEGMENTS}, got {self.horizon!r} / {self.segment!r} = {segments:.6g}")
        steps = self.segment / self.model_step
        if not np.isfinite(steps) or abs(steps - round(steps)) > 1e-9 * steps or round(steps) < 1:
            raise ValueError(
                f"'segment' / 'model_step' must be a whole number of model steps, got "
                f"{self.segment!r} / {self.model_step!r} = {steps:.6g}")

    def gains_vector(self) -> np.ndarray:
        g = [*super().gains_vector(), *self.observer_time, *self.rotor_observer_time,
             *self.ki_m, *self.aw_gain, self.torque_limit, self.rotor_limit,
             self.integral_limit, float(self.feedforward), *self.error_limit,
             self.coulomb_band, self.reaction_zero, self.zero_floor,
             float(self.reaction_feedforward), self.reaction_limit, self.horizon,
             self.segment, self.model_step, self.error_every, self.smooth_weight,
             self.iterations, self.offset_gain, self.supervise_after, self.switch_error,
             self.saturation_hold, self.fallback_error, float(self.fit_gravity),
             self.plan_latency, *(float(v) for v in self.observer_ramp)]  # fmt: skip
        return np.array(g, dtype=np.float64)


@dataclass(frozen=True)
class ProgramController(ControllerDesign):
    """Plays a voltage schedule, no feedback (``control.program``): the identification
    experiments. ``schedule`` is (n_steps + 1, 2) [u_m, u_t] in V on the controller grid
    (``control.program.sample_program``); ``file`` is where it was read from."""

    file: Annotated[str, key("voltage program, a CSV file with columns t, u_m, u_t (s, V), "
                             "relative to the config file; zero-order hold at dt")] = ""
    schedule: np.ndarray = field(default_factory=lambda: np.zeros((1, 2)), compare=False,
                                 repr=False, metadata={"key": False})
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


class _Registry(dict):
    """A dict whose missing key names the known ones."""

    def __missing__(self, name):
        raise KeyError(f"unknown controller {name!r} (known: {', '.join(self)})")


CONTROLLERS: dict[str, type[ControllerDesign]] = _Registry({
    CascadeController.name: CascadeController,
    PidController.name: PidController,
    LqrController.name: LqrController,
    CascadePlusController.name: CascadePlusController,
    CascadeRobustController.name: CascadeRobustController,
    ProgramController.name: ProgramController,
})
