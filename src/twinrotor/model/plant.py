"""The full TRMS state derivative, input saturation and the mechanical stops.

State x = [psi, phi, dpsi, dphi, omega_m, omega_t], input u = [u_m, u_t] in V.

``plant_rhs`` evaluates omega_dot from Eq. 9 and q_ddot from Eq. 45 (with the reaction
torques of Eq. 53, which need omega_dot first). An optional disturbance torque
tau = [tau_psi, tau_phi] (N m) is added to the right-hand side of Eq. 45.

Mechanical stops (psi_min..psi_max, phi_min..phi_max) are modelled as rigid,
perfectly inelastic end stops, in two parts:

* Resting contact, here in the derivative: when an axis sits at (or beyond) a stop and
  does not move away from it, its position derivative is zero, and if the unconstrained
  acceleration pushes into the stop the axis is held (acceleration zero) while the other
  axis moves by its own row of Eq. 45 with the held axis' acceleration removed.
* Impact, in ``apply_stops`` called by the integrator after every step: an axis found at
  or past a stop is put back on it and its velocity into the stop is removed
  (coefficient of restitution 0; the other axis keeps its velocity).

Away from the stops neither rule is active, so the smooth dynamics are untouched.

Axis locks (a pinned rig, as the identification experiments use it) reuse the resting
contact rule: ``plant_rhs_locked`` holds the locked axes and moves the free one by its
own row of Eq. 45. ``rk4_step`` takes the lock; with ``LOCK_NONE`` it calls ``plant_rhs``
exactly as before.
"""

from __future__ import annotations

import math

from numba import njit

from twinrotor.model import layout as P
from twinrotor.model.electrical import rotor_acceleration
from twinrotor.model.mechanical import (
    cable_and_reaction_torque,
    coriolis_matrix,
    friction_torque,
    gravity_torque,
    input_matrix,
    mass_matrix,
)

# axis locks (``[model] lock``): which axes are pinned
LOCK_NONE, LOCK_PSI, LOCK_PHI, LOCK_BOTH = 0, 1, 2, 3
LOCKS = {"none": LOCK_NONE, "psi": LOCK_PSI, "phi": LOCK_PHI, "both": LOCK_BOTH}


@njit(cache=True, error_model="numpy")
def saturate(u: float, u_max: float) -> float:
    """Clip a voltage to [-u_max, u_max]."""
    if u > u_max:
        return u_max
    if u < -u_max:
        return -u_max
    return u


@njit(cache=True, error_model="numpy")
def _eq45_terms(x, u_m: float, u_t: float, p, tau_psi: float, tau_phi: float):
    """Both sides of Eq. 45 at x: (r_psi, r_phi, M11, M12, M22, omega_dot_m, omega_dot_t),
    where r = E Omega - C q_dot - G - F - T + tau is the right-hand side and M the inertia."""
    psi, phi, dpsi, dphi, w_m, w_t = x[0], x[1], x[2], x[3], x[4], x[5]
    u_max = p[P.u_max]
    dw_m, dw_t = rotor_acceleration(w_m, w_t, saturate(u_m, u_max), saturate(u_t, u_max), p)

    s, c = math.sin(psi), math.cos(psi)
    e11, e12, e21, e22 = input_matrix(c, w_m >= 0.0, w_t >= 0.0, p)
    om_m = w_m * abs(w_m)
    om_t = w_t * abs(w_t)
    c11, c12, c21, c22 = coriolis_matrix(s, c, dpsi, dphi, p)
    f_psi, f_phi = friction_torque(dpsi, dphi, p)
    t_psi, t_phi = cable_and_reaction_torque(c, phi, dw_m, dw_t, p)
    r_psi = (
        e11 * om_m + e12 * om_t - (c11 * dpsi + c12 * dphi)
        - gravity_torque(s, c, p) - f_psi - t_psi + tau_psi
    )
    r_phi = e21 * om_m + e22 * om_t - (c21 * dpsi + c22 * dphi) - f_phi - t_phi + tau_phi
    m11, m12, m22 = mass_matrix(s, c, p)
    return r_psi, r_phi, m11, m12, m22, dw_m, dw_t


@njit(cache=True, error_model="numpy")
def plant_rhs(x, u_m: float, u_t: float, p, tau_psi: float, tau_phi: float, out) -> None:
    """Write dx/dt into ``out`` (length 6) for state ``x`` and raw voltages (saturated here)."""
    psi, phi, dpsi, dphi = x[0], x[1], x[2], x[3]
    r_psi, r_phi, m11, m12, m22, dw_m, dw_t = _eq45_terms(x, u_m, u_t, p, tau_psi, tau_phi)
    det = m11 * m22 - m12 * m12
    dd_psi = (m22 * r_psi - m12 * r_phi) / det
    dd_phi = (m11 * r_phi - m12 * r_psi) / det

    at_psi_stop = (psi >= p[P.psi_max] and dpsi >= 0.0) or (psi <= p[P.psi_min] and dpsi <= 0.0)
    at_phi_stop = (phi >= p[P.phi_max] and dphi >= 0.0) or (phi <= p[P.phi_min] and dphi <= 0.0)
    hold_psi = at_psi_stop and _pushes_into_stop(psi, dd_psi, p[P.psi_min], p[P.psi_max])
    hold_phi = at_phi_stop and _pushes_into_stop(phi, dd_phi, p[P.phi_min], p[P.phi_max])
    if hold_psi and not hold_phi:
        dd_psi = 0.0
        dd_phi = r_phi / m22
        if at_phi_stop and _pushes_into_stop(phi, dd_phi, p[P.phi_min], p[P.phi_max]):
            dd_phi = 0.0
    elif hold_phi and not hold_psi:
        dd_phi = 0.0
        dd_psi = r_psi / m11
        if at_psi_stop and _pushes_into_stop(psi, dd_psi, p[P.psi_min], p[P.psi_max]):
            dd_psi = 0.0
    elif hold_psi and hold_phi:
        dd_psi = 0.0
        dd_phi = 0.0

    out[0] = 0.0 if at_psi_stop else dpsi
    out[1] = 0.0 if at_phi_stop else dphi
    out[2] = dd_psi
    out[3] = dd_phi
    out[4] = dw_m
    out[5] = dw_t


@njit(cache=True, error_model="numpy")
def plant_rhs_locked(x, u_m: float, u_t: float, p, tau_psi: float, tau_phi: float,
                     lock: int, out) -> None:
    """``plant_rhs`` with axes pinned (``lock`` = LOCK_PSI, LOCK_PHI or LOCK_BOTH).

    A locked axis has zero velocity and acceleration; the free axis moves by its own row
    of Eq. 45 with the locked axis' acceleration removed (the resting-contact rule of the
    stops), and still meets its own stops. The rotors (Eq. 9) are unaffected.
    """
    psi, phi, dpsi, dphi = x[0], x[1], x[2], x[3]
    r_psi, r_phi, m11, _, m22, dw_m, dw_t = _eq45_terms(x, u_m, u_t, p, tau_psi, tau_phi)
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    out[3] = 0.0
    if lock == LOCK_PSI:
        dd_phi = r_phi / m22
        at_phi_stop = (phi >= p[P.phi_max] and dphi >= 0.0) or (
            phi <= p[P.phi_min] and dphi <= 0.0)
        if at_phi_stop and _pushes_into_stop(phi, dd_phi, p[P.phi_min], p[P.phi_max]):
            dd_phi = 0.0
        out[1] = 0.0 if at_phi_stop else dphi
        out[3] = dd_phi
    elif lock == LOCK_PHI:
        dd_psi = r_psi / m11
        at_psi_stop = (psi >= p[P.psi_max] and dpsi >= 0.0) or (
            psi <= p[P.psi_min] and dpsi <= 0.0)
        if at_psi_stop and _pushes_into_stop(psi, dd_psi, p[P.psi_min], p[P.psi_max]):
            dd_psi = 0.0
        out[0] = 0.0 if at_psi_stop else dpsi
        out[2] = dd_psi
    out[4] = dw_m
    out[5] = dw_t


@njit(cache=True, error_model="numpy")
def _rhs(x, u_m: float, u_t: float, p, tau_psi: float, tau_phi: float, lock: int, out) -> None:
    if lock == LOCK_NONE:
        plant_rhs(x, u_m, u_t, p, tau_psi, tau_phi, out)
    else:
        plant_rhs_locked(x, u_m, u_t, p, tau_psi, tau_phi, lock, out)


@njit(cache=True, error_model="numpy")
def _pushes_into_stop(angle: float, accel: float, lower: float, upper: float) -> bool:
    return (angle >= upper and accel > 0.0) or (angle <= lower and accel < 0.0)


@njit(cache=True, error_model="numpy")
def apply_stops(x, p) -> None:
    """Perfectly inelastic impact: put an axis past a stop back on it, remove its velocity.

    The position is clamped whatever the velocity: within one step the stage derivatives
    can leave an axis slightly past its stop yet already moving away from it (Coulomb
    friction flips sign between RK4 stages while resting on a stop). Only a velocity into
    the stop is removed.
    """
    if x[0] >= p[P.psi_max]:
        x[0] = p[P.psi_max]
        x[2] = min(x[2], 0.0)
    elif x[0] <= p[P.psi_min]:
        x[0] = p[P.psi_min]
        x[2] = max(x[2], 0.0)
    if x[1] >= p[P.phi_max]:
        x[1] = p[P.phi_max]
        x[3] = min(x[3], 0.0)
    elif x[1] <= p[P.phi_min]:
        x[1] = p[P.phi_min]
        x[3] = max(x[3], 0.0)


@njit(cache=True, error_model="numpy")
def rk4_step(x, u_m: float, u_t: float, p, tau_psi: float, tau_phi: float, h: float, work,
             lock: int = 0) -> None:
    """One classic RK4 step of length h (s) in place on x, then the stop impacts.

    ``work`` is a (5, 6) scratch array: four stage derivatives and one stage state;
    ``lock`` pins axes (``LOCK_*``, see ``plant_rhs_locked``).
    """
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    _rhs(x, u_m, u_t, p, tau_psi, tau_phi, lock, k1)
    for i in range(6):
        xs[i] = x[i] + 0.5 * h * k1[i]
    _rhs(xs, u_m, u_t, p, tau_psi, tau_phi, lock, k2)
    for i in range(6):
        xs[i] = x[i] + 0.5 * h * k2[i]
    _rhs(xs, u_m, u_t, p, tau_psi, tau_phi, lock, k3)
    for i in range(6):
        xs[i] = x[i] + h * k3[i]
    _rhs(xs, u_m, u_t, p, tau_psi, tau_phi, lock, k4)
    for i in range(6):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    apply_stops(x, p)
