"""The ``[rig]`` table: the rig's sensors, the runner's safety layer and checks, the twin's
watchdog."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

from twinrotor.config import ConfigError, config_paths, read_layers, validate_table
from twinrotor.config_tables import RigTable
from twinrotor.parameters import Parameters

SOFT_MARGIN = 0.05  # rad, default soft limits this far inside the mechanical stops


@dataclass(frozen=True)
class RigSettings:
    """The [rig] table (``config_tables.RigTable``) with its plant-derived defaults filled."""

    u_max: float  # V, clamp of every command
    max_slew: float  # V/s, |du/dt| limit (0: none)
    psi_min: float  # rad, soft limits: beyond them 0 V and stop
    psi_max: float
    phi_min: float
    phi_max: float
    lost_after: float  # s, real time: stop when the newest measurement is older
    watchdog_after: float  # s, twin: 0 V when no command has arrived for this long
    timeout: float  # s, lock-step: longest wait for an answer
    encoder_counts_psi: int = 0  # counts per revolution (0: not declared)
    encoder_counts_phi: int = 0
    angle_noise: float = 0.0  # rad, std besides the encoder step (0: not declared)
    tacho_scale: float = 1.0  # rad/s per unit of the rotor speeds the rig sends
    tacho_noise: float = 0.0  # rad/s, std of the rotor speed readings (0: not declared)
    initial_tolerance: float = 0.05  # rad, run --experiment: first angles vs [initial]
    lock_tolerance: float = 0.02  # rad, largest motion of a pinned axis


def _or(value: float | None, default: float) -> float:
    return default if value is None else value


def _seconds(rig: RigTable, name: str, dt: float | None) -> float:
    """``lost_after`` / ``watchdog_after``, or the deprecated ``*_periods`` times ``dt``."""
    periods = getattr(rig, f"{name}_periods")
    if periods is None:
        return getattr(rig, f"{name}_after")
    if periods < 1:
        raise ConfigError(f"[rig] {name}_periods = {periods!r} must be at least 1")
    seconds = periods * (dt if dt is not None else 1e-3)
    warnings.warn(f"[rig] {name}_periods is deprecated: the bound is a wall time now; "
                  f"write {name}_after = {seconds:g} (s)", FutureWarning, stacklevel=4)
    return seconds


def rig_settings(table: dict[str, Any] | RigTable, params: Parameters,
                 dt: float | None = None) -> RigSettings:
    """Validate a [rig] table against the plant (limits inside the stops, clamp <= u_max);
    ``dt``, the loop's period, converts the deprecated ``*_periods`` keys to seconds."""
    rig = table if isinstance(table, RigTable) else validate_table("rig", RigTable, table)
    s = RigSettings(
        u_max=_or(rig.u_max, params.u_max),
        max_slew=rig.max_slew,
        psi_min=_or(rig.psi_min, params.psi_min + SOFT_MARGIN),
        psi_max=_or(rig.psi_max, params.psi_max - SOFT_MARGIN),
        phi_min=_or(rig.phi_min, params.phi_min + SOFT_MARGIN),
        phi_max=_or(rig.phi_max, params.phi_max - SOFT_MARGIN),
        lost_after=_seconds(rig, "lost", dt),
        watchdog_after=_seconds(rig, "watchdog", dt),
        timeout=rig.timeout,
        encoder_counts_psi=rig.encoder_counts_psi,
        encoder_counts_phi=rig.encoder_counts_phi,
        angle_noise=rig.angle_noise,
        tacho_scale=rig.tacho_scale,
        tacho_noise=rig.tacho_noise,
        initial_tolerance=rig.initial_tolerance,
        lock_tolerance=rig.lock_tolerance,
    )
    for name in ("lost_after", "watchdog_after"):
        if dt is not None and getattr(s, name) < 2 * dt:
            raise ConfigError(f"[rig] {name} = {getattr(s, name):g} s must be at least two "
                              f"periods (2 dt = {2 * dt:g} s)")
    if not 0 < s.u_max <= params.u_max:
        raise ConfigError(f"[rig] u_max = {s.u_max!r} V must be in (0, {params.u_max}]")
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


def load_rig_settings(path, params: Parameters, dt: float | None = None) -> RigSettings:
    """The ``[rig]`` table of a config file (or of several, laid over each other)."""
    paths = config_paths(path)
    table = read_layers(paths).get("rig", {})
    try:
        return rig_settings(table, params, dt)
    except ConfigError as exc:
        raise ConfigError(f"{' + '.join(map(str, paths))}: {exc}" if paths else str(exc)
                          ) from None
