"""One compiled entry point for every built-in controller: ``controller_step``.

The simulator, the batch runner and the gym environment call this kernel at each
sampling instant. A controller kind is an integer; each kind reads its gains vector,
its nominal parameter vector and its own slice of internal state ``cstate`` (which it
may update: integrators, filters, memories). See ``twinrotor.control.base`` for the
recipe to add one.
"""

from __future__ import annotations

from twinrotor.control.cascade import cascade_law
from twinrotor.control.cascade_plus import cascade_plus_law
from twinrotor.control.cascade_robust import STATE_SLOTS, cascade_robust_law
from twinrotor.control.lqr import lqr_law
from twinrotor.control.pid import pid_law
from twinrotor.control.program import program_law
from twinrotor.model.jit import leaf_kernel

CASCADE = 0
PID = 1
LQR = 2
CASCADE_PLUS = 3
CASCADE_ROBUST = 4
PROGRAM = 5
STATUS_UNKNOWN_KIND = 99
STATE_SIZE = max(8, STATE_SLOTS)  # length of cstate every kind receives (17: cascade-robust)
DIAG_SIZE = 4  # [omega_m*, omega_t*, gamma_psi, gamma_phi]; NaN where a kind has none


@leaf_kernel
def controller_step(kind: int, t: float, x, ref, gains, p, cstate, dt: float, diag):
    """Voltages (u_m, u_t, status) for measured state x and reference sample ref at time t.

    ``ref`` = [psi*, phi*, dpsi*, dphi*, ddpsi*, ddphi*]; ``dt`` is the sampling period.
    """
    if kind == CASCADE:
        return cascade_law(x, ref, gains, p, diag)
    if kind == PID:
        return pid_law(x, ref, gains, p, cstate, dt, diag)
    if kind == LQR:
        return lqr_law(x, ref, gains, p, cstate, dt, diag)
    if kind == CASCADE_PLUS:
        return cascade_plus_law(x, ref, gains, p, cstate, dt, diag)
    if kind == CASCADE_ROBUST:
        return cascade_robust_law(x, ref, gains, p, cstate, dt, diag)
    if kind == PROGRAM:
        return program_law(t, gains, dt, diag)
    return 0.0, 0.0, STATUS_UNKNOWN_KIND
