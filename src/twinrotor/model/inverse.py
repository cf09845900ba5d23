"""The model inverted for its inputs: which rotor thrusts produce a given torque (Eq. 61).

E(q) Omega = w (Eq. 48) with Omega = [omega_m |omega_m|, omega_t |omega_t|] is linear in
Omega once the direction-dependent coefficients are fixed, but which coefficients apply
depends on the signs of the solution (erratum 5). For cos(psi) > 0 the four matrices
E(+-, +-) have determinants of one sign (cos psi (C_Tm l_m C_Tt l_t - C_Rt C_Rm) > 0), so
Omega -> E(sgn Omega) Omega is a continuous, coherently oriented piecewise-linear map and
E Omega = w has exactly one solution whose signs select the coefficients it was computed
with. ``solve_rotor_thrusts`` tries the four sign patterns and returns that one. If
rounding leaves none consistent (a component within rounding of zero), the pattern of
the measured rotor directions is used. |cos psi| < ``COS_PSI_MIN`` (psi near +-pi/2, far
outside the pitch stops) makes E singular: the kernel reports ``STATUS_SINGULAR_E``.

Used by the cascade controllers (Eq. 61) and by the trim (``model.equilibrium``).
"""

from __future__ import annotations

import math

from twinrotor.model.jit import inline_kernel
from twinrotor.model.mechanical import input_matrix
from twinrotor.model.trig import sin_cos

STATUS_OK = 0
STATUS_SINGULAR_E = 1
COS_PSI_MIN = 1e-6


@inline_kernel
def solve_rotor_thrusts(psi: float, w_psi: float, w_phi: float, w_m: float, w_t: float, p):
    """Omega = E^-1 w with direction-consistent coefficients (Eq. 61, erratum 5).

    Returns (Omega_m, Omega_t, status); w_m, w_t are the measured speeds used only for
    the fallback pattern.
    """
    c = sin_cos(psi)[1]
    if abs(c) < COS_PSI_MIN:
        return 0.0, 0.0, STATUS_SINGULAR_E
    # the first consistent pattern, in a loop without an early exit: LLVM unrolls it into
    # straight-line code, which the batch's SIMD lanes need (``simulation.lanes``)
    found = False
    om_m, om_t = 0.0, 0.0
    for pattern in range(4):
        main_pos = pattern < 2
        tail_pos = pattern % 2 == 0
        e11, e12, e21, e22 = input_matrix(c, main_pos, tail_pos, p)
        det = e11 * e22 - e12 * e21
        cand_m = (e22 * w_psi - e12 * w_phi) / det
        cand_t = (e11 * w_phi - e21 * w_psi) / det
        if not found and (cand_m >= 0.0) == main_pos and (cand_t >= 0.0) == tail_pos:
            om_m, om_t, found = cand_m, cand_t, True
    if found:
        return om_m, om_t, STATUS_OK
    e11, e12, e21, e22 = input_matrix(c, w_m >= 0.0, w_t >= 0.0, p)
    det = e11 * e22 - e12 * e21
    return (e22 * w_psi - e12 * w_phi) / det, (e11 * w_phi - e21 * w_psi) / det, STATUS_OK


@inline_kernel
def signed_sqrt(v: float) -> float:
    """omega* = sgn(Omega) sqrt|Omega| (Eq. 64)."""
    return math.copysign(math.sqrt(abs(v)), v)
