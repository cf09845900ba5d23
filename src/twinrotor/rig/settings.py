"""The ``[rig]`` table: the runner's safety layer and the twin's watchdog."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from twinrotor.config import ConfigError, read_toml
from twinrotor.parameters import Parameters

SOFT_MARGIN = 0.05  # rad, default soft limits this far inside the mechanical stops
KEYS = {"u_max", "max_slew", "psi_min", "psi_max", "phi_min", "phi_max", "lost_periods",
        "watchdog_periods", "timeout"}


@dataclass(frozen=True)
class RigSettings:
    u_max: float  # V, clamp of every command
    max_slew: float  # V/s, |du/dt| limit (0: none)
    psi_min: float  # rad, soft limits: beyond them 0 V and stop
    psi_max: float
    phi_min: float
    phi_max: float
    lost_periods: int  # stop after this many periods without a measurement
    watchdog_periods: int  # twin: 0 V after this many periods without a command
    timeout: float  # s, lock-step: longest wait for an answer


def _num(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"[rig] {key} must be a number, got {value!r}")
    return float(value)


def _int(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"[rig] {key} must be an integer >= 1, got {value!r}")
    return value


def rig_settings(table: dict[str, Any], params: Parameters) -> RigSettings:
    """Validate a [rig] table against the plant (limits inside the stops, clamp <= u_max)."""
    for key in table:
        if key not in KEYS:
            known = ", ".join(sorted(KEYS))
            raise ConfigError(f"unknown key {key!r} in [rig] (known keys: {known})")
    s = RigSettings(
        u_max=_num("u_max", table.get("u_max", params.u_max)),
        max_slew=_num("max_slew", table.get("max_slew", 0.0)),
        psi_min=_num("psi_min", table.get("psi_min", params.psi_min + SOFT_MARGIN)),
        psi_max=_num("psi_max", table.get("psi_max", params.psi_max - SOFT_MARGIN)),
        phi_min=_num("phi_min", table.get("phi_min", params.phi_min + SOFT_MARGIN)),
        phi_max=_num("phi_max", table.get("phi_max", params.phi_max - SOFT_MARGIN)),
        lost_periods=_int("lost_periods", table.get("lost_periods", 3)),
        watchdog_periods=_int("watchdog_periods", table.get("watchdog_periods", 5)),
        timeout=_num("timeout", table.get("timeout", 1.0)),
    )
    if not 0 < s.u_max <= params.u_max:
        raise ConfigError(f"[rig] u_max = {s.u_max!r} V must be in (0, {params.u_max}]")
    if s.max_slew < 0:
        raise ConfigError(f"[rig] max_slew = {s.max_slew!r} V/s must be >= 0")
    if s.timeout <= 0:
        raise ConfigError(f"[rig] timeout = {s.timeout!r} s must be positive")
    for axis, lo, hi, stop_lo, stop_hi in (
        ("psi", s.psi_min, s.psi_max, params.psi_min, params.psi_max),
        ("phi", s.phi_min, s.phi_max, params.phi_min, params.phi_max),
    ):
        if not stop_lo <= lo < hi <= stop_hi:
            raise ConfigError(
                f"[rig] {axis}_min = {lo!r}, {axis}_max = {hi!r} rad must satisfy "
                f"{stop_lo} <= {axis}_min < {axis}_max <= {stop_hi} (the stops)"
            )
    return s


def load_rig_settings(path, params: Parameters) -> RigSettings:
    table = read_toml(path).get("rig", {}) if path is not None else {}
    try:
        return rig_settings(table, params)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}" if path else str(exc)) from None
