"""The plant at rest: rotor speeds and voltages that hold the beam still at (psi, phi).

At rest (q_dot = 0, q_ddot = 0, omega_dot = 0) Eq. 45 reduces to

    E(q) Omega = G(q) + [0, C_c (phi - phi_0)]        (Eqs. 45, 48, 51, 53)

(the Coulomb term of Eq. 52 is F(0) = 0 with sgn(0) = 0, and the reaction torques of
Eq. 53 vanish with omega_dot; the cable is the one of ``mechanical``, with its structural
terms). It is solved for Omega by the direction-consistent inverse of E (``model.inverse``,
erratum 5), omega = sgn(Omega) sqrt|Omega| (or the root of the linear rotor loads,
``inverse.rotor_speed``), by fixed-point steps when a structural reaction linear in
omega_m is on, and Eq. 9 at omega_dot = 0 gives the voltage u = -N^-1 Gamma(omega).
Only the model's own kernels are used: this is what ``twinrotor.trim`` and the PID and
LQR laws (their trim scheduled on the reference) call.
"""

from __future__ import annotations

from numba import njit

from twinrotor.model import layout as P
from twinrotor.model.electrical import gamma_terms
from twinrotor.model.inverse import solve_rotor_speeds
from twinrotor.model.mechanical import cable_and_reaction_torque, gravity_torque
from twinrotor.model.trig import sin_cos

RESTING_ITERATIONS = 8  # fixed-point steps for a reaction linear in omega_m


@njit(cache=True, error_model="numpy")
def rest_voltage(psi: float, phi: float, p, out) -> int:
    """Trim at rest: write [omega_m, omega_t, u_m, u_t] (rad/s, V) into ``out``.

    Returns the status of ``solve_rotor_thrusts`` (nonzero: E(q) singular).
    """
    s, c = sin_cos(psi)
    g_psi = gravity_torque(s, c, p)
    _, cable = cable_and_reaction_torque(c, phi, 0.0, 0.0, 0.0, p)
    w_m, w_t, status = solve_rotor_speeds(psi, 0.0, g_psi, cable, 1.0, 1.0, p)
    # a reaction linear in omega_m (structural, zero by default) depends on the speed
    # being solved for: fixed-point steps (each changes the yaw torque by C_Rm_lin times
    # the last step's change of omega_m, a small fraction of it)
    for _ in range(RESTING_ITERATIONS if p[P.C_Rm_lin] != 0.0 else 0):
        _, torque = cable_and_reaction_torque(c, phi, w_m, 0.0, 0.0, p)
        w_m, w_t, status = solve_rotor_speeds(psi, 0.0, g_psi, torque, w_m, w_t, p)
    g_m, g_t = gamma_terms(w_m, w_t, p)
    out[0], out[1] = w_m, w_t
    out[2], out[3] = -g_m / p[P.n_m], -g_t / p[P.n_t]
    return status
