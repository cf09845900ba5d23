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
own row of Eq. 45. ``rk4_step`` takes the lock; with ``LOCK_NONE`` it evaluates
``state_derivative`` (the body of ``plant_rhs``) exactly as before.
"""

from __future__ import annotations

from twinrotor.model import layout as P
from twinrotor.model.electrical import gamma_terms
from twinrotor.model.jit import inline_kernel, leaf_kernel
from twinrotor.model.mechanical import (
    cable_torque,
    coriolis_matrix,
    friction_torque,
    gravity_torque,
    gyroscopic_scale,
    input_matrix,
    mass_matrix,
    reaction_torque,
    rotor_loads,
)
from twinrotor.model.trig import sin_cos, sin_cos_scalar

# axis locks (``[model] lock``): which axes are pinned
LOCK_NONE, LOCK_PSI, LOCK_PHI, LOCK_BOTH = 0, 1, 2, 3
LOCKS = {"none": LOCK_NONE, "psi": LOCK_PSI, "phi": LOCK_PHI, "both": LOCK_BOTH}


@leaf_kernel
def saturate(u: float, u_max: float) -> float:
    """Clip a voltage to [-u_max, u_max]."""
    if u > u_max:
        return u_max
    if u < -u_max:
        return -u_max
    return u


# positions in the tuple of ``state_terms`` that its readers take one by one
TERM_COS, TERM_GAMMA_M, TERM_GAMMA_T = 1, 19, 20


@inline_kernel
def state_terms(psi: float, phi: float, dpsi: float, dphi: float, w_m: float, w_t: float, p):
    """The model terms at a state that do not depend on the voltage, as one tuple:
    (sin psi, cos psi, E11 (times the gyroscopic factor), E12, E21, E22 at the rotors'
    directions, Omega_m, Omega_t, C11, C12, C21, C22, F_psi, F_phi, G_psi, the cable
    torque, M11, M12, M22, Gamma_m, Gamma_t) of Eqs. 11 and 46-53.

    The closed loop computes them once at the sampled state when the controller and the
    plant's first RK4 stage see the same state and parameters (``simulation.step``): the
    cascade (Eqs. 59-61) reads its M, C, G, F, cable and Gamma from here."""
    s, c = sin_cos(psi)
    return terms_at(s, c, phi, dpsi, dphi, w_m, w_t, p)


@inline_kernel
def scalar_state_terms(psi: float, phi: float, dpsi: float, dphi: float, w_m: float,
                       w_t: float, p):
    """``state_terms`` with ``trig.sin_cos_scalar`` (the same doubles): for scalar loops,
    not for the batch's SIMD lanes."""
    s, c = sin_cos_scalar(psi)
    return terms_at(s, c, phi, dpsi, dphi, w_m, w_t, p)


@leaf_kernel
def terms_of(x, p):
    """``scalar_state_terms`` at the state vector x: a separate kernel, which the run
    loop calls (compiled on its own, in the cold-start helper's process too)."""
    return scalar_state_terms(x[0], x[1], x[2], x[3], x[4], x[5], p)


@inline_kernel
def terms_at(s: float, c: float, phi: float, dpsi: float, dphi: float, w_m: float,
             w_t: float, p):
    """``state_terms`` from s = sin psi and c = cos psi."""
    e11, e12, e21, e22 = input_matrix(c, w_m >= 0.0, w_t >= 0.0, p)
    e11 = e11 * gyroscopic_scale(c, dphi, p)
    om_m, om_t = rotor_loads(w_m, w_t, p)
    c11, c12, c21, c22 = coriolis_matrix(s, c, dpsi, dphi, p)
    f_psi, f_phi = friction_torque(dpsi, dphi, p)
    m11, m12, m22 = mass_matrix(s, c, p)
    g_m, g_t = gamma_terms(w_m, w_t, p)
    return (s, c, e11, e12, e21, e22, om_m, om_t, c11, c12, c21, c22, f_psi, f_phi,
            gravity_torque(s, c, p), cable_torque(phi, p), m11, m12, m22, g_m, g_t)


@inline_kernel
def _eq45_terms(psi: float, phi: float, dpsi: float, dphi: float, w_m: float, w_t: float,
                u_m: float, u_t: float, p, tau_psi: float, tau_phi: float):
    """Both sides of Eq. 45 at x: (r_psi, r_phi, M11, M12, M22, omega_dot_m, omega_dot_t),
    where r = E Omega - C q_dot - G - F - T + tau is the right-hand side and M the inertia
    (with the structural terms of ``mechanical``: E11 scaled by the gyroscopic factor,
    Omega the rotor loads, F and T with their extra addends).

    The state comes in as scalars: the integrator keeps the state and the stage
    derivatives in registers instead of writing and re-reading arrays that could alias
    ``p``."""
    return eq45_from_terms(state_terms(psi, phi, dpsi, dphi, w_m, w_t, p), dpsi, dphi, w_m,
                           u_m, u_t, p, tau_psi, tau_phi)


@inline_kernel
def eq45_from_terms(terms, dpsi: float, dphi: float, w_m: float, u_m: float, u_t: float, p,
                    tau_psi: float, tau_phi: float):
    """``_eq45_terms`` from the state's ``state_terms``: the voltage's part (Eq. 9, the
    reaction torques of Eq. 53) and the sums of Eq. 45."""
    (_, c, e11, e12, e21, e22, om_m, om_t, c11, c12, c21, c22, f_psi, f_phi, grav, cable,
     m11, m12, m22, g_m, g_t) = terms
    u_max = p[P.u_max]
    dw_m = p[P.n_m] * saturate(u_m, u_max) + g_m  # Eq. 9
    dw_t = p[P.n_t] * saturate(u_t, u_max) + g_t
    t_psi, t_phi = reaction_torque(c, cable, w_m, dw_m, dw_t, p)
    r_psi = (
        e11 * om_m + e12 * om_t - (c11 * dpsi + c12 * dphi)
        - grav - f_psi - t_psi + tau_psi
    )
    r_phi = e21 * om_m + e22 * om_t - (c21 * dpsi + c22 * dphi) - f_phi - t_phi + tau_phi
    return r_psi, r_phi, m11, m12, m22, dw_m, dw_t


@leaf_kernel
def plant_rhs(x, u_m: float, u_t: float, p, tau_psi: float, tau_phi: float, out) -> None:
    """Write dx/dt into ``out`` (length 6) for state ``x`` and raw voltages (saturated here)."""
    d = state_derivative(x[0], x[1], x[2], x[3], x[4], x[5], u_m, u_t, p, tau_psi, tau_phi)
    for i in range(6):
        out[i] = d[i]


@inline_kernel
def state_derivative(psi: float, phi: float, dpsi: float, dphi: float, w_m: float, w_t: float,
                     u_m: float, u_t: float, p, tau_psi: float, tau_phi: float):
    """dx/dt as a 6-tuple (the body of ``plant_rhs``, on scalars)."""
    r_psi, r_phi, m11, m12, m22, dw_m, dw_t = _eq45_terms(psi, phi, dpsi, dphi, w_m, w_t,
                                                          u_m, u_t, p, tau_psi, tau_phi)
    return _free_derivative(psi, phi, dpsi, dphi, r_psi, r_phi, m11, m12, m22, dw_m, dw_t, p)


@inline_kernel
def _free_derivative(psi: float, phi: float, dpsi: float, dphi: float, r_psi: float,
                     r_phi: float, m11: float, m12: float, m22: float, dw_m: float,
                     dw_t: float, p):
    """dx/dt from the terms of Eq. 45 (``_eq45_terms``), the stops as resting contacts."""
    det = m11 * m22 - m12 * m12
    dd_psi = (m22 * r_psi - m12 * r_phi) / det
    dd_phi = (m11 * r_phi - m12 * r_psi) / det

    at_psi_stop = _on_stop(psi, dpsi, p[P.psi_min], p[P.psi_max])
    at_phi_stop = _on_stop(phi, dphi, p[P.phi_min], p[P.phi_max])
    hold_psi = at_psi_stop and _pushes_into_stop(psi, dd_psi, p[P.psi_min], p[P.psi_max])
    hold_phi = at_phi_stop and _pushes_into_stop(phi, dd_phi, p[P.phi_min], p[P.phi_max])
    if hold_psi and not hold_phi:
        dd_psi = 0.0
        dd_phi = _alone(phi, r_phi / m22, p[P.phi_min], p[P.phi_max], at_phi_stop)
    elif hold_phi and not hold_psi:
        dd_phi = 0.0
        dd_psi = _alone(psi, r_psi / m11, p[P.psi_min], p[P.psi_max], at_psi_stop)
    elif hold_psi and hold_phi:
        dd_psi = 0.0
        dd_phi = 0.0

    return (0.0 if at_psi_stop else dpsi, 0.0 if at_phi_stop else dphi, dd_psi, dd_phi,
            dw_m, dw_t)


@leaf_kernel
def plant_rhs_locked(x, u_m: float, u_t: float, p, tau_psi: float, tau_phi: float,
                     lock: int, out) -> None:
    """``plant_rhs`` with axes pinned (``lock`` = LOCK_PSI, LOCK_PHI or LOCK_BOTH).

    A locked axis has zero velocity and acceleration; the free axis moves by its own row
    of Eq. 45 with the locked axis' acceleration removed (the resting-contact rule of the
    stops), and still meets its own stops. The rotors (Eq. 9) are unaffected.
    """
    d = state_derivative_locked(x[0], x[1], x[2], x[3], x[4], x[5], u_m, u_t, p, tau_psi,
                                tau_phi, lock)
    for i in range(6):
        out[i] = d[i]


@inline_kernel
def state_derivative_locked(psi: float, phi: float, dpsi: float, dphi: float, w_m: float,
                            w_t: float, u_m: float, u_t: float, p, tau_psi: float,
                            tau_phi: float, lock: int):
    """dx/dt as a 6-tuple with axes pinned (the body of ``plant_rhs_locked``, on scalars)."""
    r_psi, r_phi, m11, _, m22, dw_m, dw_t = _eq45_terms(psi, phi, dpsi, dphi, w_m, w_t,
                                                        u_m, u_t, p, tau_psi, tau_phi)
    return _locked_derivative(psi, phi, dpsi, dphi, r_psi, r_phi, m11, m22, dw_m, dw_t, p,
                              lock)


@inline_kernel
def _locked_derivative(psi: float, phi: float, dpsi: float, dphi: float, r_psi: float,
                       r_phi: float, m11: float, m22: float, dw_m: float, dw_t: float, p,
                       lock: int):
    """dx/dt from the terms of Eq. 45 with the axes of ``lock`` pinned."""
    d_psi, d_phi, dd_psi, dd_phi = 0.0, 0.0, 0.0, 0.0
    if lock == LOCK_PSI:
        at_phi_stop = _on_stop(phi, dphi, p[P.phi_min], p[P.phi_max])
        dd_phi = _alone(phi, r_phi / m22, p[P.phi_min], p[P.phi_max], at_phi_stop)
        d_phi = 0.0 if at_phi_stop else dphi
    elif lock == LOCK_PHI:
        at_psi_stop = _on_stop(psi, dpsi, p[P.psi_min], p[P.psi_max])
        dd_psi = _alone(psi, r_psi / m11, p[P.psi_min], p[P.psi_max], at_psi_stop)
        d_psi = 0.0 if at_psi_stop else dpsi
    return d_psi, d_phi, dd_psi, dd_phi, dw_m, dw_t


@inline_kernel
def _rhs(x0: float, x1: float, x2: float, x3: float, x4: float, x5: float, u_m: float,
         u_t: float, p, tau_psi: float, tau_phi: float, lock: int):
    """dx/dt with the lock: one evaluation of Eq. 45's terms (one inlined copy per RK4
    stage), then the free or the locked derivative."""
    return _rhs_from(state_terms(x0, x1, x2, x3, x4, x5, p), x0, x1, x2, x3, x4, x5, u_m,
                     u_t, p, tau_psi, tau_phi, lock)


@inline_kernel
def _rhs_from(terms, x0: float, x1: float, x2: float, x3: float, x4: float, x5: float,
              u_m: float, u_t: float, p, tau_psi: float, tau_phi: float, lock: int):
    """``_rhs`` from the state's ``state_terms``."""
    r_psi, r_phi, m11, m12, m22, dw_m, dw_t = eq45_from_terms(terms, x2, x3, x4, u_m, u_t,
                                                              p, tau_psi, tau_phi)
    if lock == LOCK_NONE:
        return _free_derivative(x0, x1, x2, x3, r_psi, r_phi, m11, m12, m22, dw_m, dw_t, p)
    return _locked_derivative(x0, x1, x2, x3, r_psi, r_phi, m11, m22, dw_m, dw_t, p, lock)


@leaf_kernel
def _pushes_into_stop(angle: float, accel: float, lower: float, upper: float) -> bool:
    return (angle >= upper and accel > 0.0) or (angle <= lower and accel < 0.0)


@leaf_kernel
def _on_stop(angle: float, rate: float, lower: float, upper: float) -> bool:
    """Resting contact: on (or past) a stop and not moving away from it."""
    return (angle >= upper and rate >= 0.0) or (angle <= lower and rate <= 0.0)


@leaf_kernel
def _alone(angle: float, accel: float, lower: float, upper: float, on_stop: bool) -> float:
    """The acceleration of an axis moving by its own row of Eq. 45 (the other one held),
    held in turn if it rests on a stop and pushes into it."""
    if on_stop and _pushes_into_stop(angle, accel, lower, upper):
        return 0.0
    return accel


@leaf_kernel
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


@inline_kernel
def rk4_stage(stage: int, h: float, x0: float, x1: float, x2: float, x3: float, x4: float,
              x5: float, d0: float, d1: float, d2: float, d3: float, d4: float, d5: float,
              s0: float, s1: float, s2: float, s3: float, s4: float, s5: float, u_m: float,
              u_t: float, p, tau_psi: float, tau_phi: float, lock: int):
    """Stage ``stage`` (0-3) of a classic RK4 step of length h from (x0..x5): the stage's
    derivative d0..d5 and the running sum s0..s5 of k1 + 2 k2 + 2 k3 + k4, from those of
    the previous stage (ignored at stage 0), as one 12-tuple.

    The state of stages 1, 2 and 3 is x + (h/2) d, x + (h/2) d and x + h d; that of stage
    0 is x itself, selected (not x + 0 * d, which would turn -0.0 into 0.0). The sum is
    taken left to right, as ``rk4_step`` does (whose loop body this is): the batch's
    lanes (``simulation.lanes``) make one stage at a time for all runs."""
    f = h if stage == 3 else 0.5 * h
    first = stage == 0
    d0, d1, d2, d3, d4, d5 = _rhs(
        x0 if first else x0 + f * d0, x1 if first else x1 + f * d1,
        x2 if first else x2 + f * d2, x3 if first else x3 + f * d3,
        x4 if first else x4 + f * d4, x5 if first else x5 + f * d5,
        u_m, u_t, p, tau_psi, tau_phi, lock)
    if first:
        s0, s1, s2, s3, s4, s5 = d0, d1, d2, d3, d4, d5
    elif stage == 3:
        s0, s1, s2, s3, s4, s5 = s0 + d0, s1 + d1, s2 + d2, s3 + d3, s4 + d4, s5 + d5
    else:
        s0, s1, s2 = s0 + 2.0 * d0, s1 + 2.0 * d1, s2 + 2.0 * d2
        s3, s4, s5 = s3 + 2.0 * d3, s4 + 2.0 * d4, s5 + 2.0 * d5
    return d0, d1, d2, d3, d4, d5, s0, s1, s2, s3, s4, s5


NO_TERMS = (0.0,) * 21  # the first stage's terms when the caller has none (``rk4_step``)


@leaf_kernel
def rk4_step(x, u_m: float, u_t: float, p, tau_psi: float, tau_phi: float, h: float, work,
             lock: int = 0) -> None:
    """One classic RK4 step of length h (s) in place on x, then the stop impacts.

    ``lock`` pins axes (``LOCK_*``, see ``plant_rhs_locked``); ``work`` is no longer used
    and stays in the signature for the callers. ``rk4_step_from`` without the first
    stage's terms."""
    rk4_step_from(x, NO_TERMS, False, u_m, u_t, p, tau_psi, tau_phi, h, lock)


@leaf_kernel
def rk4_step_from(x, terms0, have_terms0: bool, u_m: float, u_t: float, p, tau_psi: float,
                  tau_phi: float, h: float, lock: int) -> None:
    """``rk4_step``, the first stage taking ``terms0`` (``state_terms`` at x with p) when
    ``have_terms0``: the closed loop computed them already for its controller.

    The stages live in scalars (``_rhs_from``, inlined: one copy in a loop over the
    stages, for compile time). Same operations, same order as the array form:
    x + (h/2) k1, x + (h/2) k2, x + h k3, x + h/6 (k1 + 2 k2 + 2 k3 + k4).

    The loop's body is ``rk4_stage`` written out: calling that inline kernel here takes
    2 s more to compile (a first run's cold start); ``tests/test_lanes.py`` compares the
    batch's lanes, which call ``rk4_stage``, with this step bit for bit.
    """
    x0, x1, x2, x3, x4, x5 = x[0], x[1], x[2], x[3], x[4], x[5]
    hh = 0.5 * h
    # the four stages in a loop, so that the inlined right-hand side is compiled once;
    # s0..s5 sum k1 + 2 k2 + 2 k3 + k4 left to right, as the written-out form did
    d0, d1, d2, d3, d4, d5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    s0, s1, s2, s3, s4, s5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for stage in range(4):
        # one call site of the inlined right-hand side: the stage's state is selected,
        # x itself at the first stage (not x + 0 * d, which would turn -0.0 into 0.0)
        f = h if stage == 3 else hh
        first = stage == 0
        y0 = x0 if first else x0 + f * d0
        y1 = x1 if first else x1 + f * d1
        y2 = x2 if first else x2 + f * d2
        y3 = x3 if first else x3 + f * d3
        y4 = x4 if first else x4 + f * d4
        y5 = x5 if first else x5 + f * d5
        terms = terms0 if first and have_terms0 else scalar_state_terms(y0, y1, y2, y3, y4,
                                                                        y5, p)
        d0, d1, d2, d3, d4, d5 = _rhs_from(terms, y0, y1, y2, y3, y4, y5, u_m, u_t, p,
                                           tau_psi, tau_phi, lock)
        if first:
            s0, s1, s2, s3, s4, s5 = d0, d1, d2, d3, d4, d5
        elif stage == 3:
            s0, s1, s2, s3, s4, s5 = s0 + d0, s1 + d1, s2 + d2, s3 + d3, s4 + d4, s5 + d5
        else:
            s0, s1, s2 = s0 + 2.0 * d0, s1 + 2.0 * d1, s2 + 2.0 * d2
            s3, s4, s5 = s3 + 2.0 * d3, s4 + 2.0 * d4, s5 + 2.0 * d5
    h6 = h / 6.0
    x[0] += h6 * s0
    x[1] += h6 * s1
    x[2] += h6 * s2
    x[3] += h6 * s3
    x[4] += h6 * s4
    x[5] += h6 * s5
    apply_stops(x, p)


@inline_kernel
def rk4_finish(x, h: float, s0: float, s1: float, s2: float, s3: float, s4: float,
               s5: float, p) -> None:
    """x <- x + h/6 (k1 + 2 k2 + 2 k3 + k4), then the stop impacts (``apply_stops``)."""
    h6 = h / 6.0
    x[0] += h6 * s0
    x[1] += h6 * s1
    x[2] += h6 * s2
    x[3] += h6 * s3
    x[4] += h6 * s4
    x[5] += h6 * s5
    apply_stops(x, p)
