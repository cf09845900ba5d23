"""Operating points: the rotor speeds and voltages that hold the beam at rest at (psi, phi).

The equations are those of ``twinrotor.model.equilibrium`` (Eqs. 45, 9 and the
direction-consistent inverse of E); this module checks the request against the stops and
the voltage limits and returns an :class:`OperatingPoint`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twinrotor.model import layout as P
from twinrotor.model.equilibrium import rest_voltage
from twinrotor.parameters import Parameters, as_parameter_vector

__all__ = ["OperatingPoint", "TrimError", "can_rest", "rest_voltage", "trim"]


class TrimError(ValueError):
    """No operating point holds the requested (psi, phi) inside the voltage limits."""


@dataclass(frozen=True, eq=False)
class OperatingPoint:
    """An equilibrium of the TRMS: ``state`` (6,) and ``voltage`` [u_m, u_t] (V)."""

    state: np.ndarray
    voltage: np.ndarray

    @property
    def psi(self) -> float:
        return float(self.state[0])

    @property
    def phi(self) -> float:
        return float(self.state[1])

    @property
    def omega(self) -> np.ndarray:
        """Rotor speeds [omega_m, omega_t] in rad/s."""
        return self.state[4:6].copy()


def _rest(psi: float, phi: float, p: np.ndarray) -> tuple[np.ndarray, str | None]:
    """``rest_voltage``'s [omega_m, omega_t, u_m, u_t] at (psi, phi), and why no trim exists
    there (None: one does): outside the stops, E(q) singular, or a voltage beyond u_max."""
    out = np.empty(4)
    if not p[P.psi_min] <= psi <= p[P.psi_max]:
        return out, (f"psi = {psi:.4g} rad is outside the pitch stops "
                     f"[{p[P.psi_min]:.4g}, {p[P.psi_max]:.4g}] rad")
    if not p[P.phi_min] <= phi <= p[P.phi_max]:
        return out, (f"phi = {phi:.4g} rad is outside the yaw stops "
                     f"[{p[P.phi_min]:.4g}, {p[P.phi_max]:.4g}] rad")
    if rest_voltage(psi, phi, p, out) != 0:
        return out, f"E(q) is singular at psi = {psi:.4g} rad: no trim exists"
    u, u_max = out[2:4], p[P.u_max]
    if np.any(np.abs(u) > u_max):
        return out, (f"holding psi = {psi:.4g} rad, phi = {phi:.4g} rad needs u_m = "
                     f"{u[0]:.4g} V, u_t = {u[1]:.4g} V, outside the limit +-{u_max:.4g} V")
    return out, None


def can_rest(psi: float, phi: float, p: np.ndarray) -> bool:
    """Whether ``trim(psi, phi, p)`` exists, for a packed parameter vector ``p`` taken as
    it is (no checks: the fast path of a study's thousand plants)."""
    return _rest(psi, phi, p)[1] is None


def trim(
    psi: float, phi: float = 0.0, params: Parameters | np.ndarray | str | None = None
) -> OperatingPoint:
    """The operating point holding pitch ``psi`` and yaw ``phi`` (rad) at rest.

    Raises TrimError when (psi, phi) lies outside the mechanical stops or when the
    voltage it needs exceeds +-u_max (the error names psi, phi and the voltage).
    """
    p = as_parameter_vector(params)
    psi, phi = float(psi), float(phi)
    if not (math.isfinite(psi) and math.isfinite(phi)):
        raise TrimError(f"psi and phi must be finite, got psi={psi!r}, phi={phi!r}")
    out, problem = _rest(psi, phi, p)
    if problem is not None:
        raise TrimError(problem)
    u = out[2:4]
    state = np.array([psi, phi, 0.0, 0.0, out[0], out[1]])
    state.setflags(write=False)
    voltage = u.copy()
    voltage.setflags(write=False)
    return OperatingPoint(state=state, voltage=voltage)
