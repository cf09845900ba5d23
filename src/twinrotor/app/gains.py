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
from twinrotor.control.designs import CONTROLLERS

__all__ = ["GAIN_TABLE", "Field", "GainSpec", "controller_fields", "fallback_spec",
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


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise ValueError(f"field {f.name!r} has no default")


def controller_fields(kind: str) -> list[Field]:
    """The tunable fields of ``CONTROLLERS[kind]`` in dataclass order, with their specs.

    Fields of another type than a number pair or booleans are left out (they keep their
    defaults); ``params`` is the controller's model, set elsewhere.
    """
    design = CONTROLLERS[kind]
    units = {name: prop.get("unit", "") for name, prop in key_properties(design).items()}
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
            spec = GAIN_TABLE.get(f.name) or fallback_spec(f.name, value, unit, ("",))
            out.append(Field(f.name, "scalar", (float(value),), spec))
    return out
