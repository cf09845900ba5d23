"""Electrical part of the TRMS: the two DC motors and their rotors (Eqs. 1-11).

With the armature inductance neglected (Eq. 3), each rotor obeys Eqs. 7-8, written in
matrix form as Eq. 9:  omega_dot = N u + Gamma(omega), with N = diag(n_m, n_t) (Eq. 10)
and Gamma (Eq. 11). The main rotor's aerodynamic load C_Qm depends on the direction
of rotation (Table 1): C_Qm_pos for omega_m >= 0, C_Qm_neg otherwise.
"""

from __future__ import annotations

from twinrotor.model import layout as P
from twinrotor.model.jit import leaf_kernel


@leaf_kernel
def gamma_terms(omega_m: float, omega_t: float, p) -> tuple[float, float]:
    """Gamma(omega) of Eq. 11, in rad/s^2, with the direction-dependent C_Qm."""
    c_qm = p[P.C_Qm_pos] if omega_m >= 0.0 else p[P.C_Qm_neg]
    g_m = -p[P.a_m] * omega_m - c_qm / p[P.I_m] * omega_m * abs(omega_m)
    g_t = -p[P.a_t] * omega_t - p[P.C_Qt] / p[P.I_t] * omega_t * abs(omega_t)
    return g_m, g_t


@leaf_kernel
def rotor_acceleration(
    omega_m: float, omega_t: float, u_m: float, u_t: float, p
) -> tuple[float, float]:
    """omega_dot = N u + Gamma(omega) (Eq. 9), for already saturated voltages u in V."""
    g_m, g_t = gamma_terms(omega_m, omega_t, p)
    return p[P.n_m] * u_m + g_m, p[P.n_t] * u_t + g_t
