"""The tables of a run configuration, each declared once: typed keys, defaults, bounds,
units and a doc string.

Everything else about the configuration is derived from these declarations: parsing and
validation (``twinrotor.config``, through msgspec), writing the resolved TOML, the key
table of the Configuration page, ``docs/configuration.md`` (:func:`markdown_reference`),
and the JSON Schema that editors use to complete and check a twinrotor TOML file
(:func:`json_schema`). The controller tables are the controller designs themselves
(``control.designs``: their dataclass fields are the keys); the reference tables are
declared here (``paper``, ``constant``) or are the reference dataclasses (``step``,
``multisine``).

Each key is ``Annotated[type, key(doc, unit, bounds...)]``; msgspec enforces the type and
the bounds, and the dataclass' ``__post_init__`` anything else.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import msgspec

from twinrotor._schema import key
from twinrotor.control import cascade_robust_stages as stages
from twinrotor.control.designs import CONTROLLERS
from twinrotor.references import (
    ConstantReference,
    MultisineReference,
    PaperReference,
    Reference,
    StepReference,
)

__all__ = [
    "REFERENCE_KINDS",
    "TABLES",
    "json_schema",
    "key_properties",
    "markdown_reference",
]


@dataclass(frozen=True)
class ModelTable:
    """``[model]``: the plant (Tables 1-5)."""

    preset: Annotated[Literal["paper", "paper-as-printed"], key(
        "parameter preset: 'paper' (l_T1 sign corrected, erratum of Eq. 18) or "
        "'paper-as-printed'")] = "paper"
    parameters: Annotated[dict[str, float], key(
        "plant parameters overriding the preset, by the names of twinrotor.Parameters "
        "(a table [model.parameters])")] = field(default_factory=dict)
    lock: Annotated[Literal["none", "psi", "phi", "both"], key(
        "axes pinned, as on a rig held by hand or a clamp; a locked axis starts at "
        "rest")] = "none"


@dataclass(frozen=True)
class SimulationTable:
    """``[simulation]``: timing, metrics and the random seed."""

    duration: Annotated[float, key("simulated time", "s", gt=0)] = 400.0
    dt: Annotated[float, key("controller period (zero-order hold)", "s", gt=0)] = 1e-3
    substeps: Annotated[int, key("classic RK4 steps per controller period", ge=1)] = 1
    settle_time: Annotated[float, key("start of the 'settled' metrics", "s", ge=0)] = 10.0
    band: Annotated[float, key("tolerance band of t_enter and t_settle", "rad", gt=0)] = 0.01
    seed: Annotated[int, key("seed of sensor noise and random torques", ge=0)] = 0


@dataclass(frozen=True)
class InitialTable:
    """``[initial]``: the state at t = 0."""

    psi: Annotated[float, key("pitch, within the stops", "rad")] = 0.0
    phi: Annotated[float, key("yaw, within the stops", "rad")] = 0.0
    dpsi: Annotated[float, key("pitch rate", "rad/s")] = 0.0
    dphi: Annotated[float, key("yaw rate", "rad/s")] = 0.0
    omega_m: Annotated[float, key("main rotor speed", "rad/s")] = 0.0
    omega_t: Annotated[float, key("tail rotor speed", "rad/s")] = 0.0


@dataclass(frozen=True)
class SensorsTable:
    """``[sensors]``: what the controller measures (noise, tacho bias, then encoder
    quantization)."""

    noise_psi: Annotated[float, key("std of Gaussian noise on psi", "rad", ge=0)] = 0.0
    noise_phi: Annotated[float, key("std of Gaussian noise on phi", "rad", ge=0)] = 0.0
    noise_omega: Annotated[float, key("std of Gaussian noise on both rotor speeds", "rad/s",
                                      ge=0)] = 0.0
    resolution_psi: Annotated[float, key("encoder step on psi (0: exact), e.g. 2 pi / 4096",
                                         "rad", ge=0)] = 0.0
    resolution_phi: Annotated[float, key("encoder step on phi (0: exact)", "rad", ge=0)] = 0.0
    bias_omega_m: Annotated[float, key("constant tacho offset on the main rotor speed",
                                       "rad/s")] = 0.0
    bias_omega_t: Annotated[float, key("constant tacho offset on the tail rotor speed",
                                       "rad/s")] = 0.0


@dataclass(frozen=True)
class ActuatorsTable:
    """``[actuators]``: the path from command to motor."""

    delay: Annotated[float, key("input delay, a whole number of controller periods", "s",
                                ge=0)] = 0.0


@dataclass(frozen=True)
class DisturbanceTable:
    """``[disturbance]``: torques added to the right-hand side of Eq. 45."""

    torque_psi: Annotated[float, key("constant torque on pitch", "N m")] = 0.0
    torque_phi: Annotated[float, key("constant torque on yaw", "N m")] = 0.0
    torque_std: Annotated[float, key("std of a random torque on each axis, redrawn every "
                                     "controller period", "N m", ge=0)] = 0.0


@dataclass(frozen=True)
class EstimatorTable:
    """``[estimator]``: the rates the controller sees (``simulation.estimators``)."""

    kind: Annotated[Literal["exact", "derivative", "kalman"], key(
        "'exact': the true rates (simulation only); 'derivative': filtered backward "
        "difference of the measured angles; 'kalman': steady-state Kalman filter per "
        "axis")] = "exact"
    cutoff: Annotated[float, key("low-pass cutoff of the derivative estimator", "Hz",
                                 gt=0)] = 7.0
    accel_std: Annotated[float, key("Kalman process noise on the acceleration", "rad/s^2",
                                    gt=0)] = 1.0
    use_gamma: Annotated[bool | None, key(
        "Kalman prediction driven by the controller's commanded acceleration gamma "
        "(default: true for cascade and cascade-plus, whose diagnostics hold it)")] = None


@dataclass(frozen=True)
class OutputTable:
    """``[output]``: what the trajectory file holds."""

    record: Annotated[Literal["true", "measured"], key(
        "'true': the true state; 'measured': what the sensors reported (noise and encoder "
        "counts included) and no rate columns, the log a rig writes")] = "true"


@dataclass(frozen=True)
class RigTable:
    """``[rig]``: the rig's sensors, the runner's safety layer and checks, and the twin's
    watchdog (``twinrotor run``, ``twinrotor twin``; a simulation ignores it)."""

    u_max: Annotated[float | None, key("clamp of every command, in (0, plant u_max] "
                                       "(default: the plant's u_max)", "V")] = None
    max_slew: Annotated[float, key("|du/dt| limit (0: none)", "V/s", ge=0)] = 0.0
    psi_min: Annotated[float | None, key("soft pitch limit: beyond it 0 V and stop "
                                         "(default: 0.05 rad inside the stop)", "rad")] = None
    psi_max: Annotated[float | None, key("soft pitch limit (default: 0.05 rad inside the "
                                         "stop)", "rad")] = None
    phi_min: Annotated[float | None, key("soft yaw limit (default: 0.05 rad inside the stop)",
                                         "rad")] = None
    phi_max: Annotated[float | None, key("soft yaw limit (default: 0.05 rad inside the stop)",
                                         "rad")] = None
    lost_after: Annotated[float, key(
        "real time: stop (0 V) when the newest measurement is older than this; shorter "
        "gaps are bridged by the rate estimator's prediction", "s", gt=0)] = 0.05
    watchdog_after: Annotated[float, key("twin: 0 V when no command has arrived for this "
                                         "long", "s", gt=0)] = 0.05
    lost_periods: Annotated[int | None, key(
        "deprecated (a number of periods >= 1): lost_after = lost_periods * dt")] = None
    watchdog_periods: Annotated[int | None, key(
        "deprecated (a number of periods >= 1): watchdog_after = watchdog_periods * dt"
    )] = None
    timeout: Annotated[float, key("lock-step: longest wait for the rig's answer", "s",
                                  gt=0)] = 1.0
    encoder_counts_psi: Annotated[int, key(
        "counts per revolution of the pitch encoder: its step 2 pi / N sets the rate "
        "estimator's noise model (0: [sensors] resolution_psi, else measured from the "
        "readings)", ge=0)] = 0
    encoder_counts_phi: Annotated[int, key(
        "counts per revolution of the yaw encoder (0: [sensors] resolution_phi, else "
        "measured from the readings)", ge=0)] = 0
    angle_noise: Annotated[float, key("std of the angle readings' noise besides the encoder "
                                      "step (0: [sensors] noise_psi, noise_phi)", "rad",
                                      ge=0)] = 0.0
    tacho_scale: Annotated[float, key("rad/s per unit of the rotor speeds the rig sends "
                                      "(1: it sends rad/s)", gt=0)] = 1.0
    tacho_noise: Annotated[float, key("std of the rotor speed readings, simulated by "
                                      "'--rig sim' (0: [sensors] noise_omega)", "rad/s",
                                      ge=0)] = 0.0
    initial_tolerance: Annotated[float, key(
        "run --experiment: largest distance of the first measured angles from [initial]",
        "rad", gt=0)] = 0.05
    lock_tolerance: Annotated[float, key(
        "largest motion of an axis that [model] lock pins; beyond it 0 V and stop", "rad",
        gt=0)] = 0.02


@dataclass(frozen=True)
class MonteCarloTable:
    """``[montecarlo]``: a robustness study around the run (``twinrotor montecarlo``; a
    single run ignores it). Validated in ``montecarlo.settings``, which also merges the
    command line's options."""

    runs: Annotated[int | None, key("number of runs (required here or as --runs)")] = None
    seed: Annotated[int, key("master seed of every draw", ge=0)] = 0
    uncertainty: Annotated[float, key("relative spread of every physical parameter "
                                      "(uniform: < 1)", ge=0)] = 0.1
    distribution: Annotated[Literal["uniform", "normal"], key(
        "p (1 + s xi): xi uniform on [-1, 1], or standard normal (s = std)")] = "uniform"
    uncertainty_per_parameter: Annotated[dict[str, float], key(
        "spreads overriding 'uncertainty' for the parameters named")] = field(
        default_factory=dict)
    initial_spread: Annotated[float | dict[str, float], key(
        "uniform spread of the initial state: a number (psi and phi, rad) or a table by "
        "state name")] = field(default_factory=dict)
    band: Annotated[float, key("tolerance band of the verdict", "rad", gt=0)] = 0.01
    after: Annotated[float, key("time from which the error must stay in the band", "s",
                                ge=0)] = 20.0
    chunk_size: Annotated[int | None, key("runs per chunk (default: about 40 chunks)")] = None
    scheduler: Annotated[str | None, key("a Dask scheduler address, e.g. tcp://host:8786 "
                                         "(default: this machine)")] = None
    envelope_points: Annotated[int, key("samples per run kept for the error envelope",
                                        ge=2)] = 600


@dataclass(frozen=True)
class PaperTable:
    """``[reference] kind = "paper"``: Eqs. 65-68."""

    def to_reference(self) -> Reference:
        return PaperReference()


@dataclass(frozen=True)
class ConstantTable:
    """``[reference] kind = "constant"``: a set point."""

    psi: Annotated[float, key("pitch set point", "rad")] = 0.0
    phi: Annotated[float, key("yaw set point", "rad")] = 0.0

    def to_reference(self) -> Reference:
        return ConstantReference(self.psi, self.phi)


#: the plain tables, by name, in the order they are written
TABLES: dict[str, type] = {
    "model": ModelTable,
    "simulation": SimulationTable,
    "initial": InitialTable,
    "sensors": SensorsTable,
    "actuators": ActuatorsTable,
    "disturbance": DisturbanceTable,
    "estimator": EstimatorTable,
    "output": OutputTable,
    "rig": RigTable,
}
#: the ``[reference]`` table by ``kind``
REFERENCE_KINDS: dict[str, type] = {
    "paper": PaperTable,
    "constant": ConstantTable,
    "step": StepReference,
    "multisine": MultisineReference,
}
#: the kinds a table without ``kind`` has
DEFAULT_CONTROLLER, DEFAULT_REFERENCE = "cascade", "paper"
#: keys a ``[controller]`` table has besides its design's fields
CONTROLLER_MODEL_KEYS = ("preset", "parameters")


def keys_of(table: type) -> list[dataclasses.Field]:
    """The keys of a declared table (its init fields; a design's ``params`` is not one)."""
    return [f for f in dataclasses.fields(table)
            if f.init and f.name != "params" and f.metadata.get("key", True)]


# -- derived: JSON Schema and the docs key table ---------------------------------------
def key_properties(table: type) -> dict[str, Any]:
    """The JSON Schema of each key of a declared table (type, bounds, description, unit)."""
    hints = typing.get_type_hints(table, include_extras=True)
    props = {}
    for f in keys_of(table):
        schema = msgspec.json.schema(hints[f.name])
        schema.pop("$defs", None)
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        if default is not None:
            schema["default"] = list(default) if isinstance(default, tuple) else default
        props[f.name] = schema
    return props


def _kind_schema(kind: str, table: type, extra: dict[str, Any], default: str) -> dict[str, Any]:
    props = {"kind": {"const": kind}, **key_properties(table), **extra}
    if kind == stages.KIND:
        props = _staged(props)
    return {"type": "object", "title": kind, "description": (table.__doc__ or "").split("\n")[0],
            "properties": props, "required": [] if kind == default else ["kind"],
            "additionalProperties": False}


def _staged(props: dict[str, Any]) -> dict[str, Any]:
    """cascade-robust's key schemas with each stage's settings in its sub-table; the flat
    keys stay valid, marked deprecated (``control.cascade_robust_stages``)."""
    out = {k: ({**v, "deprecated": True} if k in stages.STAGE_OF else v)
           for k, v in props.items()}
    for stage, keys in stages.STAGES.items():
        out[stage] = {"type": "object", "description": f"cascade-robust's {stage} settings",
                      "properties": {k: props[k] for k in keys},
                      "additionalProperties": False}
    return out


def json_schema() -> dict[str, Any]:
    """A JSON Schema (draft 2020-12) of a run configuration, from the declarations."""
    model_props = key_properties(ModelTable)
    controller_model = {
        "preset": model_props["preset"],
        "parameters": {**model_props["parameters"],
                       "description": "the controller's model, if not the plant's"},
    }
    properties: dict[str, Any] = {}
    for name, table in TABLES.items():
        properties[name] = {"type": "object", "description": table.__doc__.split("\n")[0],
                            "properties": key_properties(table), "additionalProperties": False}
    properties["controller"] = {
        "description": "``[controller]``: the law and its gains (default kind 'cascade')",
        "oneOf": [_kind_schema(k, d, controller_model, DEFAULT_CONTROLLER)
                  for k, d in CONTROLLERS.items()],
    }
    properties["reference"] = {
        "description": "``[reference]``: the trajectory to track (default kind 'paper')",
        "oneOf": [_kind_schema(k, t, {}, DEFAULT_REFERENCE) for k, t in REFERENCE_KINDS.items()],
    }
    properties["montecarlo"] = {"type": "object",
                                "description": MonteCarloTable.__doc__.split("\n")[0],
                                "properties": key_properties(MonteCarloTable),
                                "additionalProperties": False}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "twinrotor run configuration",
        "type": "object",
        "properties": properties,
        "additionalProperties": False,
    }


def json_schema_text() -> str:
    """:func:`json_schema` as the text of the committed schema file."""
    return json.dumps(json_schema(), indent=2, sort_keys=False) + "\n"


def _row(table: str, f: dataclasses.Field, default: Any, prop: dict[str, Any]) -> str:
    bounds = [f"{op} {prop[k]}" for k, op in (("minimum", ">="), ("exclusiveMinimum", ">"),
                                              ("maximum", "<="), ("exclusiveMaximum", "<"))
              if k in prop]
    if isinstance(default, tuple):
        default = list(default)
    shown = json.dumps(default) if not isinstance(default, float) else f"{default:g}"
    return (f"| {table} | `{f.name}` | `{shown}` | {prop.get('unit', '')} | "
            f"{', '.join(bounds)} | {prop.get('description', '')} |")


def markdown_reference() -> str:
    """The Configuration page's table of every key: table, key, default, unit, bounds, meaning."""
    lines = ["| table | key | default | unit | bounds | meaning |", "|---|---|---|---|---|---|"]

    def rows(label: str, table: type, instance: Any) -> None:
        props = key_properties(table)
        fields = keys_of(table)
        staged = label.endswith(f'"{stages.KIND}"')  # its settings by stage, in sub-tables
        if staged:
            order = [k for k in (f.name for f in fields) if k not in stages.STAGE_OF]
            order += [k for keys in stages.STAGES.values() for k in keys]
            fields = sorted(fields, key=lambda f: order.index(f.name))
        for f in fields:
            shown = label
            if staged and f.name in stages.STAGE_OF:
                shown = f"`[controller.{stages.STAGE_OF[f.name]}]` ({stages.KIND})"
            lines.append(_row(shown, f, getattr(instance, f.name), props.get(f.name, {})))

    for name, table in TABLES.items():
        rows(f"`[{name}]`", table, table())
    rows("`[montecarlo]`", MonteCarloTable, MonteCarloTable())
    for kind, table in REFERENCE_KINDS.items():
        rows(f'`[reference]` kind = "{kind}"', table, table())
    model = key_properties(ModelTable)
    for name in CONTROLLER_MODEL_KEYS:
        lines.append(_row("`[controller]` (any kind)", _field(ModelTable, name),
                          getattr(ModelTable(), name), model[name]))
    for kind, design in CONTROLLERS.items():
        rows(f'`[controller]` kind = "{kind}"', design, design())
    return "\n".join(lines) + "\n"


def _field(table: type, name: str) -> dataclasses.Field:
    return next(f for f in dataclasses.fields(table) if f.name == name)
