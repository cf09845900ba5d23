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

With the structural terms (``parameters.STRUCTURAL_TERMS``) the same inversion holds:
the gyroscopic torque on pitch only scales E11 by 1 - k_gy dphi cos psi (Eq. 48 with
``mechanical.gyroscopic_scale``), and with the linear rotor loads
Omega = omega |omega| + b omega (b >= 0) the speed is the positive root of
omega^2 + b omega = |Omega| with the sign of Omega (``rotor_speed``), which is
sgn(Omega) sqrt|Omega| (Eq. 64) bit for bit when b = 0. ``solve_rotor_speeds`` does
both: it is what the controllers call.
"""

from __future__ import annotations

import math

from twinrotor.model import layout as P
from twinrotor.model.jit import inline_kernel
from twinrotor.model.mechanical import gyroscopic_scale, input_matrix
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
    return _solve_scaled(psi, 1.0, w_psi, w_phi, w_m, w_t, p)


@inline_kernel
def solve_rotor_speeds(psi: float, dphi: float, w_psi: float, w_phi: float, w_m: float,
                       w_t: float, p):
    """The rotor speeds (omega_m*, omega_t*, status) whose loads give the torque w
    (Eqs. 61 and 64 with the structural terms: E11 times the gyroscopic factor at the yaw
    rate dphi, omega* = ``rotor_speed`` of each Omega). The paper's Eq. 61 and Eq. 64,
    bit for bit, when the terms are zero."""
    return rotor_speeds_at(sin_cos(psi)[1], dphi, w_psi, w_phi, w_m, w_t, p)


@inline_kernel
def rotor_speeds_at(c: float, dphi: float, w_psi: float, w_phi: float, w_m: float,
                    w_t: float, p):
    """``solve_rotor_speeds`` from c = cos psi (which the caller has already)."""
    om_m, om_t, status = _solve_at(c, gyroscopic_scale(c, dphi, p), w_psi, w_phi, w_m, w_t,
                                   p)
    return (rotor_speed(om_m, p[P.b_m_pos], p[P.b_m_neg]),
            rotor_speed(om_t, p[P.b_t_pos], p[P.b_t_neg]), status)


@inline_kernel
def _solve_scaled(psi: float, e11_scale: float, w_psi: float, w_phi: float, w_m: float,
                  w_t: float, p):
    """``solve_rotor_thrusts`` with E11 multiplied by ``e11_scale``."""
    return _solve_at(sin_cos(psi)[1], e11_scale, w_psi, w_phi, w_m, w_t, p)


@inline_kernel
def _solve_at(c: float, e11_scale: float, w_psi: float, w_phi: float, w_m: float,
              w_t: float, p):
    """``_solve_scaled`` from c = cos psi."""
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
        e11 = e11 * e11_scale
        det = e11 * e22 - e12 * e21
        cand_m = (e22 * w_psi - e12 * w_phi) / det
        cand_t = (e11 * w_phi - e21 * w_psi) / det
        if not found and (cand_m >= 0.0) == main_pos and (cand_t >= 0.0) == tail_pos:
            om_m, om_t, found = cand_m, cand_t, True
    if found:
        return om_m, om_t, STATUS_OK
    e11, e12, e21, e22 = input_matrix(c, w_m >= 0.0, w_t >= 0.0, p)
    e11 = e11 * e11_scale
    det = e11 * e22 - e12 * e21
    return (e22 * w_psi - e12 * w_phi) / det, (e11 * w_phi - e21 * w_psi) / det, STATUS_OK


@inline_kernel
def signed_sqrt(v: float) -> float:
    """omega* = sgn(Omega) sqrt|Omega| (Eq. 64)."""
    return math.copysign(math.sqrt(abs(v)), v)


@inline_kernel
def rotor_speed(load: float, b_pos: float, b_neg: float) -> float:
    """The rotor speed omega with omega |omega| + b omega = load (b = b_pos for load >= 0,
    else b_neg; b >= 0): sgn(load) 2 |load| / (b + sqrt(b^2 + 4 |load|)), the root without
    cancellation, or sgn(load) sqrt|load| (Eq. 64, bit for bit) when b = 0."""
    b = b_pos if load >= 0.0 else b_neg
    mag = abs(load)
    root = math.sqrt(mag)
    linear = 2.0 * mag / (b + math.sqrt(b * b + 4.0 * mag)) if b > 0.0 else root
    return math.copysign(linear, load)
