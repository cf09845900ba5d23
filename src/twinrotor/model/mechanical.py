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

Structural terms beyond the paper (``parameters.STRUCTURAL_TERMS``, docs/model.md): a
Stribeck friction and a quadratic drag in F (``friction_torque``), a quadratic and a
cubic cable and a reaction linear in omega_m in T (``cable_and_reaction_torque``), the
gyroscopic torque on pitch (``gyroscopic_scale``, a factor on E11) and a linear part of
the rotor loads Omega (``rotor_loads``). Each is
written as an addend (or a factor 1 - 0) whose value is exactly zero (one) when its
coefficients are zero, so with every term off each kernel returns the paper's value bit
for bit. None calls a function (no exp or tanh): the batch's SIMD lanes stay vectorized.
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
    """F(q_dot) of Eq. 52 in N m: viscous plus Coulomb, sgn(0) = 0, with the structural
    Stribeck and quadratic-drag terms (zero by default)."""
    return friction_with_sign(dpsi, dphi, _sign(dpsi), _sign(dphi), p)


@leaf_kernel
def switching_friction(v: float, f_c: float, f_s: float, v_s: float) -> float:
    """The size of the friction that switches with sgn(v), N m: Coulomb f_c plus the
    Stribeck excess f_s / (1 + (v / v_s)^2), which falls from f_s at rest to 0."""
    r = v / v_s
    return f_c + f_s / (1.0 + r * r)


@leaf_kernel
def friction_with_sign(dpsi: float, dphi: float, sgn_psi: float, sgn_phi: float, p
                       ) -> tuple[float, float]:
    """F(q_dot) with the given values of sgn(dpsi), sgn(dphi) (a controller may smooth
    them): f_v v + (f_c + f_s / (1 + (v/v_s)^2)) sgn(v) + f_q v |v| on each axis, N m."""
    c_psi = switching_friction(dpsi, p[P.f_cpsi], p[P.f_spsi], p[P.v_spsi])
    c_phi = switching_friction(dphi, p[P.f_cphi], p[P.f_sphi], p[P.v_sphi])
    f_psi = p[P.f_vpsi] * dpsi + c_psi * sgn_psi + p[P.f_qpsi] * dpsi * abs(dpsi)
    f_phi = p[P.f_vphi] * dphi + c_phi * sgn_phi + p[P.f_qphi] * dphi * abs(dphi)
    return f_psi, f_phi


@leaf_kernel
def rotor_loads(omega_m: float, omega_t: float, p) -> tuple[float, float]:
    """Omega = [omega_m |omega_m| + b_m omega_m, omega_t |omega_t| + b_t omega_t] (rad^2/s^2):
    what E(q) of Eq. 48 multiplies. The paper's Omega is omega |omega| (b = 0); the linear
    terms b (``b_m_pos`` ... , rad/s, chosen by the rotor's direction) give thrust and drag
    curves a omega^2 + b omega asymmetric in sign."""
    b_m = p[P.b_m_pos] if omega_m >= 0.0 else p[P.b_m_neg]
    b_t = p[P.b_t_pos] if omega_t >= 0.0 else p[P.b_t_neg]
    return omega_m * abs(omega_m) + b_m * omega_m, omega_t * abs(omega_t) + b_t * omega_t


@leaf_kernel
def gyroscopic_scale(c: float, dphi: float, p) -> float:
    """1 - k_gy dphi cos psi: the factor on E11 (Eq. 48) that the main rotor's gyroscopic
    torque k_gy (C_Tm l_m Omega_m) dphi cos psi on pitch amounts to (1 when k_gy = 0)."""
    return 1.0 - p[P.k_gy] * dphi * c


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
    c: float, phi: float, omega_m: float, domega_m: float, domega_t: float, p
) -> tuple[float, float]:
    """T(q, omega, omega_dot) of Eq. 53 in N m: cable spring minus the rotor reaction
    torques.

    The cable is C_c d + C_c2 d^2 + C_c3 d^3, d = phi - phi_0; C_Rm_lin omega_m cos psi is
    a reaction of the main rotor on the yaw linear in its speed (the paper's, C_Rm
    Omega_m cos psi, is in E(q) Omega). The quadratic and cubic cable and the linear
    reaction are structural terms, zero by default."""
    return reaction_torque(c, cable_torque(phi, p), omega_m, domega_m, domega_t, p)


@leaf_kernel
def cable_torque(phi: float, p) -> float:
    """The cable's torque on the yaw, N m (Eq. 53): C_c d + C_c2 d^2 + C_c3 d^3 with
    d = phi - phi_0 (C_c2 and C_c3 structural terms, zero by default)."""
    d = phi - p[P.phi_0]
    return p[P.C_c] * d + (p[P.C_c2] + p[P.C_c3] * d) * d * d


@leaf_kernel
def reaction_torque(c: float, cable: float, omega_m: float, domega_m: float,
                    domega_t: float, p) -> tuple[float, float]:
    """T of Eq. 53 from the cable's torque (``cable_torque``): the tail rotor's reaction
    -k_gt omega_dot_t on pitch, cable + (C_Rm_lin omega_m - k_gm omega_dot_m) cos psi on
    yaw."""
    t_psi = -p[P.k_gt] * domega_t
    t_phi = cable + (p[P.C_Rm_lin] * omega_m - p[P.k_gm] * domega_m) * c
    return t_psi, t_phi


@leaf_kernel
def _sign(x: float) -> float:
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0
