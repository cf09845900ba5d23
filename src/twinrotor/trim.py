"""Operating points: the rotor speeds and voltages that hold the beam at rest at (psi, phi).

At rest (q_dot = 0, q_ddot = 0, omega_dot = 0) Eq. 45 reduces to

    E(q) Omega = G(q) + [0, C_c (phi - phi_0)]        (Eqs. 45, 48, 51, 53)

(the Coulomb term of Eq. 52 is F(0) = 0 with sgn(0) = 0, and the reaction torques of
Eq. 53 vanish with omega_dot). It is solved for Omega by the cascade's own
direction-consistent inverse of E (``control.cascade.solve_rotor_thrusts``, erratum 5),
omega = sgn(Omega) sqrt|Omega| (Eq. 64), and Eq. 9 at omega_dot = 0 gives the voltage
u = -N^-1 Gamma(omega). Every term is the plant's own compiled kernel: the compiled
``rest_voltage`` is what the PID and LQR laws call to schedule their trim on the reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from twinrotor.control.cascade import (
    inner_loop,
    mechanical_demand,
    signed_sqrt,
    solve_rotor_thrusts,
)
from twinrotor.model import layout as P
from twinrotor.parameters import Parameters, as_parameter_vector

__all__ = ["OperatingPoint", "TrimError", "rest_voltage", "trim"]

_ZERO_GAINS = np.zeros(6)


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


@njit(cache=True)
def rest_voltage(psi: float, phi: float, p, gains0, out) -> int:
    """Trim at rest (Eqs. 45, 9, 64): write [omega_m, omega_t, u_m, u_t] into ``out``.

    ``gains0`` is a zero vector of the cascade's gains layout (so gamma_m = 0 and the
    inner loop adds no feedback). Returns the status of ``solve_rotor_thrusts``.
    """
    x = np.zeros(6)
    x[0] = psi
    x[1] = phi
    ref = np.zeros(6)
    ref[0] = psi
    ref[1] = phi
    w_psi, w_phi, _, _ = mechanical_demand(x, ref, gains0, p, 0.0, 0.0)
    om_m, om_t, status = solve_rotor_thrusts(psi, w_psi, w_phi, 1.0, 1.0, p)
    w_m = signed_sqrt(om_m)
    w_t = signed_sqrt(om_t)
    u_m, u_t = inner_loop(w_m, w_t, w_m, w_t, gains0, p, 0.0, 0.0)
    out[0], out[1], out[2], out[3] = w_m, w_t, u_m, u_t
    return status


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
    if not p[P.psi_min] <= psi <= p[P.psi_max]:
        raise TrimError(
            f"psi = {psi:.4g} rad is outside the pitch stops "
            f"[{p[P.psi_min]:.4g}, {p[P.psi_max]:.4g}] rad"
        )
    if not p[P.phi_min] <= phi <= p[P.phi_max]:
        raise TrimError(
            f"phi = {phi:.4g} rad is outside the yaw stops "
            f"[{p[P.phi_min]:.4g}, {p[P.phi_max]:.4g}] rad"
        )
    out = np.empty(4)
    status = rest_voltage(psi, phi, p, _ZERO_GAINS, out)
    if status != 0:
        raise TrimError(f"E(q) is singular at psi = {psi:.4g} rad: no trim exists")
    u = out[2:4]
    u_max = p[P.u_max]
    if np.any(np.abs(u) > u_max):
        raise TrimError(
            f"holding psi = {psi:.4g} rad, phi = {phi:.4g} rad needs u_m = {u[0]:.4g} V, "
            f"u_t = {u[1]:.4g} V, outside the limit +-{u_max:.4g} V"
        )
    state = np.array([psi, phi, 0.0, 0.0, out[0], out[1]])
    state.setflags(write=False)
    voltage = u.copy()
    voltage.setflags(write=False)
    return OperatingPoint(state=state, voltage=voltage)
