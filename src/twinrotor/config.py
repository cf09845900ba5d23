"""Run configuration: TOML <-> validated, immutable objects, with errors that name the key.

The tables and their keys are declared once, in ``twinrotor.config_tables`` (the
key table of docs/configuration.md and the JSON Schema ``docs/twinrotor-config.schema.json`` are
generated from there). This module turns tables into a :class:`SimulationConfig` and
back: :func:`from_dict` validates each table against its declaration (msgspec) and then
the rules that span tables (dt divides the duration and the delay, the initial angles
lie within the stops); :meth:`SimulationConfig.to_dict` writes the tables from the
objects, so a config changed in Python is written as it is.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from twinrotor._checks import (
    MAX_DELAY_STEPS,
    MAX_STEPS,
    STATE_NAMES,
    periods,
    read_capped,
)
from twinrotor.config_tables import (
    CONTROLLER_MODEL_KEYS,
    DEFAULT_CONTROLLER,
    DEFAULT_REFERENCE,
    REFERENCE_KINDS,
    TABLES,
    ActuatorsTable,
    DisturbanceTable,
    EstimatorTable,
    InitialTable,
    ModelTable,
    OutputTable,
    PaperTable,
    RigTable,
    SensorsTable,
    SimulationTable,
    keys_of,
)
from twinrotor.control import cascade_robust_stages
from twinrotor.control.base import ControllerDesign
from twinrotor.control.designs import CONTROLLERS, CascadeController, ProgramController
from twinrotor.control.program import read_program
from twinrotor.model.plant import LOCKS
from twinrotor.parameters import ParameterError, Parameters, get_preset
from twinrotor.references import PaperReference, Reference
from twinrotor.simulation import layout as L

__all__ = [
    "POOR_FIT_MARK",
    "ConfigError",
    "PoorFitWarning",
    "SimulationConfig",
    "SimulationOptions",
    "from_dict",
    "load_config",
    "read_toml",
    "validate_table",
]

GAMMA_KINDS = ("cascade", "cascade-plus")  # controllers whose diagnostics hold gamma
#: tables a file may hold besides the declared ones
OTHER_TABLES = ("controller", "reference", "montecarlo")


class ConfigError(ValueError):
    """A configuration that cannot be run; the message names the key (and file)."""


#: the comment line that marks a poorly fitted model (``twinrotor identify``
#: writes identified.toml with it only when given ``--accept-poor-fit``)
POOR_FIT_MARK = "# POOR FIT:"


class PoorFitWarning(UserWarning):
    """A config file holds a model that ``twinrotor identify`` fitted poorly."""


def warn_if_poor_fit(path: Path) -> None:
    """Warn (``PoorFitWarning``) when ``path`` carries ``POOR_FIT_MARK`` lines."""
    import warnings

    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return
    marks = [line[len(POOR_FIT_MARK):].strip() for line in lines
             if line.startswith(POOR_FIT_MARK)]
    if marks:
        warnings.warn(PoorFitWarning(f"{path}: the model in it was identified with a poor "
                                     f"fit ({'; '.join(marks)})"), stacklevel=3)


@dataclass(frozen=True)
class SimulationOptions:
    """Sensor, actuator and disturbance options of a run (all off by default); the
    fields are the keys of ``[sensors]``, ``[disturbance]`` and the metric keys of
    ``[simulation]``, plus the delay in controller periods."""

    noise_psi: float = 0.0  # rad, std of additive Gaussian noise on psi
    noise_phi: float = 0.0  # rad
    noise_omega: float = 0.0  # rad/s, on both rotor speeds
    resolution_psi: float = 0.0  # rad, encoder quantization step (0: none)
    resolution_phi: float = 0.0  # rad
    bias_omega_m: float = 0.0  # rad/s, constant tacho offset (not random: any seed)
    bias_omega_t: float = 0.0  # rad/s
    delay_steps: int = 0  # input delay in controller periods
    torque_psi: float = 0.0  # N m, constant disturbance torque on pitch
    torque_phi: float = 0.0  # N m, on yaw
    torque_std: float = 0.0  # N m, random torque redrawn every controller period
    seed: int = 0
    settle_time: float = 10.0  # s
    band: float = 0.01  # rad
    estimator: str = "exact"  # "exact" | "derivative" | "kalman"
    estimator_cutoff: float = 7.0  # Hz, low-pass cutoff of the derivative estimator
    estimator_accel_std: float = 1.0  # rad/s^2, Kalman acceleration noise
    estimator_use_gamma: bool = False  # Kalman prediction driven by the controller's gamma
    lock: str = "none"  # axes pinned ([model] lock): "none" | "psi" | "phi" | "both"
    record: str = "true"  # [output] record: "true" state or "measured" signals

    def __post_init__(self) -> None:
        if self.estimator not in L.ESTIMATORS:
            raise ConfigError(
                f"[estimator] kind = {self.estimator!r} is unknown "
                f"(known: {', '.join(L.ESTIMATORS)})"
            )

    @property
    def measurement_std(self) -> tuple[float, float]:
        """rad, std of the psi and phi readings: noise and the quantization's res / sqrt(12)."""
        return (
            math.hypot(self.noise_psi, self.resolution_psi / math.sqrt(12.0)),
            math.hypot(self.noise_phi, self.resolution_phi / math.sqrt(12.0)),
        )

    @property
    def random(self) -> bool:
        return any(
            v > 0 for v in (self.noise_psi, self.noise_phi, self.noise_omega, self.torque_std)
        )

    def to_vector(self) -> np.ndarray:
        v = np.zeros(L.N_OPTIONS)
        v[L.OPT_NOISE_PSI] = self.noise_psi
        v[L.OPT_NOISE_PHI] = self.noise_phi
        v[L.OPT_NOISE_OMEGA] = self.noise_omega
        v[L.OPT_QUANT_PSI] = self.resolution_psi
        v[L.OPT_QUANT_PHI] = self.resolution_phi
        v[L.OPT_BIAS_OMEGA_M] = self.bias_omega_m
        v[L.OPT_BIAS_OMEGA_T] = self.bias_omega_t
        v[L.OPT_DELAY_STEPS] = self.delay_steps
        v[L.OPT_TAU_PSI] = self.torque_psi
        v[L.OPT_TAU_PHI] = self.torque_phi
        v[L.OPT_TAU_STD] = self.torque_std
        v[L.OPT_SEED] = self.seed if self.random else -1.0
        v[L.OPT_SETTLE_TIME] = self.settle_time
        v[L.OPT_BAND] = self.band
        v[L.OPT_EST_KIND] = L.ESTIMATORS.index(self.estimator)
        v[L.OPT_EST_CUTOFF] = self.estimator_cutoff
        v[L.OPT_EST_ACCEL_STD] = self.estimator_accel_std
        v[L.OPT_EST_MEAS_PSI], v[L.OPT_EST_MEAS_PHI] = self.measurement_std
        v[L.OPT_EST_GAMMA] = float(self.estimator_use_gamma)
        v[L.OPT_LOCK] = LOCKS[self.lock]
        v[L.OPT_RECORD_MEASURED] = 1.0 if self.record == "measured" else 0.0
        return v


_OPTION_KEYS = {f.name for f in dataclasses.fields(SimulationOptions)}


@dataclass(frozen=True)
class SimulationConfig:
    """Everything one run needs; ``to_toml()`` writes it back so a run can be repeated."""

    params: Parameters = field(default_factory=Parameters)
    preset: str = "paper"
    controller: ControllerDesign = field(default_factory=CascadeController)
    reference: Reference = field(default_factory=PaperReference)
    reference_table: Any = field(default_factory=PaperTable, compare=False)
    # the [reference] table as read, written back while it still describes ``reference``
    initial_state: tuple[float, ...] = (0.0,) * 6
    duration: float = 400.0
    dt: float = 1e-3
    substeps: int = 1
    options: SimulationOptions = field(default_factory=SimulationOptions)
    rig: RigTable = field(default_factory=RigTable)  # read by twinrotor run / twin only

    @property
    def n_steps(self) -> int:
        return round(self.duration / self.dt)

    def tables(self) -> dict[str, Any]:
        """The declared tables (``config_tables.TABLES``) that describe this config."""
        preset, overrides = _as_preset_and_overrides(self.params, self.preset)
        o = self.options
        out: dict[str, Any] = {
            "model": ModelTable(preset=preset, parameters=overrides, lock=o.lock),
            "output": OutputTable(record=o.record),
            "initial": InitialTable(*self.initial_state),
            "actuators": ActuatorsTable(delay=o.delay_steps * self.dt),
            "estimator": EstimatorTable(kind=o.estimator, cutoff=o.estimator_cutoff,
                                        accel_std=o.estimator_accel_std,
                                        use_gamma=o.estimator_use_gamma),
            "rig": self.rig,
        }
        for name in ("simulation", "sensors", "disturbance"):
            table = TABLES[name]
            out[name] = table(**{f.name: self._value(f.name) for f in keys_of(table)})
        return {name: out[name] for name in TABLES}

    def _value(self, name: str) -> Any:
        return getattr(self.options if name in _OPTION_KEYS else self, name)

    def replace(self, **changes: Any) -> SimulationConfig:
        """A copy with keys changed by name (``duration``, ``dt``, ``preset``, any key of
        the declared tables), validated as a file would be."""
        changes = {k: v for k, v in changes.items() if v is not None}
        tables = self.tables()
        for name, table in tables.items():
            mine = {k: changes.pop(k) for k in [f.name for f in keys_of(type(table))]
                    if k in changes}
            if mine:
                data = _plain(_without_none(dataclasses.asdict(table))) | mine
                tables[name] = validate_table(name, type(table), data)
        if changes:
            raise ConfigError(f"cannot replace {', '.join(changes)}: not a configuration key")
        controller = self.controller
        params = _plant(tables["model"])
        if isinstance(controller, ProgramController):
            sim = tables["simulation"]
            controller = _program({"file": controller.file}, controller.params, sim.dt,
                                  sim.duration, None)
        if controller.params == self.params and params != self.params:
            controller = dataclasses.replace(controller, params=params)
        return _build(tables, controller, self.reference_table, self.reference)

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration as TOML-ready nested tables.

        Built from the objects themselves (parameters, controller, reference), so a config
        changed with ``dataclasses.replace`` is written as it is, not as it was read.
        """
        data = {name: _plain(_without_none(dataclasses.asdict(t)))
                for name, t in self.tables().items()}
        controller = self.controller.to_table()
        if self.controller.params != self.params:
            c_preset, c_overrides = _as_preset_and_overrides(self.controller.params, "paper")
            controller |= {"preset": c_preset, "parameters": c_overrides}
        if controller["kind"] == cascade_robust_stages.KIND:
            controller = cascade_robust_stages.group(controller)
        data["controller"] = _plain(controller)
        data["reference"] = _plain(_reference_dict(self.reference_table, self.reference))
        order = ("model", "simulation", "initial", "controller", "reference", "sensors",
                 "actuators", "disturbance", "estimator", "output", "rig")
        return {name: data[name] for name in order}

    def to_toml(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.to_dict())


def _as_preset_and_overrides(params: Parameters, preset: str) -> tuple[str, dict[str, float]]:
    """A preset (``preset`` if it fits the l_T1 sign) and the overrides that give ``params``."""
    if get_preset(preset).l_T1_sign != params.l_T1_sign:
        preset = "paper" if params.l_T1_sign > 0 else "paper-as-printed"
    base = get_preset(preset).to_dict()
    return preset, {k: v for k, v in params.to_dict().items() if v != base[k]}


def _reference_dict(table: Any, reference: Reference) -> dict[str, Any]:
    """The ``[reference]`` table: the one read if it still gives ``reference``, else the
    reference object's own fields under its kind."""
    kind = _reference_kind(table)
    if _to_reference(table) != reference:
        table, kind = reference, _reference_kind(reference)
    return {"kind": kind, **{f.name: getattr(table, f.name) for f in keys_of(type(table))}}


def _reference_kind(table: Any) -> str:
    return next(k for k, cls in REFERENCE_KINDS.items() if isinstance(table, cls))


def _to_reference(table: Any) -> Reference:
    return table if isinstance(table, Reference) else table.to_reference()


def _without_none(table: dict[str, Any]) -> dict[str, Any]:
    """TOML has no null: a key left at None (a default derived elsewhere) is not written."""
    return {k: v for k, v in table.items() if v is not None}


def _plain(table: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, dict):
            out[key] = _plain(value)
        elif isinstance(value, tuple | list):
            out[key] = [list(v) if isinstance(v, tuple | list) else v for v in value]
        else:
            out[key] = value
    return out


# -- parsing -----------------------------------------------------------------------------
def read_toml(path: Path) -> dict[str, Any]:
    """The tables of a TOML file, or a ConfigError naming the file."""
    try:
        text = read_capped(path, "config file").decode()
        return tomllib.loads(text)
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} not found") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {str(path)!r} is a folder, not a TOML file") from None
    except OSError as exc:
        raise ConfigError(f"config file {str(path)!r} cannot be read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: not UTF-8 text ({exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{path}: not valid TOML: nested too deeply") from None
    except ValueError as exc:  # more than a config holds (/dev/zero, a huge file)
        raise ConfigError(str(exc)) from None


ConfigPaths = str | os.PathLike | typing.Sequence[str | os.PathLike]


def config_paths(paths: ConfigPaths | None) -> list[Path]:
    """One config file's path, or several (layered in order), as a list of Paths."""
    if paths is None:
        return []
    if isinstance(paths, str | os.PathLike):
        items = [paths]
    elif isinstance(paths, list | tuple):
        items = list(paths)
    else:
        raise ConfigError(f"a config file is named by a path, got {paths!r}")
    for item in items:
        if not isinstance(item, str | os.PathLike):
            raise ConfigError(f"a config file is named by a path, got {item!r}")
    return [Path(item) for item in items]


def merge_tables(base: dict[str, Any], layer: dict[str, Any]) -> dict[str, Any]:
    """``layer`` laid over ``base``: its keys win and its sub-tables merge into ``base``'s,
    except a table whose ``kind`` differs from the earlier table's own (a controller, an
    estimator, a reference of another kind), which replaces it whole. A table without a
    ``kind`` merges (an identified model's ``preset`` and ``parameters`` are any
    controller's)."""
    out = dict(base)
    for key, value in layer.items():
        old = out.get(key)
        tables = isinstance(value, dict) and isinstance(old, dict)
        other_kind = tables and "kind" in value and "kind" in old and value["kind"] != old["kind"]
        out[key] = merge_tables(old, value) if tables and not other_kind else value
    return out


def read_layers(paths: ConfigPaths | None) -> dict[str, Any]:
    """The tables of one or more config files, each laid over the ones before it
    (:func:`merge_tables`); a program's relative ``file`` is taken from its own file's
    folder."""
    merged: dict[str, Any] = {}
    for path in config_paths(paths):
        data = read_toml(path)
        program = data.get("controller", {})
        if isinstance(program, dict) and isinstance(program.get("file"), str):
            data["controller"] = dict(program, file=str(path.parent / program["file"]))
        merged = merge_tables(merged, data)
    return merged


def load_config(path: ConfigPaths) -> SimulationConfig:
    """Read and validate a TOML file, or several laid over each other in order (a later
    file's keys win, :func:`merge_tables`); errors name the files and the key."""
    paths = config_paths(path)
    if not paths:
        raise ConfigError("no config file given")
    data = read_layers(paths)  # first: it refuses what is not a config (/dev/zero)
    for each in paths:
        warn_if_poor_fit(each)
    try:
        return from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{' + '.join(map(str, paths))}: {exc}") from None


_WORDS = {"`float`": "a number", "`int`": "an integer", "`array`": "a list", "`str`": "a string",
          "`bool`": "true or false", "`object`": "a table"}
_AT = re.compile(r"^(?P<text>.*) - at `\$(?P<path>[^`]*)`$", re.S)


def _lookup(data: Any, path: str) -> Any:
    for part in re.findall(r"\.([^.\[]+)|\[(\d+)\]", path):
        name, index = part
        try:
            data = data[name] if name else data[int(index)]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def _table_error(table: str, cls: type, exc: msgspec.ValidationError, data: Any) -> ConfigError:
    """A one-line message: the table, the key, the value given and what was expected."""
    found = _AT.match(str(exc))
    if found is None:
        return ConfigError(f"[{table}]: {exc}")
    path = found["path"]
    text = found["text"]
    for msgspec_word, word in _WORDS.items():
        text = text.replace(msgspec_word, word)
    text = text.replace("`", "")
    text = text[0].lower() + text[1:]
    top = path.lstrip(".").split(".")[0].split("[")[0]
    hint = typing.get_type_hints(cls, include_extras=True).get(top)
    base = typing.get_args(hint)[0] if typing.get_origin(hint) is typing.Annotated else hint
    if typing.get_origin(base) is typing.Literal:
        text += f" (known: {', '.join(map(str, typing.get_args(base)))})"
    return ConfigError(f"[{table}] {path.lstrip('.')} = {_lookup(data, path)!r}: {text}")


def _plain(value: Any) -> Any:
    """``value`` with NumPy scalars and arrays (as a Python user's dict may hold them)
    turned into Python numbers and lists, which the declarations expect."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def validate_table(table: str, cls: type, data: Any) -> Any:
    """``data`` checked against the declaration ``cls``: keys, types, bounds, finiteness."""
    if not isinstance(data, dict):
        raise ConfigError(f"[{table}] must be a table, got {data!r}")
    data = _plain(data)
    allowed = [f.name for f in keys_of(cls)]
    for key in data:
        if key not in allowed:
            known = ", ".join(sorted(allowed)) or "none"
            raise ConfigError(f"unknown key {key!r} in [{table}] (known keys: {known})")
    try:
        obj = msgspec.convert(data, cls)
    except msgspec.ValidationError as exc:
        raise _table_error(table, cls, exc, data) from None
    for name in allowed:
        value = getattr(obj, name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"[{table}] {name} must be finite, got {value!r}")
    return obj


def from_dict(data: dict[str, Any], base_dir: Path | None = None) -> SimulationConfig:
    """Validate nested tables (as read from TOML) into a SimulationConfig; relative file
    names (a program's ``file``) are taken from ``base_dir`` (default: the working folder)."""
    if not isinstance(data, dict):
        raise ConfigError(f"configuration must be a table, got {type(data).__name__}")
    for name in data:
        if name not in TABLES and name not in OTHER_TABLES:
            known = ", ".join([*TABLES, *OTHER_TABLES])
            raise ConfigError(f"unknown table [{name}] (known: {known})")
    tables = {name: validate_table(name, cls, data.get(name, {})) for name, cls in TABLES.items()}
    plant = _plant(tables["model"])
    table = data.get("controller", {})
    if isinstance(table, dict) and table.get("kind") == ProgramController.name:
        sim = tables["simulation"]
        controller = _program(table, plant, sim.dt, sim.duration, base_dir)
    else:
        controller = _controller(table, plant)
    reference_table = _reference(data.get("reference", {}))
    return _build(tables, controller, reference_table, _to_reference(reference_table))


def _plant(model: ModelTable) -> Parameters:
    try:
        return get_preset(model.preset).with_overrides(**model.parameters)
    except ParameterError as exc:
        raise ConfigError(f"[model]: {exc}") from None


def _build(tables: dict[str, Any], controller: ControllerDesign, reference_table: Any,
           reference: Reference) -> SimulationConfig:
    """The config of validated tables, after the rules that span tables."""
    sim: SimulationTable = tables["simulation"]
    params = _plant(tables["model"])
    if sim.dt > sim.duration:
        raise ConfigError(
            f"[simulation] dt = {sim.dt!r} s is longer than duration = {sim.duration!r} s"
        )
    _periods(sim.duration, sim.dt, "[simulation] duration")
    if abs(round(sim.duration / sim.dt) * sim.dt - sim.duration) > 1e-9 * sim.duration:
        raise ConfigError(f"[simulation] duration = {sim.duration!r} s is not a whole number "
                          f"of dt = {sim.dt!r} s")
    x0 = tuple(getattr(tables["initial"], name) for name in STATE_NAMES)
    for axis, value in (("psi", x0[0]), ("phi", x0[1])):
        low, high = getattr(params, f"{axis}_min"), getattr(params, f"{axis}_max")
        if not low <= value <= high:
            raise ConfigError(
                f"[initial] {axis} = {value!r} rad is outside the stops [{low}, {high}]"
            )
    lock = tables["model"].lock
    for axis, name in enumerate(("psi", "phi")):
        if lock in (name, "both") and x0[2 + axis] != 0.0:
            raise ConfigError(f"[initial] d{name} = {x0[2 + axis]!r} rad/s but [model] lock = "
                              f"{lock!r} pins {name}: a locked axis starts at rest")
    segment = getattr(controller, "segment", None)  # cascade-robust's predictive stage
    if segment is not None and controller.horizon > 0.0:
        count = round(_periods(segment, sim.dt, "[controller.predictive] segment"))
        if count < 1 or abs(count * sim.dt - segment) > 1e-9 * segment:
            raise ConfigError(f"[controller.predictive] segment = {segment!r} s is not a "
                              f"whole number of dt = {sim.dt!r} s")
    delay = tables["actuators"].delay
    delay_steps = round(_periods(delay, sim.dt, "[actuators] delay", MAX_DELAY_STEPS,
                                   "an input delay may span"))
    if abs(delay_steps * sim.dt - delay) > 1e-9:
        raise ConfigError(
            f"[actuators] delay = {delay!r} s is not a whole number of dt = {sim.dt} s"
        )
    sensors: SensorsTable = tables["sensors"]
    disturbance: DisturbanceTable = tables["disturbance"]
    values = {f.name: getattr(t, f.name) for t in (sim, sensors, disturbance)
              for f in keys_of(type(t))}
    est: EstimatorTable = tables["estimator"]
    use_gamma = est.use_gamma if est.use_gamma is not None else controller.name in GAMMA_KINDS
    options = SimulationOptions(
        delay_steps=delay_steps, estimator=est.kind, estimator_cutoff=est.cutoff,
        estimator_accel_std=est.accel_std, estimator_use_gamma=use_gamma, lock=lock,
        record=tables["output"].record,
        **{k: v for k, v in values.items() if k in _OPTION_KEYS},
    )
    return SimulationConfig(
        params=params, preset=tables["model"].preset, controller=controller,
        reference=reference, reference_table=reference_table, initial_state=x0,
        duration=sim.duration, dt=sim.dt, substeps=sim.substeps, options=options,
        rig=tables["rig"],
    )  # fmt: skip


def _periods(span: float, dt: float, what: str, most: int = MAX_STEPS,
             of: str = "a run may take") -> float:
    """``span / dt`` within ``most`` periods (``_checks.periods``), else a ConfigError."""
    try:
        return periods(span, dt, what, most, of)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def _controller(table: Any, plant: Parameters) -> ControllerDesign:
    if not isinstance(table, dict):
        raise ConfigError(f"[controller] must be a table, got {table!r}")
    kind = table.get("kind", DEFAULT_CONTROLLER)
    if not isinstance(kind, str) or kind not in CONTROLLERS:
        raise ConfigError(
            f"[controller] kind = {kind!r} is unknown (known: {', '.join(CONTROLLERS)})"
        )
    design = CONTROLLERS[kind]
    if kind == cascade_robust_stages.KIND:
        table = _cascade_robust_stages(table)
    gains = {k: v for k, v in table.items() if k not in ("kind", *CONTROLLER_MODEL_KEYS)}
    model = {k: v for k, v in table.items() if k in CONTROLLER_MODEL_KEYS}
    ctrl_params = plant
    if model:
        model_table = validate_table("controller", ModelTable, model)
        try:
            ctrl_params = get_preset(model_table.preset).with_overrides(**model_table.parameters)
        except ParameterError as exc:
            raise ConfigError(f"[controller.parameters]: {exc}") from None
    try:
        return dataclasses.replace(validate_table("controller", design, gains), params=ctrl_params)
    except ConfigError as exc:
        if "unknown key" in str(exc):
            known = ", ".join(sorted([*(f.name for f in keys_of(design)), "kind",
                                      *CONTROLLER_MODEL_KEYS]))
            raise ConfigError(f"{str(exc).split(' (known')[0]} (known keys: {known})") from None
        if kind == cascade_robust_stages.KIND:
            raise ConfigError(cascade_robust_stages.name_stage(str(exc))) from None
        raise
    except (TypeError, ValueError) as exc:
        message = f"[controller]: {exc}"
        if kind == cascade_robust_stages.KIND:
            message = cascade_robust_stages.name_stage(message)
        raise ConfigError(message) from None


def _cascade_robust_stages(table: dict[str, Any]) -> dict[str, Any]:
    """cascade-robust's ``[controller.<stage>]`` sub-tables merged into its flat keys; a
    stage's key written directly under ``[controller]`` (the earlier layout) loads with a
    FutureWarning naming its sub-table (``control.cascade_robust_stages``)."""
    try:
        flat, messages = cascade_robust_stages.flatten(table)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    for message in messages:
        warnings.warn(message, FutureWarning, stacklevel=2)
    return flat


def _program(table: dict[str, Any], plant: Parameters, dt: float, duration: float,
             base_dir: Path | None) -> ProgramController:
    """``[controller] kind = "program"``: the schedule of ``file`` on the controller grid."""
    keys = validate_table("controller", ProgramController,
                          {k: v for k, v in table.items() if k != "kind"})
    if not keys.file:
        raise ConfigError("[controller] kind = 'program' needs file = \"program.csv\"")
    path = Path(keys.file) if base_dir is None else Path(base_dir) / keys.file
    try:
        schedule = read_program(path, dt, duration)
    except ValueError as exc:
        raise ConfigError(f"[controller] {exc}") from None
    return ProgramController(params=plant, file=str(path.resolve()), schedule=schedule)


def _reference(table: Any) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"[reference] must be a table, got {table!r}")
    kind = table.get("kind", DEFAULT_REFERENCE)
    if not isinstance(kind, str) or kind not in REFERENCE_KINDS:
        raise ConfigError(
            f"[reference] kind = {kind!r} is unknown (known: {', '.join(REFERENCE_KINDS)})"
        )
    args = {k: v for k, v in table.items() if k != "kind"}
    return validate_table("reference", REFERENCE_KINDS[kind], args)

