"""Run configuration: TOML <-> validated, immutable objects, with errors that name the key.

Schema (every table and key optional; defaults give the paper's Section 4 scenario)::

    [model]
    preset = "paper"            # or "paper-as-printed"
    [model.parameters]          # plant overrides by name, e.g. k_um = 8.0
    lock = "none"               # axes pinned: "none" | "psi" | "phi" | "both"
    [simulation]
    duration = 400.0            # s
    dt = 0.001                  # s, controller period (zero-order hold)
    substeps = 1                # RK4 steps per controller period
    settle_time = 10.0          # s, start of the "settled" metrics
    band = 0.01                 # rad, tolerance band of t_enter / t_settle
    seed = 0                    # seed of noise and random disturbances
    [initial]                   # psi, phi, dpsi, dphi, omega_m, omega_t; the rest are 0
    [controller]
    kind = "cascade"            # a name of twinrotor.control.designs.CONTROLLERS
                                # ("program": file = "program.csv", columns t, u_m, u_t,
                                # relative to the config file)
    kp_e = [10.5, 6.2]          # ... the design's own fields
    [controller.parameters]     # the controller's model, if not the plant's
    [reference]
    kind = "paper"              # "paper" | "constant" | "step" | "multisine"
    [sensors]                   # noise_psi, noise_phi, noise_omega (std), resolution_psi,
                                # resolution_phi (encoder quantization, rad)
    [actuators]                 # delay (s, a whole number of controller periods)
    [disturbance]               # torque_psi, torque_phi (N m), torque_std (N m, per period)
    [output]
    record = "true"             # "measured": the state columns hold what the sensors
                                # reported, no rates (the log a rig writes)
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twinrotor._checks import STATE_NAMES
from twinrotor.control.base import ControllerDesign
from twinrotor.control.designs import CONTROLLERS, CascadeController, ProgramController
from twinrotor.control.program import read_program
from twinrotor.model.plant import LOCKS
from twinrotor.parameters import ParameterError, Parameters, get_preset
from twinrotor.references import (
    ConstantReference,
    MultisineReference,
    PaperReference,
    Reference,
    StepReference,
)
from twinrotor.simulation import layout as L

__all__ = ["ConfigError", "SimulationConfig", "SimulationOptions", "load_config"]


class ConfigError(ValueError):
    """A configuration that cannot be run; the message names the key (and file)."""


@dataclass(frozen=True)
class SimulationOptions:
    """Sensor, actuator and disturbance options of a run (all off by default)."""

    noise_psi: float = 0.0  # rad, std of additive Gaussian noise on psi
    noise_phi: float = 0.0  # rad
    noise_omega: float = 0.0  # rad/s, on both rotor speeds
    resolution_psi: float = 0.0  # rad, encoder quantization step (0: none)
    resolution_phi: float = 0.0  # rad
    delay_steps: int = 0  # input delay in controller periods
    torque_psi: float = 0.0  # N m, constant disturbance torque on pitch
    torque_phi: float = 0.0  # N m, on yaw
    torque_std: float = 0.0  # N m, random torque redrawn every controller period
    seed: int = 0
    settle_time: float = 10.0  # s
    band: float = 0.01  # rad
    lock: str = "none"  # axes pinned ([model] lock): "none" | "psi" | "phi" | "both"
    record: str = "true"  # [output] record: "true" state or "measured" signals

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
        v[L.OPT_DELAY_STEPS] = self.delay_steps
        v[L.OPT_TAU_PSI] = self.torque_psi
        v[L.OPT_TAU_PHI] = self.torque_phi
        v[L.OPT_TAU_STD] = self.torque_std
        v[L.OPT_SEED] = self.seed if self.random else -1.0
        v[L.OPT_SETTLE_TIME] = self.settle_time
        v[L.OPT_BAND] = self.band
        v[L.OPT_LOCK] = LOCKS[self.lock]
        v[L.OPT_RECORD_MEASURED] = 1.0 if self.record == "measured" else 0.0
        return v


@dataclass(frozen=True)
class SimulationConfig:
    """Everything one run needs; ``to_toml()`` writes it back so a run can be repeated."""

    params: Parameters = field(default_factory=Parameters)
    preset: str = "paper"
    controller: ControllerDesign = field(default_factory=CascadeController)
    controller_table: dict[str, Any] = field(
        default_factory=lambda: {"kind": "cascade"}, compare=False
    )  # as read; to_dict() writes the design itself
    reference: Reference = field(default_factory=PaperReference)
    reference_table: dict[str, Any] = field(
        default_factory=lambda: {"kind": "paper"}, compare=False
    )  # as read, written back when it still describes ``reference``
    initial_state: tuple[float, ...] = (0.0,) * 6
    duration: float = 400.0
    dt: float = 1e-3
    substeps: int = 1
    options: SimulationOptions = field(default_factory=SimulationOptions)

    @property
    def n_steps(self) -> int:
        return round(self.duration / self.dt)

    def replace(self, **changes: Any) -> SimulationConfig:
        """A copy with top-level fields changed, re-validated."""
        changes = {k: v for k, v in changes.items() if v is not None}
        data = self.to_dict()
        for key in ("duration", "dt", "substeps"):
            if key in changes:
                data["simulation"][key] = changes.pop(key)
        if "preset" in changes:
            data["model"]["preset"] = changes.pop("preset")
        if changes:
            raise ConfigError(f"cannot replace {', '.join(changes)}")
        return from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration as TOML-ready nested tables.

        Built from the objects themselves (parameters, controller, reference), so a config
        changed with ``dataclasses.replace`` is written as it is, not as it was read.
        """
        o = self.options
        preset, overrides = _as_preset_and_overrides(self.params, self.preset)
        controller = self.controller.to_table()
        if self.controller.params != self.params:
            c_preset, c_overrides = _as_preset_and_overrides(self.controller.params, "paper")
            controller |= {"preset": c_preset, "parameters": c_overrides}
        try:
            table_matches = _reference(dict(self.reference_table)) == self.reference
        except ConfigError:
            table_matches = False
        reference = self.reference_table if table_matches else _reference_table(self.reference)
        return {
            "model": {"preset": preset, "parameters": overrides, "lock": o.lock},
            "simulation": {
                "duration": self.duration, "dt": self.dt, "substeps": self.substeps,
                "settle_time": o.settle_time, "band": o.band, "seed": o.seed,
            },
            "initial": dict(zip(STATE_NAMES, self.initial_state, strict=True)),
            "controller": _plain(controller),
            "reference": _plain(reference),
            "sensors": {
                "noise_psi": o.noise_psi, "noise_phi": o.noise_phi,
                "noise_omega": o.noise_omega, "resolution_psi": o.resolution_psi,
                "resolution_phi": o.resolution_phi,
            },
            "actuators": {"delay": o.delay_steps * self.dt},
            "disturbance": {
                "torque_psi": o.torque_psi, "torque_phi": o.torque_phi,
                "torque_std": o.torque_std,
            },
            "output": {"record": o.record},
        }  # fmt: skip

    def to_toml(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.to_dict())


def _as_preset_and_overrides(params: Parameters, preset: str) -> tuple[str, dict[str, float]]:
    """A preset (``preset`` if it fits the l_T1 sign) and the overrides that give ``params``."""
    if get_preset(preset).l_T1_sign != params.l_T1_sign:
        preset = "paper" if params.l_T1_sign > 0 else "paper-as-printed"
    base = get_preset(preset).to_dict()
    return preset, {k: v for k, v in params.to_dict().items() if v != base[k]}


def _reference_table(reference: Reference) -> dict[str, Any]:
    fields_ = {f.name: getattr(reference, f.name) for f in dataclasses.fields(reference) if f.init}
    kind = "step" if isinstance(reference, StepReference) else "multisine"
    return {"kind": kind, **fields_}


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

_TABLES = {
    "model": {"preset", "parameters", "lock"},
    "simulation": {"duration", "dt", "substeps", "settle_time", "band", "seed"},
    "initial": set(STATE_NAMES),
    "controller": None,  # checked against the design's fields
    "reference": None,  # checked per kind
    "sensors": {"noise_psi", "noise_phi", "noise_omega", "resolution_psi", "resolution_phi"},
    "actuators": {"delay"},
    "disturbance": {"torque_psi", "torque_phi", "torque_std"},
    "output": {"record"},
    "montecarlo": None,  # a study's table (twinrotor.montecarlo); a single run ignores it
}

_REFERENCE_KEYS = {
    "paper": set(),
    "constant": {"psi", "phi"},
    "step": {f.name for f in dataclasses.fields(StepReference) if f.init},
    "multisine": {"psi_offset", "phi_offset", "psi_sines", "phi_sines"},
}


def read_toml(path: Path) -> dict[str, Any]:
    """The tables of a TOML file, or a ConfigError naming the file."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def load_config(path: str | Path) -> SimulationConfig:
    """Read and validate a TOML file; errors name the file and the key."""
    path = Path(path)
    data = read_toml(path)
    try:
        return from_dict(data, base_dir=path.parent)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _number(table: str, key: str, value: Any, *, positive: bool = False,
            non_negative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"[{table}] {key} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"[{table}] {key} must be finite, got {value!r}")
    if positive and value <= 0:
        raise ConfigError(f"[{table}] {key} must be positive, got {value!r}")
    if non_negative and value < 0:
        raise ConfigError(f"[{table}] {key} must be >= 0, got {value!r}")
    return value


def _integer(table: str, key: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"[{table}] {key} must be an integer >= {minimum}, got {value!r}")
    return value


def _check_keys(table: str, given: dict[str, Any], allowed: set[str]) -> None:
    for key in given:
        if key not in allowed:
            known = ", ".join(sorted(allowed)) or "none"
            raise ConfigError(f"unknown key {key!r} in [{table}] (known keys: {known})")


def from_dict(data: dict[str, Any], base_dir: Path | None = None) -> SimulationConfig:
    """Validate nested tables (as read from TOML) into a SimulationConfig; relative file
    names (a program's ``file``) are taken from ``base_dir`` (default: the working folder)."""
    if not isinstance(data, dict):
        raise ConfigError(f"configuration must be a table, got {type(data).__name__}")
    for table, value in data.items():
        if table not in _TABLES:
            raise ConfigError(f"unknown table [{table}] (known: {', '.join(_TABLES)})")
        if not isinstance(value, dict):
            raise ConfigError(f"[{table}] must be a table, got {value!r}")
        if _TABLES[table] is not None:
            _check_keys(table, value, _TABLES[table])
    data = {k: v for k, v in data.items() if k != "montecarlo"}

    model = data.get("model", {})
    preset = model.get("preset", "paper")
    overrides = model.get("parameters", {})
    if not isinstance(overrides, dict):
        raise ConfigError(f"[model.parameters] must be a table, got {overrides!r}")
    try:
        params = get_preset(preset).with_overrides(**overrides)
    except ParameterError as exc:
        raise ConfigError(f"[model]: {exc}") from None

    sim = data.get("simulation", {})
    duration = _number("simulation", "duration", sim.get("duration", 400.0), positive=True)
    dt = _number("simulation", "dt", sim.get("dt", 1e-3), positive=True)
    if dt > duration:
        raise ConfigError(f"[simulation] dt = {dt!r} s is longer than duration = {duration!r} s")
    n_steps = round(duration / dt)
    if abs(n_steps * dt - duration) > 1e-9 * duration:
        raise ConfigError(
            f"[simulation] duration = {duration!r} s is not a whole number of dt = {dt!r} s"
        )
    substeps = _integer("simulation", "substeps", sim.get("substeps", 1), 1)
    seed = _integer("simulation", "seed", sim.get("seed", 0), 0)
    settle = _number("simulation", "settle_time", sim.get("settle_time", 10.0), non_negative=True)
    band = _number("simulation", "band", sim.get("band", 0.01), positive=True)

    initial = data.get("initial", {})
    x0 = tuple(_number("initial", name, initial.get(name, 0.0)) for name in STATE_NAMES)
    if not params.psi_min <= x0[0] <= params.psi_max:
        raise ConfigError(
            f"[initial] psi = {x0[0]!r} rad is outside the stops "
            f"[{params.psi_min}, {params.psi_max}]"
        )
    if not params.phi_min <= x0[1] <= params.phi_max:
        raise ConfigError(
            f"[initial] phi = {x0[1]!r} rad is outside the stops "
            f"[{params.phi_min}, {params.phi_max}]"
        )

    lock = _choice("model", "lock", model.get("lock", "none"), tuple(LOCKS))
    record = _choice("output", "record", data.get("output", {}).get("record", "true"),
                     ("true", "measured"))
    for axis, name in ((0, "psi"), (1, "phi")):
        if lock in (name, "both") and x0[2 + axis] != 0.0:
            raise ConfigError(f"[initial] d{name} = {x0[2 + axis]!r} rad/s but [model] lock = "
                              f"{lock!r} pins {name}: a locked axis starts at rest")

    controller_table = dict(data.get("controller", {"kind": "cascade"}))
    if controller_table.get("kind") == ProgramController.name:
        controller = _program(controller_table, params, dt, duration, base_dir)
    else:
        controller = _controller(controller_table, params)
    reference_table = dict(data.get("reference", {"kind": "paper"}))
    reference = _reference(reference_table)

    sensors = data.get("sensors", {})
    actuators = data.get("actuators", {})
    delay = _number("actuators", "delay", actuators.get("delay", 0.0), non_negative=True)
    delay_steps = round(delay / dt)
    if abs(delay_steps * dt - delay) > 1e-9:
        raise ConfigError(f"[actuators] delay = {delay!r} s is not a whole number of dt = {dt} s")
    disturbance = data.get("disturbance", {})
    options = SimulationOptions(
        **{k: _number("sensors", k, v, non_negative=True) for k, v in sensors.items()},
        delay_steps=delay_steps,
        torque_psi=_number("disturbance", "torque_psi", disturbance.get("torque_psi", 0.0)),
        torque_phi=_number("disturbance", "torque_phi", disturbance.get("torque_phi", 0.0)),
        torque_std=_number(
            "disturbance", "torque_std", disturbance.get("torque_std", 0.0), non_negative=True
        ),
        seed=seed,
        settle_time=settle,
        band=band,
        lock=lock,
        record=record,
    )
    return SimulationConfig(
        params=params, preset=preset,
        controller=controller, controller_table=controller_table,
        reference=reference, reference_table=reference_table,
        initial_state=x0, duration=duration, dt=dt, substeps=substeps, options=options,
    )  # fmt: skip


def _controller(table: dict[str, Any], plant: Parameters) -> ControllerDesign:
    kind = table.get("kind", "cascade")
    table["kind"] = kind
    if kind not in CONTROLLERS:
        raise ConfigError(
            f"[controller] kind = {kind!r} is unknown (known: {', '.join(CONTROLLERS)})"
        )
    design = CONTROLLERS[kind]
    allowed = {f.name for f in dataclasses.fields(design) if f.init and f.name != "params"}
    _check_keys("controller", table, allowed | {"kind", "preset", "parameters"})
    ctrl_params = plant
    if "preset" in table or "parameters" in table:
        try:
            ctrl_params = get_preset(table.get("preset", "paper")).with_overrides(
                **table.get("parameters", {})
            )
        except ParameterError as exc:
            raise ConfigError(f"[controller.parameters]: {exc}") from None
    kwargs = {k: v for k, v in table.items() if k in allowed}
    try:
        return design(params=ctrl_params, **kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"[controller]: {exc}") from None


def _choice(table: str, key: str, value: Any, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ConfigError(f"[{table}] {key} = {value!r} is unknown (known: {', '.join(allowed)})")
    return value


def _program(table: dict[str, Any], plant: Parameters, dt: float, duration: float,
             base_dir: Path | None) -> ProgramController:
    """``[controller] kind = "program"``: the schedule of ``file`` on the controller grid."""
    _check_keys("controller", table, {"kind", "file"})
    name = table.get("file")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"[controller] kind = 'program' needs file = \"program.csv\", "
                          f"got {name!r}")
    path = Path(name) if base_dir is None else Path(base_dir) / name
    try:
        schedule = read_program(path, dt, duration)
    except ValueError as exc:
        raise ConfigError(f"[controller] {exc}") from None
    return ProgramController(params=plant, file=str(path.resolve()), schedule=schedule)


def _reference(table: dict[str, Any]) -> Reference:
    kind = table.get("kind", "paper")
    table["kind"] = kind
    if kind not in _REFERENCE_KEYS:
        raise ConfigError(
            f"[reference] kind = {kind!r} is unknown (known: {', '.join(_REFERENCE_KEYS)})"
        )
    _check_keys("reference", table, _REFERENCE_KEYS[kind] | {"kind"})
    args = {k: v for k, v in table.items() if k != "kind"}
    try:
        if kind == "paper":
            return PaperReference()
        if kind == "constant":
            return ConstantReference(
                _number("reference", "psi", args.get("psi", 0.0)),
                _number("reference", "phi", args.get("phi", 0.0)),
            )
        if kind == "step":
            return StepReference(**{k: _number("reference", k, v) for k, v in args.items()})
        return MultisineReference(
            psi_offset=_number("reference", "psi_offset", args.get("psi_offset", 0.0)),
            phi_offset=_number("reference", "phi_offset", args.get("phi_offset", 0.0)),
            psi_sines=tuple(args.get("psi_sines", ())),
            phi_sines=tuple(args.get("phi_sines", ())),
        )
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"[reference]: {exc}") from None

