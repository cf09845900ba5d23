"""LQR baseline with integral action, designed on the linearization (python-control ``lqr``).

Augmented state z = [x - x_trim; integral of e_q], e_q = q - q*. The law (sampled, ZOH):

    u = u_trim(q*) - K [x - x_trim(q*); z],      z <- z + dt e_q   (forward Euler)

where (x_trim, u_trim)(q*) is the rest operating point at the current reference
(``twinrotor.model.equilibrium.rest_voltage`` on the nominal model, Eqs. 45, 9, 64) with the
reference rates dq* in place of zero, so the fixed gain K (designed at one point) acts on
deviations from a trim scheduled along the reference. Anti-windup: conditional
integration, the integrators hold while either voltage is saturated.

Gains vector: K (2 x 8, row-major). Internal state ``cstate``: the integrators z_psi,
z_phi from slot ``S_INTEGRAL``.
The design (Python, at configuration time) is :func:`design_lqr`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from twinrotor.model import layout as P
from twinrotor.model.equilibrium import rest_voltage

N_AUG = 8
GAINS_SIZE = 2 * N_AUG
S_INTEGRAL = 0  # cstate slots: z_psi, z_phi
STATE_SLOTS = 2


@njit(cache=True, _nrt=True)  # allocates: keeps reference counting
def lqr_law(x, ref, gains, p, cstate, dt: float, diag):
    """u = u_trim - K [x - x_trim; z] with conditional integration: (u_m, u_t, status)."""
    trim_out = np.empty(4)
    status = rest_voltage(ref[0], ref[1], p, trim_out)
    dev = np.empty(N_AUG)
    dev[0] = x[0] - ref[0]
    dev[1] = x[1] - ref[1]
    dev[2] = x[2] - ref[2]
    dev[3] = x[3] - ref[3]
    dev[4] = x[4] - trim_out[0]
    dev[5] = x[5] - trim_out[1]
    dev[6] = cstate[S_INTEGRAL]
    dev[7] = cstate[S_INTEGRAL + 1]
    u_m, u_t = trim_out[2], trim_out[3]
    for j in range(N_AUG):
        u_m -= gains[j] * dev[j]
        u_t -= gains[N_AUG + j] * dev[j]
    u_max = p[P.u_max]
    if abs(u_m) < u_max and abs(u_t) < u_max:
        cstate[S_INTEGRAL] += dt * dev[0]
        cstate[S_INTEGRAL + 1] += dt * dev[1]
    diag[0], diag[1] = trim_out[0], trim_out[1]
    diag[2], diag[3] = np.nan, np.nan
    return u_m, u_t, status


def augment(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plant (A, B) with two integrators of e_q = [psi, phi] - q* appended (8 states)."""
    Aa = np.zeros((N_AUG, N_AUG))
    Aa[:6, :6] = A
    Aa[6, 0] = 1.0
    Aa[7, 1] = 1.0
    Ba = np.zeros((N_AUG, 2))
    Ba[:6] = B
    return Aa, Ba


def design_lqr(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, S, E) of ``control.lqr`` on the integrator-augmented (A, B): gain 2x8, Riccati
    solution and closed-loop eigenvalues of A_aug - B_aug K."""
    import control

    Aa, Ba = augment(A, B)
    K, S, E = control.lqr(Aa, Ba, Q, R)
    return np.asarray(K), np.asarray(S), np.asarray(E)
