"""Mechanical part of the TRMS: the Euler-Lagrange model of Eqs. 12-54.

Eq. 45:  M(q) q_ddot + C(q, q_dot) q_dot + G(q) + F(q_dot) + T(q, omega_dot) = E(q) Omega,
with q = [psi, phi] and Omega = [omega_m |omega_m|, omega_t |omega_t|].

The kernels take s = sin(psi) and c = cos(psi) from their caller, which computes them
once per evaluation (trigonometric calls dominate the cost of the right-hand side).

Short names: a = l_T2 m_T2 and b = l_T1 m_T1 (the sign of b is erratum 1, selected by the
parameter vector). The direction-dependent thrust and drag coefficients of E (Tables 4-5)
are chosen by the sign of the rotor speed they multiply.

Coulomb friction (Eq. 52) uses sgn with sgn(0) = 0, exactly as printed: the right-hand
side is discontinuous at a velocity reversal. The fixed-step RK4 of the simulator steps
straight through a reversal (the local error of that one step is first order, see the
README's accuracy section); adaptive solvers see it as a stiff corner and shrink their
step there. No smoothing is applied, so the model stays the paper's.
"""

from __future__ import annotations

from twinrotor.model import layout as P
from twinrotor.model.jit import leaf_kernel


@leaf_kernel
def mass_matrix(s: float, c: float, p) -> tuple[float, float, float]:
    """M(q) of Eq. 46 as (M11, M12, M22); M21 = M12. Units kg m^2."""
    m11 = p[P.J1] + p[P.J2]
    m12 = p[P.h] * (p[P.lm_T2] * c - p[P.lm_T1] * s)
    m22 = (
        p[P.J1] * c * c
        + p[P.J2] * s * s
        + p[P.J3]
        + p[P.h] ** 2 * (p[P.m_T1] + p[P.m_T2])
    )
    return m11, m12, m22


@leaf_kernel
def coriolis_matrix(
    s: float, c: float, dpsi: float, dphi: float, p
) -> tuple[float, float, float, float]:
    """C(q, q_dot) of Eq. 47 as (C11, C12, C21, C22), as printed (not the Christoffel form)."""
    s2 = 2.0 * s * c
    c12 = 0.5 * (p[P.J1] - p[P.J2]) * s2 * dphi
    c21 = -p[P.h] * (p[P.lm_T1] * c + p[P.lm_T2] * s) * dpsi
    c22 = (p[P.J2] - p[P.J1]) * s2 * dpsi
    return 0.0, c12, c21, c22


@leaf_kernel
def gravity_torque(s: float, c: float, p) -> float:
    """G_psi of Eq. 51 in N m (G_phi = 0): g (l_T1 m_T1 cos psi + l_T2 m_T2 sin psi)."""
    return p[P.g] * (p[P.lm_T1] * c + p[P.lm_T2] * s)


@leaf_kernel
def friction_torque(dpsi: float, dphi: float, p) -> tuple[float, float]:
    """F(q_dot) of Eq. 52 in N m: viscous plus Coulomb, sgn(0) = 0."""
    f_psi = p[P.f_vpsi] * dpsi + p[P.f_cpsi] * _sign(dpsi)
    f_phi = p[P.f_vphi] * dphi + p[P.f_cphi] * _sign(dphi)
    return f_psi, f_phi


@leaf_kernel
def input_matrix(
    c: float, main_positive: bool, tail_positive: bool, p
) -> tuple[float, float, float, float]:
    """E(q) of Eq. 48 as (E11, E12, E21, E22) for the given rotor directions.

    ``main_positive`` selects C_Tm_pos and C_Rm_pos (omega_m >= 0) or the _neg values;
    ``tail_positive`` selects C_Tt_pos or C_Tt_neg.
    """
    c_tm = p[P.C_Tm_pos] if main_positive else p[P.C_Tm_neg]
    c_rm = p[P.C_Rm_pos] if main_positive else p[P.C_Rm_neg]
    c_tt = p[P.C_Tt_pos] if tail_positive else p[P.C_Tt_neg]
    return c_tm * p[P.l_m], -p[P.C_Rt], -c_rm * c, c_tt * p[P.l_t] * c


@leaf_kernel
def cable_and_reaction_torque(
    c: float, phi: float, domega_m: float, domega_t: float, p
) -> tuple[float, float]:
    """T(q, omega_dot) of Eq. 53 in N m: cable spring minus the rotor reaction torques."""
    t_psi = -p[P.k_gt] * domega_t
    t_phi = p[P.C_c] * (phi - p[P.phi_0]) - p[P.k_gm] * domega_m * c
    return t_psi, t_phi


@leaf_kernel
def _sign(x: float) -> float:
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0
