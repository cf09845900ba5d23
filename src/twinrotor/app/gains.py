"""The controllers' tunable fields, read from ``CONTROLLERS`` and the design dataclasses.

Nothing here names a controller: every design of ``twinrotor.control.designs.CONTROLLERS``
is listed with the fields of its dataclass, and the paper's values are the dataclass
defaults. :data:`GAIN_TABLE` only adds what a dataclass does not say (label, unit, the
range a slider spans and a typed value must lie in); a field missing from it gets
:func:`fallback_spec`, so a controller added later shows up with usable sliders.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from twinrotor.config_tables import key_properties
from twinrotor.control import cascade_robust_stages as stages
from twinrotor.control.designs import CONTROLLERS

__all__ = ["FLAG_LABELS", "GAIN_TABLE", "Field", "GainSpec", "controller_fields", "fallback_spec",
           "feedback_controllers"]


def feedback_controllers() -> list[str]:
    """The controllers a student can tune: every registered design but the open-loop
    voltage ``program`` (identification experiments), which has no gains."""
    return [name for name in CONTROLLERS if name != "program"]


@dataclass(frozen=True)
class GainSpec:
    """How one gain is shown: ``label`` (symbol), ``unit``, and the allowed [lo, hi]."""

    label: str
    unit: str
    lo: float
    hi: float
    components: tuple[str, str] = ("pitch", "yaw")


GAIN_TABLE: dict[str, GainSpec] = {
    # the paper's cascade (Eqs. 55-64) and cascade-plus
    "kp_e": GainSpec("K_P^e", "1/s", 0.1, 60.0),
    "kd_m": GainSpec("K_D^m", "1/s", 0.1, 40.0),
    "kp_m": GainSpec("K_P^m", "1/s²", 0.05, 60.0),
    "ki_m": GainSpec("K_I^m", "1/s³", 0.0, 40.0),
    "integral_band": GainSpec("integral band", "rad", 0.005, 1.0),
    # PID
    "kp": GainSpec("K_P", "V/rad", 0.0, 30.0),
    "ki": GainSpec("K_I", "V/(rad s)", 0.0, 20.0),
    "kd": GainSpec("K_D", "V s/rad", 0.0, 30.0),
    "tf": GainSpec("T_f", "s", 0.0, 0.5),
    "tt": GainSpec("T_t", "s", 0.01, 10.0),
    # LQR (Bryson's rule)
    "design_point": GainSpec("design point", "rad", -1.0, 1.2, ("ψ", "φ")),
    "max_angle": GainSpec("max angle", "rad", 0.001, 1.0),
    "max_rate": GainSpec("max rate", "rad/s", 0.01, 10.0),
    "max_omega": GainSpec("max ω", "rad/s", 1.0, 1000.0),
    "max_integral": GainSpec("max ∫e", "rad s", 0.001, 1.0),
    "max_voltage": GainSpec("max voltage", "V", 0.01, 10.0),
    # cascade-robust's stages (``twinrotor.control.cascade_robust``); "" is dimensionless
    "observer_time": GainSpec("torque observer time const.", "s", 0.0, 5.0),
    "torque_limit": GainSpec("torque estimate clamp", "N m", 0.001, 5.0),
    "rotor_observer_time": GainSpec("rotor observer time const.", "s", 0.0, 1.0,
                                    ("main", "tail")),
    "rotor_limit": GainSpec("rotor accel. estimate clamp", "rad/s²", 1.0, 10000.0),
    "error_limit": GainSpec("error clamp under K_P^m", "rad", 0.001, 1.0),
    "aw_gain": GainSpec("anti-windup gain", "V/rad", 0.0, 20.0),
    "integral_limit": GainSpec("error integral clamp", "rad s", 0.001, 5.0),
    "coulomb_band": GainSpec("Coulomb smoothing band", "rad/s", 0.0, 1.0),
    "reaction_limit": GainSpec("reaction torque clamp", "N m", 0.0001, 0.05),
    "reaction_zero": GainSpec("reaction-zero threshold", "rad/s", 0.0, 50.0),
    "zero_floor": GainSpec("smallest slow-down factor", "", 0.01, 1.0),
    "horizon": GainSpec("prediction horizon", "s", 0.0, 10.0),
    "segment": GainSpec("segment (re-plan period)", "s", 0.005, 0.5),
    "model_step": GainSpec("planning step", "s", 0.0005, 0.05),
    "error_every": GainSpec("steps per error sample", "", 1.0, 50.0),
    "smooth_weight": GainSpec("voltage change weight", "rad/V", 0.0, 1.0),
    "iterations": GainSpec("LM steps per re-plan", "", 1.0, 20.0),
    "offset_gain": GainSpec("offset learning share", "", 0.01, 1.0),
    "supervise_after": GainSpec("start allowed after", "s", 0.0, 400.0),
    "switch_error": GainSpec("start error", "rad", 0.0001, 0.1),
    "saturation_hold": GainSpec("hold after saturation", "s", 0.0, 10.0),
    "fallback_error": GainSpec("hand-back error", "rad", 0.01, 2.0),
}

#: human labels of the on/off settings (a flag missing here is shown by its name)
FLAG_LABELS: dict[str, str] = {
    "feedforward": "ω̇* feed-forward along the reference",
    "reaction_feedforward": "reaction torques of the feed-forward (Eq. 61)",
    "fit_gravity": "fit the gravity torque and plan on the fitted model",
    "observer_ramp": "second-order torque observer (tracks the torque's rate)",
}


def fallback_spec(name: str, default: float, unit: str = "",
                  components: tuple[str, ...] = ("pitch", "yaw")) -> GainSpec:
    """A field the table does not know: [0, 4 x paper value] (or [0, 1]), with the unit its
    declaration gives (``twinrotor.config_tables``), if any."""
    hi = max(4.0 * abs(float(default)), 1.0)
    lo = 0.0 if default >= 0 else -hi
    return GainSpec(name, unit or "unit not declared", lo, hi, components)


@dataclass(frozen=True)
class Field:
    """One tunable field of a design: a pair of numbers or of booleans, or one boolean."""

    name: str
    kind: str  # "pair", "scalar", "flag" or "flags"
    default: Any
    spec: GainSpec | None = None
    integer: bool = False  # declared as an integer: set and sent as one
    group: str = ""  # the stage of the config the setting belongs to ("" for the top)


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise ValueError(f"field {f.name!r} has no default")


def controller_fields(kind: str) -> list[Field]:
    """The tunable fields of ``CONTROLLERS[kind]`` in dataclass order, with their specs.

    Fields of another type than a number pair or booleans are left out (they keep their
    defaults); ``params`` is the controller's model, set elsewhere. A field declared as an
    integer is marked ``integer`` (the loader refuses 4.0 for it); ``group`` is the config
    sub-table a staged design (cascade-robust) writes it under.
    """
    design = CONTROLLERS[kind]
    props = key_properties(design)
    units = {name: prop.get("unit", "") for name, prop in props.items()}
    groups = stages.STAGE_OF if kind == stages.KIND else {}
    out = []
    for f in dataclasses.fields(design):
        if not f.init or f.name == "params":
            continue
        value = _default(f)
        unit = units.get(f.name, "")
        if isinstance(value, bool):
            out.append(Field(f.name, "flag", value))
        elif isinstance(value, tuple) and len(value) == 2 and all(
            isinstance(v, bool) for v in value
        ):
            out.append(Field(f.name, "flags", value))
        elif isinstance(value, tuple) and len(value) == 2 and all(
            isinstance(v, int | float) for v in value
        ):
            spec = GAIN_TABLE.get(f.name) or fallback_spec(f.name, max(value, key=abs), unit)
            out.append(Field(f.name, "pair", tuple(float(v) for v in value), spec))
        elif isinstance(value, int | float):
            spec = fallback_spec(f.name, value, unit, ("",))
            if f.name in GAIN_TABLE:  # one component, whatever the table's entry says
                spec = dataclasses.replace(GAIN_TABLE[f.name], components=("",))
            integer = props.get(f.name, {}).get("type") == "integer"
            out.append(Field(f.name, "scalar", (int(value) if integer else float(value),),
                             spec, integer))
    return [dataclasses.replace(field, group=groups.get(field.name, "")) for field in out]
