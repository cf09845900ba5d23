"""cascade-robust: the paper's cascade (Eqs. 55-64) with disturbance observers that remove
the offsets a model error leaves.

The paper's law is a PD on an exact inversion: any torque the nominal model does not
predict ends as a steady offset (Eq. 63). This variant keeps Eqs. 55-64 and estimates,
each sample, what the nominal model gets wrong, in stages named for what they do (the
config groups their keys the same way):

1. Torque observers (one per axis). Eq. 45 with the nominal model and the
   *measured* rotor speeds leaves a lumped torque d = M q_ddot + D - E Omega (model error
   in M, D, E, the neglected reaction torques of Eq. 53, external torques). Its raw sample,
   by forward Euler over the last period [t_{k-1}, t_k],

       d_raw = M(q_{k-1}) (q_dot_k - q_dot_{k-1}) / dt + D(q_{k-1}, q_dot_{k-1})
               - E(q_{k-1}) Omega(omega_{k-1}),

   passes a first-order low-pass, d_hat <- d_hat + a (d_raw - d_hat), a = dt / (T + dt)
   (``observer_time`` T per axis, s), and Eq. 61 becomes
   Omega* = E^-1 [M gamma_m + D - d_hat]. With a constant d the estimate converges to d
   geometrically (factor 1 - a per sample) and the error obeys Eq. 63 with zero right
   side. Because the observer reads the measured Omega, not the commanded one, a
   saturated voltage does not corrupt it (no windup); d_hat is also clamped to
   +-``torque_limit`` (N m; 1 N m: on the weak-gravity plants of a ±10 % study, where
   l_T1 m_T1 changes sign, the gravity torque alone is 0.2-0.25 N m off).
   A torque error that changes along the reference (a friction or cable of another form
   than the model's, as the rate changes) is followed with a lag: a ramp rho t leaves
   rho T in d_hat, hence a tracking error. With ``observer_ramp`` the axis's observer is a
   critically damped second-order tracker of bandwidth 1 / T that also estimates the
   torque's rate r (``_track_ramp``), d_hat / d = (2 s / T + 1 / T^2) / (s + 1 / T)^2,
   which follows such a ramp without lag.
2. Rotor observers (one per rotor). The inner loop (Eqs. 55-56) inverts the nominal Eq. 9;
   an error in N or Gamma leaves omega != omega* in steady state, hence a thrust error that
   the torque observers do not see (it reads the actual omega). The same observer on Eq. 9,
   with the *applied* (saturated) voltage of the last period,

       d_raw,e = (omega_k - omega_{k-1}) / dt - N u_{k-1} - Gamma(omega_{k-1}),

   low-passed with ``rotor_observer_time`` (s; 0 switches it off), enters Eq. 55 as
   u = N^-1 [gamma_e - Gamma(omega) - d_hat_e], clamped to +-``rotor_limit`` (rad/s^2).
3. Integral action (optional) on e_q (``ki_m``, 1/s^3; zero by default), with
   back-calculation anti-windup: z_dot = e_q + (u - sat u) / ``aw_gain`` (V/rad) on the
   axis's own actuator (main -> pitch, tail -> yaw), and |z| <= ``integral_limit`` (rad s).
4. Reference feed-forward (optional): omega_dot* along the reference (erratum 6), as in
   cascade-plus but with the Coulomb term of D left out of the differenced reference demand:
   sgn(q_dot*) jumps at each reference velocity reversal, and its backward difference would
   be a one-sample spike of about 2 f_c / (E11 2 omega dt), i.e. 2.8 V on u_m.

5. Coulomb smoothing (optional) of the Coulomb term (``coulomb_band``, rad/s; 0, the
   default, keeps sgn as printed): sgn(v) -> clamp(v / band, -1, 1) in the law's D and in
   the observer's model. Holding a set point against a torque, the true sgn(q_dot) at q_dot
   ~ 0 makes a stick-slip limit cycle of 1e-4 rad on yaw with 0.02 V voltage steps; a band
   of 0.01 rad/s smooths the steps (1e-4 V) but raises the settled pitch error of the paper
   run from 0.53 to 0.71 mrad, so it is off by default.

6. Reaction-zero schedule (``reaction_zero`` z_0, rad/s; 0: off). The rotor
   reaction torques of Eq. 53 make the plant non-minimum phase: linearized at rotor speeds
   (omega_m, omega_t), a rotor-speed change dw gives the torque [E 2|omega| + K s] dw,
   K = [[0, k_gt], [k_gm cos psi, 0]], whose determinant has a right-half-plane root z
   (``reaction_zero``) that falls as sqrt(|omega_m| |omega_t|): 8-10 rad/s on the nominal
   plant at psi* = 0.6 rad, 3-4 rad/s when a weak-gravity plant runs both rotors at
   50-100 rad/s, and 0 at every rotor reversal. No feedback can move that zero, and a
   loop whose bandwidth reaches it goes unstable (the 0.9 Hz rotor oscillation of those
   plants). Each sample, lambda = clamp(z / z_0, ``zero_floor``, 1) with z at the measured
   psi and rotor speeds; the outer loop uses lambda K_D^m and lambda^2 K_P^m (its poles
   times lambda) and the torque observers' time constants are divided by lambda.
7. Reaction feed-forward (``reaction_feedforward``; needs ``feedforward``): Eq. 61 gets the
   reaction torques T(q, omega_dot*) of Eq. 53 of the feed-forward's omega_dot* (the
   reference feed-forward's, the nominal plant along the reference). Without it, a rotor
   that speeds up or slows down along the reference leaves an unmodelled torque k_gm cos psi
   omega_dot_m on yaw (k_gt omega_dot_t on pitch) that the observers, which model it, never
   remove: 1-6 mrad of yaw offset. Pure feed-forward, so the loop's stability is unchanged.
   Each torque is clamped to +-``reaction_limit`` (N m): the slow reference needs under 1e-3
   N m, while a 0.5 s step asks for 0.02 N m that only lengthens the saturation (0.97 s
   instead of 0.84 s on step-phi).

8. Predictive stage (``horizon`` > 0, s): a supervised receding horizon
   (``twinrotor.control.horizon``) for the plants where the law (the stages above) still
   misses (the weak-gravity plants of a ±10 % study, whose main-rotor reaction torque on yaw makes
   the loop oscillate at rotor reversals). The law runs as above until the supervisor
   sees, at t >= ``supervise_after`` (s), either angle's error above ``switch_error``
   (rad) while the law's voltage has not saturated for ``saturation_hold`` s (where the
   voltage limit is the cause, planning only makes it worse). From then on, every
   ``segment`` s the voltages are re-planned over ``horizon`` s on the nominal model plus
   four learnt acceleration offsets, with the reference extrapolated from the present
   sample, and held over the segment. The switch is bumpless: the first plan starts from
   the law's voltage held and the offsets from the observers' estimates, M(q)^-1 d_hat on
   the axes and d_hat_e on the rotors. The observers keep running on the applied voltage,
   and the stage stays on to the end of the run, unless either error exceeds
   ``fallback_error`` (rad): then the law takes over again, for good (a plan on a model
   that cannot predict the plant, for example pinned at a stop, would only drift).
   Settings: ``model_step`` (s), ``error_every``, ``smooth_weight`` (rad/V),
   ``iterations``, ``offset_gain``; see the horizon module. Each re-plan costs about
   6 ms of computing (a 3 s horizon, 3 iterations; benchmarks/bench_plan.py). With
   ``plan_latency`` > 0 a re-plan is *deferred*: asked for at the segment's start (its
   inputs into the request slots), computed (``compute_request``), and adopted
   ``plan_latency`` later, the loop holding the last plan's next segment meanwhile; on a
   real-time rig (``EXTERNAL``) the runner computes the requests in a thread beside its
   loop (``rig.planner``), so the loop never waits, and the simulation with the same
   latency predicts what the rig does.
9. Gravity fit for the planning model (``fit_gravity``). On the plants the predictive
   stage alone still missed, the constant pitch offset was not the trouble: their gravity torque
   g (l_T1 m_T1 cos psi + l_T2 m_T2 sin psi) of Eq. 51 has another *slope*. l_T1 m_T1 is
   a difference of moments (Eq. 18): over the 1000 plants of the ±10 % study it lies
   between -0.78 and 3.0 times the nominal (74 plants have the other sign), and on the
   missed plants dG/dpsi at psi = 0.5 rad is 1.8-2.2 times the nominal. A model with the
   nominal stiffness plans the wrong pitch response. From the first sample, each raw
   lumped pitch torque of the torque observer (clamped to +-``torque_limit``; none within
   ``STOP_MARGIN`` of a pitch stop) enters a least-squares fit of
   d = -g (dlm_T1 cos psi + dlm_T2 sin psi), the gravity error's own form, weighted by
   dt and regularised towards the nominal (``GRAVITY_RIDGE``). At the hand-over the fit
   is solved once, and kept only if the pitch angles seen so far determine both
   coefficients (``_solve_gravity``). The horizon then plans on the nominal parameters
   with lm_T1, lm_T2 moved by the fit (``planning_model``), and its first pitch offset
   is d_hat less the fitted part. The law's own transient (pitch from rest to psi*) is
   the excitation the fit needs; the law itself does not use the fit.

Gains vector: the cascade's six (kp_e, kd_m, kp_m pairs), then the pairs observer_time,
rotor_observer_time, ki_m, aw_gain, then torque_limit, rotor_limit, integral_limit, the
feed-forward flag, the error_limit pair, coulomb_band, reaction_zero, zero_floor, the
reaction_feedforward flag and reaction_limit, then the predictive stage's horizon, segment,
model_step, error_every, smooth_weight, iterations, offset_gain, supervise_after, switch_error,
saturation_hold and fallback_error, the gravity fit's fit_gravity flag, plan_latency, and the
observer_ramp pair (``GAINS_SIZE`` entries, indices below).
``error_limit`` (rad): K_P^m of Eq. 62 acts on e_q clamped to +-error_limit (a
saturated PD): large initial errors then ask for a bounded acceleration instead of driving
both rotors into a saturated limit cycle.

Internal state ``cstate`` (slots named below; zero at t = 0):
``D_PSI, D_PHI`` torque estimates d_hat (N m); ``DE_M, DE_T`` rotor estimates
d_hat_e (rad/s^2); ``Z_PSI, Z_PHI`` integrals of e_q (rad s); ``PSI_PREV .. OMT_PREV`` the
measured state of the previous sample; ``UM_PREV, UT_PREV`` the applied (saturated)
voltages of the previous sample (V); ``WRM_PREV, WRT_PREV`` the reference omega* of the
feed-forward (rad/s); ``STARTED`` 1 once a sample has been taken; the predictive stage's
``PREDICTING`` (1 once the horizon has taken over, ``HANDED_BACK`` after a fall-back),
``COUNTDOWN`` (samples to the next re-plan), ``LAST_SATURATED`` (s), ``UM_HOLD, UT_HOLD``
(the held pair, V), the offsets at ``ACC``, the predicted state at ``PREDICTED``, the
plan at ``PLAN`` (up to ``MAX_SEGMENTS`` segments), and the gravity fit's normal equations at
``GRAVITY_SUMS`` and solution [dlm_T1, dlm_T2] (kg m) at ``GRAVITY_FIT``, and the torque
observers' rate estimates (N m/s, with ``observer_ramp``) at ``TORQUE_RATE``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from twinrotor.control.cascade import (
    KD_M_PHI,
    KD_M_PSI,
    KP_M_PHI,
    KP_M_PSI,
    inner_loop,
    mechanical_demand,
)
from twinrotor.control.horizon import replan
from twinrotor.model import layout as P
from twinrotor.model.electrical import gamma_terms
from twinrotor.model.inverse import solve_rotor_speeds
from twinrotor.model.mechanical import (
    _sign,
    cable_and_reaction_torque,
    coriolis_matrix,
    friction_with_sign,
    gravity_torque,
    gyroscopic_scale,
    input_matrix,
    mass_matrix,
    rotor_loads,
    switching_friction,
)
from twinrotor.model.trig import sin_cos

# gains vector (after the cascade's six entries, see cascade.KP_E_M ...)
T_OBS_PSI, T_OBS_PHI, T_ROT_M, T_ROT_T, KI_PSI, KI_PHI, AW_PSI, AW_PHI = range(6, 14)
TORQUE_LIMIT, ROTOR_LIMIT, INTEGRAL_LIMIT, FEEDFORWARD, ELIM_PSI, ELIM_PHI = range(14, 20)
COULOMB_BAND, ZERO_REF, ZERO_FLOOR, REACTION_FF, REACTION_LIMIT = range(20, 25)
HORIZON, SEGMENT, MODEL_STEP, ERROR_EVERY, SMOOTH_WEIGHT, ITERATIONS = range(25, 31)
OFFSET_GAIN, SUPERVISE_AFTER, SWITCH_ERROR, SATURATION_HOLD, FALLBACK_ERROR = range(31, 36)
FIT_GRAVITY = 36
PLAN_LATENCY = 37
RAMP_PSI, RAMP_PHI = 38, 39  # observer_ramp flags
GAINS_SIZE = 40

# cstate slots
D_PSI, D_PHI, DE_M, DE_T, Z_PSI, Z_PHI = range(6)
PSI_PREV, PHI_PREV, DPSI_PREV, DPHI_PREV, OMM_PREV, OMT_PREV = range(6, 12)
UM_PREV, UT_PREV, WRM_PREV, WRT_PREV, STARTED = range(12, 17)
# predictive stage: the supervisor and the receding horizon
PREDICTING, COUNTDOWN, LAST_SATURATED, UM_HOLD, UT_HOLD = range(17, 22)
ACC = 22  # four acceleration offsets [pitch, yaw, main rotor, tail rotor]
PREDICTED = 26  # the model's state one segment ahead (six slots)
PLAN = 32  # the plan z = [u_m of each segment, u_t of each segment]
MAX_SEGMENTS = 80
# gravity fit: its sums [A11, A12, A22, b1, b2], then its result [dlm_T1, dlm_T2]
GRAVITY_SUMS = PLAN + 2 * MAX_SEGMENTS
GRAVITY_FIT = GRAVITY_SUMS + 5
# the torque observers' rate estimates (N m/s) [pitch, yaw], with observer_ramp
TORQUE_RATE = GRAVITY_FIT + 2
# a re-plan deferred by plan_latency (or computed beside a real-time loop): the request's
# inputs, and the pending plan, offsets and prediction until they are adopted
PLAN_STATE = TORQUE_RATE + 2  # NO_PLAN, PLAN_REQUESTED or PLAN_READY
PLAN_AGE = PLAN_STATE + 1  # samples since the request
EXTERNAL = PLAN_AGE + 1  # 1: the caller computes requested plans (``compute_request``)
REQ_X = EXTERNAL + 1  # six: the state at the request
REQ_REF = REQ_X + 6  # six: the reference sample at the request
REQ_ULAST = REQ_REF + 6  # two: the pair held over the segment before it
REQ_FIRST = REQ_ULAST + 2  # 1: the stage's first plan
PEND_ACC = REQ_FIRST + 1  # four
PEND_PRED = PEND_ACC + 4  # six
PEND_PLAN = PEND_PRED + 6  # 2 MAX_SEGMENTS
STATE_SLOTS = PEND_PLAN + 2 * MAX_SEGMENTS
NO_PLAN, PLAN_REQUESTED, PLAN_READY = 0.0, 1.0, 2.0
GRAVITY_RIDGE = 1.0  # (N m / (kg m))^2 s: prior weight of the nominal gravity in the gravity fit
STOP_MARGIN = 0.02  # rad: samples this close to a pitch stop stay out of the fit
HANDED_BACK = 2.0  # PREDICTING after a fall-back to the law
STATUS_SEGMENT = 2  # the segment is not a whole number of sampling periods


@njit(cache=True, error_model="numpy")
def _clamp(v: float, limit: float) -> float:
    return min(max(v, -limit), limit)


@njit(cache=True, error_model="numpy")
def _lowpass(cstate, slot: int, raw: float, tc: float, limit: float, dt: float) -> None:
    """cstate[slot] <- clamp(cstate[slot] + dt / (tc + dt) (raw - cstate[slot])); tc = 0: off."""
    if tc > 0.0:
        cstate[slot] = _clamp(cstate[slot] + dt / (tc + dt) * (raw - cstate[slot]), limit)


@njit(cache=True, error_model="numpy")
def _track_ramp(cstate, slot: int, rate_slot: int, raw: float, tc: float, limit: float,
                dt: float) -> None:
    """One step of the second-order torque observer (``observer_ramp``), an alpha-beta
    tracker with the bandwidth 1 / tc (rad/s, critically damped; tc = 0: off):

        d_pred = d + dt r,  e = raw - d_pred,
        d <- clamp(d_pred + 2 w dt e, limit),  r <- clamp(r + w^2 dt e, w limit),  w = 1 / tc.

    Continuous, d_hat / d = (2 w s + w^2) / (s + w)^2: a torque error that changes as a ramp
    rho t is followed without lag, where the first-order observer lags it by rho tc."""
    if tc > 0.0:
        w = 1.0 / tc
        predicted = cstate[slot] + dt * cstate[rate_slot]
        e = raw - predicted
        cstate[slot] = _clamp(predicted + 2.0 * w * dt * e, limit)
        cstate[rate_slot] = _clamp(cstate[rate_slot] + w * w * dt * e, w * limit)


@njit(cache=True, error_model="numpy")
def _torque_observer(cstate, axis: int, raw: float, gains, lam: float, dt: float) -> None:
    """The torque observer of ``axis`` (0 pitch, 1 yaw): first order, or the ramp tracker
    with ``observer_ramp``; its time constant divided by ``lam`` (reaction-zero schedule)."""
    tc = gains[T_OBS_PSI + axis] / lam
    if gains[RAMP_PSI + axis] != 0.0:
        _track_ramp(cstate, D_PSI + axis, TORQUE_RATE + axis, raw, tc, gains[TORQUE_LIMIT], dt)
    else:
        _lowpass(cstate, D_PSI + axis, raw, tc, gains[TORQUE_LIMIT], dt)


@njit(cache=True, error_model="numpy")
def smooth_sign(v: float, band: float) -> float:
    """clamp(v / band, -1, 1), or sgn(v) (sgn(0) = 0) when band is 0 (Coulomb smoothing)."""
    if band > 0.0:
        return _clamp(v / band, 1.0)
    return _sign(v)


@njit(cache=True, error_model="numpy")
def smooth_friction(dpsi: float, dphi: float, p, band: float):
    """F(q_dot) of Eq. 52 (with the model's structural friction terms) with sgn(v)
    replaced by ``smooth_sign(v, band)`` (Coulomb smoothing), N m."""
    return friction_with_sign(dpsi, dphi, smooth_sign(dpsi, band), smooth_sign(dphi, band), p)


@njit(cache=True, error_model="numpy")
def switching_parts(dpsi: float, dphi: float, p):
    """The sizes of the friction that switches with sgn on each axis (Coulomb plus
    Stribeck, ``mechanical.switching_friction``), N m."""
    return (switching_friction(dpsi, p[P.f_cpsi], p[P.f_spsi], p[P.v_spsi]),
            switching_friction(dphi, p[P.f_cphi], p[P.f_sphi], p[P.v_sphi]))


@njit(cache=True, error_model="numpy")
def lumped_torque(q_prev, dq_now, dt: float, om_m: float, om_t: float, dom_m: float,
                  dom_t: float, p, band: float):
    """Raw lumped torque over the last period (torque observers): M dq/dt + D + T_r - E Omega.

    Evaluated at t_{k-1}: ``q_prev`` = [psi, phi, dpsi, dphi] and om_m, om_t (rad/s) at
    t_{k-1}; ``dq_now`` = (dpsi, dphi) at t_k; dom_m, dom_t (rad/s^2) the measured rotor
    accelerations over the period, for the reaction torques T_r of Eq. 53; ``band``
    (rad/s) that of the smoothed Coulomb term. Returns (d_psi, d_phi) in N m
    (Eqs. 45-60).
    """
    psi, phi, dpsi, dphi = q_prev[0], q_prev[1], q_prev[2], q_prev[3]
    s, c = sin_cos(psi)
    m11, m12, m22 = mass_matrix(s, c, p)
    _, c12, c21, c22 = coriolis_matrix(s, c, dpsi, dphi, p)
    f_psi, f_phi = smooth_friction(dpsi, dphi, p, band)
    t_psi, t_phi = cable_and_reaction_torque(c, phi, om_m, dom_m, dom_t, p)
    e11, e12, e21, e22 = input_matrix(c, om_m >= 0.0, om_t >= 0.0, p)
    e11 = e11 * gyroscopic_scale(c, dphi, p)
    big_m, big_t = rotor_loads(om_m, om_t, p)
    a_psi = (dq_now[0] - dpsi) / dt
    a_phi = (dq_now[1] - dphi) / dt
    d_psi = m11 * a_psi + m12 * a_phi + c12 * dphi + gravity_torque(s, c, p) + f_psi + t_psi
    d_phi = m12 * a_psi + m22 * a_phi + c21 * dpsi + c22 * dphi + f_phi + t_phi
    return d_psi - (e11 * big_m + e12 * big_t), d_phi - (e21 * big_m + e22 * big_t)


@njit(cache=True, error_model="numpy")
def _update_observers(x, gains, p, cstate, dt: float, lam: float) -> None:
    """Torque and rotor observers: one low-pass step of each observer from the last period's
    data; the torque observers' time constants are divided by ``lam`` (reaction-zero schedule)."""
    q_prev = cstate[PSI_PREV:PSI_PREV + 4]
    dom_m = (x[4] - cstate[OMM_PREV]) / dt
    dom_t = (x[5] - cstate[OMT_PREV]) / dt
    raw_psi, raw_phi = lumped_torque(q_prev, x[2:4], dt, cstate[OMM_PREV], cstate[OMT_PREV],
                                     dom_m, dom_t, p, gains[COULOMB_BAND])
    _torque_observer(cstate, 0, raw_psi, gains, lam, dt)
    if gains[FIT_GRAVITY] != 0.0:
        _accumulate_gravity(q_prev[0], _clamp(raw_psi, gains[TORQUE_LIMIT]), p, cstate, dt)
    _torque_observer(cstate, 1, raw_phi, gains, lam, dt)
    g_m, g_t = gamma_terms(cstate[OMM_PREV], cstate[OMT_PREV], p)
    raw_m = dom_m - p[P.n_m] * cstate[UM_PREV] - g_m
    raw_t = dom_t - p[P.n_t] * cstate[UT_PREV] - g_t
    _lowpass(cstate, DE_M, raw_m, gains[T_ROT_M], gains[ROTOR_LIMIT], dt)
    _lowpass(cstate, DE_T, raw_t, gains[T_ROT_T], gains[ROTOR_LIMIT], dt)


@njit(cache=True, error_model="numpy")
def _feedforward(x, ref, gains, p, cstate, dt: float):
    """Reference feed-forward: omega_dot* along the reference, Coulomb term excluded
    (rad/s^2 each)."""
    xr = np.zeros(6)
    for i in range(4):
        xr[i] = ref[i]
    wr_psi, wr_phi, _, _ = mechanical_demand(xr, ref, gains, p, 0.0, 0.0)
    sw_psi, sw_phi = switching_parts(ref[2], ref[3], p)
    wr_psi -= sw_psi * _sign(ref[2])
    wr_phi -= sw_phi * _sign(ref[3])
    wr_m, wr_t, _ = solve_rotor_speeds(ref[0], ref[3], wr_psi, wr_phi, x[4], x[5], p)
    ff_m, ff_t = 0.0, 0.0
    if cstate[STARTED] != 0.0:
        ff_m = (wr_m - cstate[WRM_PREV]) / dt
        ff_t = (wr_t - cstate[WRT_PREV]) / dt
    cstate[WRM_PREV], cstate[WRT_PREV] = wr_m, wr_t
    return ff_m, ff_t


@njit(cache=True, error_model="numpy")
def reaction_zero(psi: float, om_m: float, om_t: float, p) -> float:
    """The right-half-plane zero of the rotor reaction torques (reaction-zero schedule), rad/s.

    Linearized at rotor speeds (om_m, om_t), the torque of a rotor-speed change is
    B(s) dw = [B0 + K s] dw, B0 = E(q) diag(2|omega_m|, 2|omega_t|) (Eq. 48; B0_21 with
    the structural linear reaction's -C_Rm_lin cos psi) and
    K = [[0, k_gt], [k_gm cos psi, 0]] (Eq. 53): det B(s) = det B0 - b s - k_gt k_gm cos psi
    s^2 with b = B0_12 k_gm cos psi + B0_21 k_gt, whose positive root is returned (inf when
    k_gt k_gm cos psi <= 0: no such zero). It falls as sqrt(|omega_m| |omega_t|).
    """
    c = sin_cos(psi)[1]
    e11, e12, e21, e22 = input_matrix(c, om_m >= 0.0, om_t >= 0.0, p)
    # dOmega/domega = 2 |omega| + b (the linear rotor loads, zero by default)
    dl_m = 2.0 * abs(om_m) + (p[P.b_m_pos] if om_m >= 0.0 else p[P.b_m_neg])
    dl_t = 2.0 * abs(om_t) + (p[P.b_t_pos] if om_t >= 0.0 else p[P.b_t_neg])
    b11, b21 = dl_m * e11, dl_m * e21 - p[P.C_Rm_lin] * c
    b12, b22 = dl_t * e12, dl_t * e22
    k12, k21 = p[P.k_gt], p[P.k_gm] * c
    cc = k12 * k21
    if cc <= 0.0:
        return math.inf
    det0 = b11 * b22 - b12 * b21
    b = b12 * k21 + b21 * k12
    return (-b + math.sqrt(max(b * b + 4.0 * cc * det0, 0.0))) / (2.0 * cc)


@njit(cache=True, error_model="numpy")
def schedule_factor(x, gains, p) -> float:
    """lambda = clamp(z / zero_ref, zero_floor, 1) (reaction-zero schedule); 1 when
    zero_ref is 0."""
    z_ref = gains[ZERO_REF]
    if z_ref <= 0.0:
        return 1.0
    z = reaction_zero(x[0], x[4], x[5], p)
    return min(1.0, max(gains[ZERO_FLOOR], z / z_ref))


@njit(cache=True, error_model="numpy")
def _accumulate_gravity(psi: float, raw_psi: float, p, cstate, dt: float) -> None:
    """Gravity fit: one sample of the least-squares fit of the raw pitch torque (N m) to the
    gravity error -g (dlm_T1 cos psi + dlm_T2 sin psi) of Eq. 51 (``GRAVITY_SUMS``: the
    normal equations, each sample weighted by dt). Samples near a pitch stop are left out:
    there the raw torque holds the stop's reaction."""
    if psi <= p[P.psi_min] + STOP_MARGIN or psi >= p[P.psi_max] - STOP_MARGIN:
        return
    s, c = sin_cos(psi)
    f1, f2 = -p[P.g] * c, -p[P.g] * s
    cstate[GRAVITY_SUMS] += dt * f1 * f1
    cstate[GRAVITY_SUMS + 1] += dt * f1 * f2
    cstate[GRAVITY_SUMS + 2] += dt * f2 * f2
    cstate[GRAVITY_SUMS + 3] += dt * f1 * raw_psi
    cstate[GRAVITY_SUMS + 4] += dt * f2 * raw_psi


@njit(cache=True, error_model="numpy")
def _solve_gravity(cstate) -> None:
    """Gravity fit: [dlm_T1, dlm_T2] (kg m) into ``GRAVITY_FIT``, ridge-regularised towards the
    nominal gravity (``GRAVITY_RIDGE``). Zero (the nominal gravity) unless the data
    outweigh that prior in every direction, that is unless the smaller eigenvalue of
    their normal matrix exceeds ``GRAVITY_RIDGE``: held at one angle, a constant torque
    and a gravity error look alike, and only pitch angles spread over the law's phase
    tell the slope."""
    a11, a12, a22 = cstate[GRAVITY_SUMS], cstate[GRAVITY_SUMS + 1], cstate[GRAVITY_SUMS + 2]
    smaller = 0.5 * (a11 + a22) - math.sqrt(0.25 * (a11 - a22) ** 2 + a12 * a12)
    if not smaller > GRAVITY_RIDGE:
        cstate[GRAVITY_FIT] = cstate[GRAVITY_FIT + 1] = 0.0
        return
    a11 += GRAVITY_RIDGE
    a22 += GRAVITY_RIDGE
    b1, b2 = cstate[GRAVITY_SUMS + 3], cstate[GRAVITY_SUMS + 4]
    det = a11 * a22 - a12 * a12
    cstate[GRAVITY_FIT] = (a22 * b1 - a12 * b2) / det
    cstate[GRAVITY_FIT + 1] = (a11 * b2 - a12 * b1) / det


@njit(cache=True, error_model="numpy")
def planning_model(p, cstate):
    """The horizon's model: the nominal parameters, with the gravity fit's result."""
    model = p.copy()
    model[P.lm_T1] += cstate[GRAVITY_FIT]
    model[P.lm_T2] += cstate[GRAVITY_FIT + 1]
    return model


@njit(cache=True, error_model="numpy")
def _offsets_from_observers(x, p, cstate) -> None:
    """The horizon's first acceleration offsets from the law's torque and rotor observers:
    M(q)^-1 d on the axes and d_hat_e on the rotors, where d is d_hat (= M q_ddot + D -
    E Omega) less the gravity error the planning model already holds (gravity fit); ``p`` is
    the planning model."""
    s, c = sin_cos(x[0])
    m11, m12, m22 = mass_matrix(s, c, p)
    det = m11 * m22 - m12 * m12
    d_psi = cstate[D_PSI] + p[P.g] * (cstate[GRAVITY_FIT] * c + cstate[GRAVITY_FIT + 1] * s)
    cstate[ACC] = (m22 * d_psi - m12 * cstate[D_PHI]) / det
    cstate[ACC + 1] = (m11 * cstate[D_PHI] - m12 * d_psi) / det
    cstate[ACC + 2], cstate[ACC + 3] = cstate[DE_M], cstate[DE_T]


@njit(cache=True, error_model="numpy")
def _predictive(t: float, x, ref, gains, p, cstate, dt: float, u_m: float, u_t: float):
    """Predictive stage: the supervisor and the receding horizon. Returns (u_m, u_t, status): the
    law's voltages until the horizon takes over, then the plan's, held over each segment."""
    u_max = p[P.u_max]
    mode = cstate[PREDICTING]
    error = max(abs(x[0] - ref[0]), abs(x[1] - ref[1]))
    if mode == HANDED_BACK:
        return u_m, u_t, 0
    if mode == 1.0 and error > gains[FALLBACK_ERROR]:  # the horizon is losing the plant
        cstate[PREDICTING] = HANDED_BACK
        return u_m, u_t, 0
    if mode == 0.0:
        if abs(u_m) > u_max or abs(u_t) > u_max:
            cstate[LAST_SATURATED] = t
        if not (t >= gains[SUPERVISE_AFTER] and error > gains[SWITCH_ERROR]
                and t - cstate[LAST_SATURATED] >= gains[SATURATION_HOLD]):
            return u_m, u_t, 0
        periods = round(gains[SEGMENT] / dt)
        if periods < 1 or abs(periods * dt - gains[SEGMENT]) > 1e-9 * gains[SEGMENT]:
            return u_m, u_t, STATUS_SEGMENT
        cstate[PREDICTING] = 1.0
        n_seg = round(gains[HORIZON] / gains[SEGMENT])
        us_m, us_t = _clamp(u_m, u_max), _clamp(u_t, u_max)
        cstate[PLAN:PLAN + n_seg] = us_m  # the law's voltage, held, as the first guess
        cstate[PLAN + n_seg:PLAN + 2 * n_seg] = us_t
        cstate[UM_HOLD], cstate[UT_HOLD] = us_m, us_t
        cstate[COUNTDOWN] = 0.0
        if gains[FIT_GRAVITY] != 0.0:
            _solve_gravity(cstate)
        _offsets_from_observers(x, planning_model(p, cstate), cstate)
        first = True
    else:
        first = False
    n_seg = round(gains[HORIZON] / gains[SEGMENT])
    deferred = gains[PLAN_LATENCY] > 0.0 or cstate[EXTERNAL] != 0.0
    if cstate[COUNTDOWN] <= 0.0:
        if not deferred:  # the plan in the sample it is asked for
            z = cstate[PLAN:PLAN + 2 * n_seg]
            u_last = np.array([cstate[UM_HOLD], cstate[UT_HOLD]])
            replan(x, ref, planning_model(p, cstate), z, cstate[ACC:ACC + 4],
                   cstate[PREDICTED:PREDICTED + 6], u_last, n_seg,
                   round(gains[SEGMENT] / gains[MODEL_STEP]), round(gains[ERROR_EVERY]),
                   gains[MODEL_STEP], gains[SMOOTH_WEIGHT], round(gains[ITERATIONS]),
                   gains[OFFSET_GAIN], first)
            cstate[UM_HOLD], cstate[UT_HOLD] = z[0], z[n_seg]
        elif cstate[PLAN_STATE] == NO_PLAN:  # ask, and hold the last plan's next segment
            _request(x, ref, cstate, n_seg, first)
            if not first and n_seg > 1:
                cstate[UM_HOLD], cstate[UT_HOLD] = cstate[PLAN + 1], cstate[PLAN + n_seg + 1]
            if cstate[EXTERNAL] == 0.0:
                compute_request(cstate, gains, p)
        cstate[COUNTDOWN] = round(gains[SEGMENT] / dt)
    if deferred and cstate[PLAN_STATE] != NO_PLAN:
        latency = round(gains[PLAN_LATENCY] / dt)
        if cstate[PLAN_STATE] == PLAN_READY and cstate[PLAN_AGE] >= latency:
            _adopt(cstate, n_seg)
        else:
            cstate[PLAN_AGE] += 1.0
    cstate[COUNTDOWN] -= 1.0
    return cstate[UM_HOLD], cstate[UT_HOLD], 0


@njit(cache=True, error_model="numpy")
def _request(x, ref, cstate, n_seg: int, first: bool) -> None:
    """A re-plan's inputs into the request slots, the current plan, offsets and
    prediction copied to the pending ones (which the re-plan then moves)."""
    cstate[REQ_X:REQ_X + 6] = x[:6]
    cstate[REQ_REF:REQ_REF + 6] = ref[:6]
    cstate[REQ_ULAST], cstate[REQ_ULAST + 1] = cstate[UM_HOLD], cstate[UT_HOLD]
    cstate[REQ_FIRST] = 1.0 if first else 0.0
    cstate[PEND_ACC:PEND_ACC + 4] = cstate[ACC:ACC + 4]
    cstate[PEND_PRED:PEND_PRED + 6] = cstate[PREDICTED:PREDICTED + 6]
    cstate[PEND_PLAN:PEND_PLAN + 2 * n_seg] = cstate[PLAN:PLAN + 2 * n_seg]
    cstate[PLAN_STATE], cstate[PLAN_AGE] = PLAN_REQUESTED, 0.0


@njit(cache=True, error_model="numpy", nogil=True)
def compute_request(cstate, gains, p) -> None:
    """The requested re-plan (``replan`` on the request and pending slots), marked ready.

    Releases the GIL: a real-time loop runs it in a thread of its own on a copy of
    ``cstate`` (``rig.planner``) and hands the pending slots back."""
    n_seg = round(gains[HORIZON] / gains[SEGMENT])
    replan(cstate[REQ_X:REQ_X + 6], cstate[REQ_REF:REQ_REF + 6], planning_model(p, cstate),
           cstate[PEND_PLAN:PEND_PLAN + 2 * n_seg], cstate[PEND_ACC:PEND_ACC + 4],
           cstate[PEND_PRED:PEND_PRED + 6], cstate[REQ_ULAST:REQ_ULAST + 2].copy(), n_seg,
           round(gains[SEGMENT] / gains[MODEL_STEP]), round(gains[ERROR_EVERY]),
           gains[MODEL_STEP], gains[SMOOTH_WEIGHT], round(gains[ITERATIONS]),
           gains[OFFSET_GAIN], cstate[REQ_FIRST] != 0.0)
    cstate[PLAN_STATE] = PLAN_READY


@njit(cache=True, error_model="numpy")
def _adopt(cstate, n_seg: int) -> None:
    """The pending plan, offsets and prediction become the current ones; hold its first
    segment's pair for the rest of the segment."""
    cstate[PLAN:PLAN + 2 * n_seg] = cstate[PEND_PLAN:PEND_PLAN + 2 * n_seg]
    cstate[ACC:ACC + 4] = cstate[PEND_ACC:PEND_ACC + 4]
    cstate[PREDICTED:PREDICTED + 6] = cstate[PEND_PRED:PEND_PRED + 6]
    cstate[UM_HOLD], cstate[UT_HOLD] = cstate[PLAN], cstate[PLAN + n_seg]
    cstate[PLAN_STATE] = NO_PLAN


@njit(cache=True, error_model="numpy", _nrt=True)  # allocates (_feedforward)
def cascade_robust_law(t: float, x, ref, gains, p, cstate, dt: float, diag):
    """Eqs. 55-64 with the observers, integrators and feed-forward of the module
    docstring, and the predictive stage's supervised horizon (which reads the sample's time t, s):
    (u_m, u_t, status) before saturation.

    ``diag`` receives [omega_m*, omega_t*, gamma_psi, gamma_phi].
    """
    lam = schedule_factor(x, gains, p)
    if cstate[STARTED] != 0.0:
        _update_observers(x, gains, p, cstate, dt, lam)
    e_psi, e_phi = x[0] - ref[0], x[1] - ref[1]
    # reaction-zero schedule:
    # gamma_m = q_ddot* - lam K_D (q_dot - q_dot*) - lam^2 K_P clamp(e_q), written
    # as the extra term of mechanical_demand, which applies K_D and K_P unscaled
    l2 = lam * lam
    x_psi = gains[KP_M_PSI] * (e_psi - l2 * _clamp(e_psi, gains[ELIM_PSI])) + (
        1.0 - lam) * gains[KD_M_PSI] * (x[2] - ref[2])
    x_phi = gains[KP_M_PHI] * (e_phi - l2 * _clamp(e_phi, gains[ELIM_PHI])) + (
        1.0 - lam) * gains[KD_M_PHI] * (x[3] - ref[3])
    w_psi, w_phi, g_psi, g_phi = mechanical_demand(
        x, ref, gains, p, x_psi - gains[KI_PSI] * cstate[Z_PSI],
        x_phi - gains[KI_PHI] * cstate[Z_PHI],
    )
    band = gains[COULOMB_BAND]
    if band > 0.0:
        sw_psi, sw_phi = switching_parts(x[2], x[3], p)
        w_psi += sw_psi * (smooth_sign(x[2], band) - _sign(x[2]))
        w_phi += sw_phi * (smooth_sign(x[3], band) - _sign(x[3]))
    ff_m, ff_t = 0.0, 0.0
    if gains[FEEDFORWARD] != 0.0:
        ff_m, ff_t = _feedforward(x, ref, gains, p, cstate, dt)
        # reaction feed-forward: T(q, omega_dot*) of Eq. 53 along the reference
        if gains[REACTION_FF] != 0.0:
            w_psi -= _clamp(p[P.k_gt] * ff_t, gains[REACTION_LIMIT])
            w_phi -= _clamp(p[P.k_gm] * sin_cos(x[0])[1] * ff_m, gains[REACTION_LIMIT])
    w_m_ref, w_t_ref, status = solve_rotor_speeds(
        x[0], x[3], w_psi - cstate[D_PSI], w_phi - cstate[D_PHI], x[4], x[5], p
    )
    u_m, u_t = inner_loop(x[4], x[5], w_m_ref, w_t_ref, gains, p,
                          ff_m - cstate[DE_M], ff_t - cstate[DE_T])  # fmt: skip
    if gains[HORIZON] > 0.0 and status == 0:
        u_m, u_t, status = _predictive(t, x, ref, gains, p, cstate, dt, u_m, u_t)
    u_max = p[P.u_max]
    us_m, us_t = _clamp(u_m, u_max), _clamp(u_t, u_max)
    lim = gains[INTEGRAL_LIMIT]
    if gains[KI_PSI] > 0.0:
        z = cstate[Z_PSI] + dt * (x[0] - ref[0] + (u_m - us_m) / gains[AW_PSI])
        cstate[Z_PSI] = _clamp(z, lim)
    if gains[KI_PHI] > 0.0:
        z = cstate[Z_PHI] + dt * (x[1] - ref[1] + (u_t - us_t) / gains[AW_PHI])
        cstate[Z_PHI] = _clamp(z, lim)
    for i in range(4):
        cstate[PSI_PREV + i] = x[i]
    cstate[OMM_PREV], cstate[OMT_PREV] = x[4], x[5]
    cstate[UM_PREV], cstate[UT_PREV] = us_m, us_t
    cstate[STARTED] = 1.0
    diag[0], diag[1], diag[2], diag[3] = w_m_ref, w_t_ref, g_psi, g_phi
    return u_m, u_t, status
