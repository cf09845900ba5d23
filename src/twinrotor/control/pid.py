"""Decoupled PID baseline: pitch PID -> u_m, yaw PID -> u_t (the Feedback Instruments layout).

Per axis a (psi -> u_m, phi -> u_t), with e = q* - q measured at the sampling instants:

    v = u_ff + K_P e + I - K_D y_dot,          u = sat(v)        (derivative on measurement)
    I <- I + dt (K_I e + (u - v) / T_t)                         (back-calculation anti-windup)

y_dot is the first-order filtered backward difference of the measured angle,
d <- a d + (1 - a) (y_k - y_{k-1}) / dt with a = T_f / (T_f + dt) (the encoders measure
angles only); T_f = 0 uses the measured rate x[2], x[3] instead. The optional trim
feed-forward u_ff is the voltage pair that holds q* at rest on the nominal model
(``twinrotor.model.equilibrium.rest_voltage``: gravity on pitch, main-rotor drag and cable on yaw);
without it the integrators must build up the hover voltage.

Internal state ``cstate`` (slots named below, axis a at slot + a): the integrators I, the
previous measured angles y_prev, the filtered derivatives d, and a started flag.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from twinrotor.model import layout as P
from twinrotor.model.equilibrium import rest_voltage
from twinrotor.model.plant import saturate

KP_PSI, KP_PHI, KI_PSI, KI_PHI, KD_PSI, KD_PHI, TF_PSI, TF_PHI, TT_PSI, TT_PHI, FEEDFORWARD = range(
    11
)
GAINS_SIZE = 11
# cstate slots
S_INTEGRAL, S_Y_PREV, S_DERIVATIVE, S_STARTED = 0, 2, 4, 6
STATE_SLOTS = 7


@njit(cache=True, _nrt=True)  # allocates: keeps reference counting
def pid_law(x, ref, gains, p, cstate, dt: float, diag):
    """Two decoupled PIDs with back-calculation anti-windup: (u_m, u_t, status).

    ``diag`` receives [NaN, NaN, K_P e + I - K_D y_dot (pitch), same (yaw)] in V.
    """
    if cstate[S_STARTED] == 0.0:
        cstate[S_Y_PREV], cstate[S_Y_PREV + 1] = x[0], x[1]
        cstate[S_DERIVATIVE], cstate[S_DERIVATIVE + 1] = 0.0, 0.0
        cstate[S_STARTED] = 1.0
    u_ff_m, u_ff_t = 0.0, 0.0
    if gains[FEEDFORWARD] != 0.0:
        trim_out = np.empty(4)
        rest_voltage(ref[0], ref[1], p, trim_out)
        u_ff_m, u_ff_t = trim_out[2], trim_out[3]
    u_max = p[P.u_max]
    out_m, out_t = 0.0, 0.0
    for a in range(2):
        tf = gains[TF_PSI + a]
        if tf > 0.0:
            alpha = tf / (tf + dt)
            cstate[S_DERIVATIVE + a] = (alpha * cstate[S_DERIVATIVE + a]
                                        + (1.0 - alpha) * (x[a] - cstate[S_Y_PREV + a]) / dt)
        else:
            cstate[S_DERIVATIVE + a] = x[2 + a]
        cstate[S_Y_PREV + a] = x[a]
        e = ref[a] - x[a]
        fb = (gains[KP_PSI + a] * e + cstate[S_INTEGRAL + a]
              - gains[KD_PSI + a] * cstate[S_DERIVATIVE + a])
        v = (u_ff_m if a == 0 else u_ff_t) + fb
        u = saturate(v, u_max)
        cstate[S_INTEGRAL + a] += dt * (gains[KI_PSI + a] * e + (u - v) / gains[TT_PSI + a])
        diag[2 + a] = fb
        if a == 0:
            out_m = v
        else:
            out_t = v
    diag[0], diag[1] = np.nan, np.nan
    return out_m, out_t, 0
