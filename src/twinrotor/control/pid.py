"""Decoupled PID baseline: pitch PID -> u_m, yaw PID -> u_t (the Feedback Instruments layout).

Per axis a (psi -> u_m, phi -> u_t), with e = q* - q measured at the sampling instants:

    v = u_ff + K_P e + I - K_D y_dot,          u = sat(v)        (derivative on measurement)
    I <- I + dt (K_I e + (u - v) / T_t)                         (back-calculation anti-windup)

y_dot is the first-order filtered backward difference of the measured angle,
d <- a d + (1 - a) (y_k - y_{k-1}) / dt with a = T_f / (T_f + dt) (the encoders measure
angles only); T_f = 0 uses the measured rate x[2], x[3] instead. The optional trim
feed-forward u_ff is the voltage pair that holds q* at rest on the nominal model
(``twinrotor.trim.rest_voltage``: gravity on pitch, main-rotor drag and cable on yaw);
without it the integrators must build up the hover voltage.

Internal state ``cstate``: [I_psi, I_phi, y_psi_prev, y_phi_prev, d_psi, d_phi, started, -].
"""

from __future__ import annotations

import numpy as np
from numba import njit

from twinrotor.model import layout as P
from twinrotor.model.plant import saturate
from twinrotor.trim import rest_voltage

KP_PSI, KP_PHI, KI_PSI, KI_PHI, KD_PSI, KD_PHI, TF_PSI, TF_PHI, TT_PSI, TT_PHI, FEEDFORWARD = range(
    11
)
GAINS_SIZE = 11


@njit(cache=True)
def pid_law(x, ref, gains, p, cstate, dt: float, diag):
    """Two decoupled PIDs with back-calculation anti-windup: (u_m, u_t, status).

    ``diag`` receives [NaN, NaN, K_P e + I - K_D y_dot (pitch), same (yaw)] in V.
    """
    if cstate[6] == 0.0:
        cstate[2], cstate[3] = x[0], x[1]
        cstate[4], cstate[5] = 0.0, 0.0
        cstate[6] = 1.0
    u_ff_m, u_ff_t = 0.0, 0.0
    if gains[FEEDFORWARD] != 0.0:
        trim_out = np.empty(4)
        rest_voltage(ref[0], ref[1], p, np.zeros(6), trim_out)
        u_ff_m, u_ff_t = trim_out[2], trim_out[3]
    u_max = p[P.u_max]
    out_m, out_t = 0.0, 0.0
    for a in range(2):
        tf = gains[TF_PSI + a]
        if tf > 0.0:
            alpha = tf / (tf + dt)
            cstate[4 + a] = alpha * cstate[4 + a] + (1.0 - alpha) * (x[a] - cstate[2 + a]) / dt
        else:
            cstate[4 + a] = x[2 + a]
        cstate[2 + a] = x[a]
        e = ref[a] - x[a]
        fb = gains[KP_PSI + a] * e + cstate[a] - gains[KD_PSI + a] * cstate[4 + a]
        v = (u_ff_m if a == 0 else u_ff_t) + fb
        u = saturate(v, u_max)
        cstate[a] += dt * (gains[KI_PSI + a] * e + (u - v) / gains[TT_PSI + a])
        diag[2 + a] = fb
        if a == 0:
            out_m = v
        else:
            out_t = v
    diag[0], diag[1] = np.nan, np.nan
    return out_m, out_t, 0
