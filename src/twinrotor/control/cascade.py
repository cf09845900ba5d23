"""The paper's nonlinear cascade controller (Eqs. 55-64).

Outer loop (mechanical): gamma_m = q_ddot* - K_D^m (q_dot - q_dot*) - K_P^m (q - q*) (Eq. 62),
Omega = E^-1(q) [M(q) gamma_m + D(q, q_dot)] (Eq. 61, D of Eqs. 59-60), and the rotor-speed
reference omega* = sgn(Omega) sqrt|Omega| (Eq. 64).
Inner loop (electrical): gamma_e = -K_P^e (omega - omega*) (Eq. 56),
u = N^-1 [gamma_e - Gamma(omega)] (Eq. 55), with no omega_dot* feed-forward (erratum 6).

All model terms are the plant's own kernels evaluated with the controller's (nominal)
parameter vector; D is C q_dot + G + F + the cable torque, i.e. Eq. 45 without the
reaction torques (Eq. 58); a structural reaction linear in omega_m (zero by default) is in
D at the measured omega_m.

Eq. 61 is solved for Omega by the model's direction-consistent inverse of E
(``model.inverse.solve_rotor_speeds``, erratum 5, which also inverts the model's
structural terms: the gyroscopic factor on E11 and the linear rotor loads; F and the
cable of D carry theirs); a singular E (psi near +-pi/2) gives
``STATUS_SINGULAR_E`` and the simulator stops with an error naming the time and psi.
"""

from __future__ import annotations

from twinrotor.model import layout as P
from twinrotor.model.electrical import gamma_terms
from twinrotor.model.inverse import (  # noqa: F401 (STATUS_*: the law's status codes)
    STATUS_OK,
    STATUS_SINGULAR_E,
    rotor_speeds_at,
    signed_sqrt,
    solve_rotor_speeds,
    solve_rotor_thrusts,
)
from twinrotor.model.jit import inline_kernel, leaf_kernel
from twinrotor.model.mechanical import reaction_torque
from twinrotor.model.plant import (
    TERM_COS,
    TERM_GAMMA_M,
    TERM_GAMMA_T,
    scalar_state_terms,
    state_terms,
)

# gains vector layout shared by the cascade variants
KP_E_M, KP_E_T, KD_M_PSI, KD_M_PHI, KP_M_PSI, KP_M_PHI = range(6)


@inline_kernel
def mechanical_demand(x, ref, gains, p, gamma_psi_extra: float, gamma_phi_extra: float):
    """M(q) gamma_m + D(q, q_dot) (right side of Eq. 61) and gamma_m (Eq. 62).

    ``gamma_*_extra`` is added to gamma_m (zero for the paper's controller).
    Returns (w_psi, w_phi, gamma_psi, gamma_phi).
    """
    return demand_from_terms(x, ref, gains, p, state_terms(x[0], x[1], x[2], x[3], x[4], x[5],
                                                           p),
                             gamma_psi_extra, gamma_phi_extra)


@inline_kernel
def demand_from_terms(x, ref, gains, p, terms, gamma_psi_extra: float,
                      gamma_phi_extra: float):
    """``mechanical_demand`` with M, C, F, G and the cable from ``terms``
    (``model.plant.state_terms`` at x with p)."""
    psi, phi, dpsi, dphi = x[0], x[1], x[2], x[3]
    g_psi = (
        ref[4] - gains[KD_M_PSI] * (dpsi - ref[2]) - gains[KP_M_PSI] * (psi - ref[0])
        + gamma_psi_extra
    )
    g_phi = (
        ref[5] - gains[KD_M_PHI] * (dphi - ref[3]) - gains[KP_M_PHI] * (phi - ref[1])
        + gamma_phi_extra
    )
    (_, c, _, _, _, _, _, _, c11, c12, c21, c22, f_psi, f_phi, grav, cable_only,
     m11, m12, m22, _, _) = terms
    _, cable = reaction_torque(c, cable_only, x[4], 0.0, 0.0, p)
    d_psi = c11 * dpsi + c12 * dphi + grav + f_psi  # Eq. 59
    d_phi = c21 * dpsi + c22 * dphi + f_phi + cable  # Eq. 60
    return m11 * g_psi + m12 * g_phi + d_psi, m12 * g_psi + m22 * g_phi + d_phi, g_psi, g_phi


@inline_kernel
def inner_loop(w_m: float, w_t: float, w_m_ref: float, w_t_ref: float, gains, p,
               ff_m: float, ff_t: float):
    """u = N^-1 [gamma_e - Gamma(omega)], gamma_e = -K_P^e (omega - omega*) + ff (Eqs. 55-56).

    ``ff_*`` is an omega_dot* feed-forward added to gamma_e (zero for the paper's law).
    """
    g_m, g_t = gamma_terms(w_m, w_t, p)
    return inner_loop_from(w_m, w_t, w_m_ref, w_t_ref, gains, p, ff_m, ff_t, g_m, g_t)


@inline_kernel
def inner_loop_from(w_m: float, w_t: float, w_m_ref: float, w_t_ref: float, gains, p,
                    ff_m: float, ff_t: float, g_m: float, g_t: float):
    """``inner_loop`` with Gamma(omega) = (g_m, g_t) given (Eq. 11)."""
    ge_m = -gains[KP_E_M] * (w_m - w_m_ref) + ff_m
    ge_t = -gains[KP_E_T] * (w_t - w_t_ref) + ff_t
    return (ge_m - g_m) / p[P.n_m], (ge_t - g_t) / p[P.n_t]


@inline_kernel
def cascade_from_terms(x, ref, gains, p, terms, diag):
    """The paper's controller (Eqs. 55-64) with the model terms at x from ``terms``
    (``model.plant.state_terms`` at x with p): voltages (u_m, u_t, status)."""
    w_psi, w_phi, g_psi, g_phi = demand_from_terms(x, ref, gains, p, terms, 0.0, 0.0)
    w_m_ref, w_t_ref, status = rotor_speeds_at(terms[TERM_COS], x[3], w_psi, w_phi, x[4],
                                               x[5], p)
    u_m, u_t = inner_loop_from(x[4], x[5], w_m_ref, w_t_ref, gains, p, 0.0, 0.0,
                               terms[TERM_GAMMA_M], terms[TERM_GAMMA_T])
    diag[0], diag[1], diag[2], diag[3] = w_m_ref, w_t_ref, g_psi, g_phi
    return u_m, u_t, status


@leaf_kernel
def cascade_law(x, ref, gains, p, diag):
    """The paper's controller, Eqs. 55-64: voltages (u_m, u_t, status) before saturation.

    ``diag`` receives [omega_m*, omega_t*, gamma_psi, gamma_phi].
    """
    return cascade_from_terms(x, ref, gains, p,
                              state_terms(x[0], x[1], x[2], x[3], x[4], x[5], p), diag)


@leaf_kernel
def cascade_law_sharing(x, ref, gains, p, diag, terms, shared: bool):
    """``cascade_law`` taking the model terms from ``terms`` when ``shared``: the closed
    loop computed them at the same state with the same parameters for the plant's first
    RK4 stage (``simulation.step``), so the result is the same, bit for bit."""
    if not shared:
        terms = scalar_state_terms(x[0], x[1], x[2], x[3], x[4], x[5], p)
    return cascade_from_terms(x, ref, gains, p, terms, diag)
