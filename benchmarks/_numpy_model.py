"""The TRMS closed loop written the way a user would write it today: plain Python + NumPy.

A *baseline* for ``bench_speed.py``, not package code: nothing here is compiled and
nothing is imported from ``twinrotor`` (the benchmark checks that ``plant_rhs`` below
agrees with ``twinrotor.dynamics`` to 1e-12 at random states, so the comparison is
between two implementations of the same equations).

* ``plant_rhs``: Eq. 9 (rotor speeds) and Eq. 45 (pitch/yaw, with the reaction torques
  of Eq. 53), direction-dependent coefficients, Coulomb friction with sgn(0) = 0, the
  resting contact at the mechanical stops (as ``twinrotor.model.plant``). The inelastic
  *impact* at a stop is an event an ODE solver does not see; the paper scenario never
  reaches a stop, so the baselines leave it out.
* ``cascade``: the paper's controller, Eqs. 55-64 (no omega_dot* feed-forward, Eq. 56 as
  printed), with the direction-consistent solution of Eq. 61.
* ``reference``: Eqs. 65-68 and their analytic derivatives.
* ``closed_loop_rhs``: the controller evaluated continuously (no sample and hold),
  the form python-control's ``nlsys`` and ``solve_ivp`` integrate.

Written with ``math`` on scalars rather than small NumPy arrays: that is the faster of
the two in CPython (a 2x2 ``np.linalg.solve`` costs more than the whole scalar model),
so the baseline is a fair one, not a straw man.
"""

from __future__ import annotations

import math

import numpy as np

# Tables 1-5, l_T1 with the consistent sign (erratum 1), gains of Eqs. 69-70
PAPER = dict(
    k_vm=0.0202, R_m=8.0, L_m=0.86e-3, k_tm=0.0202, k_um=8.5, C_Qm_pos=2.695e-7,
    C_Qm_neg=2.46e-7, f_vm=3.89e-6, I_m=1.05e-4, k_vt=0.0202, R_t=8.0, L_t=0.86e-3,
    k_tt=0.0202, k_ut=6.5, C_Qt=1.164e-8, f_vt=1.715e-6, I_t=2.1e-5,
    l_t=0.282, l_m=0.246, l_b=0.290, l_cb=0.276, r_ms=0.155, r_ts=0.1, h=0.06,
    m_tr=0.221, m_mr=0.236, m_cb=0.068, m_t=0.015, m_m=0.014, m_b=0.022, m_ts=0.119,
    m_ms=0.219, m_h=0.01, C_Tm_pos=1.53e-5, C_Tm_neg=8.8e-6, C_Rt=9.7e-8, f_vpsi=0.0024,
    f_cpsi=5.69e-4, k_gt=2.6e-5, C_Tt_pos=3.25e-6, C_Tt_neg=1.72e-6, C_Rm_pos=4.9e-7,
    C_Rm_neg=4.1e-7, f_vphi=0.03, f_cphi=3e-4, C_c=0.016, phi_0=0.0, k_gm=2e-4, g=9.81,
    psi_min=-1.05, psi_max=1.22, phi_min=-2.82, phi_max=2.82, u_max=2.5, l_T1_sign=1.0,
)  # fmt: skip
GAINS = dict(kp_e=(10.5, 6.2), kd_m=(8.2, 3.85), kp_m=(13.2, 2.205))


def with_derived(p: dict[str, float]) -> dict[str, float]:
    """A copy of ``p`` with the derived quantities of Eqs. 10-11, 17-19, 22-24 added."""
    p = dict(p)
    main_side = p["m_m"] / 2 + p["m_mr"] + p["m_ms"]
    tail_side = p["m_t"] / 2 + p["m_tr"] + p["m_ts"]
    p["m_T1"] = p["m_m"] + p["m_mr"] + p["m_ms"] + p["m_t"] + p["m_tr"] + p["m_ts"]
    p["l_T1"] = p["l_T1_sign"] * (main_side * p["l_m"] - tail_side * p["l_t"]) / p["m_T1"]
    p["lm_T1"] = p["l_T1"] * p["m_T1"]
    p["J1"] = (
        (p["m_t"] / 3 + p["m_tr"] + p["m_ts"]) * p["l_t"] ** 2
        + (p["m_m"] / 3 + p["m_mr"] + p["m_ms"]) * p["l_m"] ** 2
        + p["m_ts"] * p["r_ts"] ** 2
        + 0.5 * p["m_ms"] * p["r_ms"] ** 2
    )
    p["m_T2"] = p["m_b"] + p["m_cb"]
    p["l_T2"] = (p["m_b"] * p["l_b"] / 2 + p["m_cb"] * p["l_cb"]) / p["m_T2"]
    p["lm_T2"] = p["l_T2"] * p["m_T2"]
    p["J2"] = p["m_b"] * p["l_b"] ** 2 / 3 + p["m_cb"] * p["l_cb"] ** 2
    p["J3"] = p["m_h"] * p["h"] ** 2 / 3
    p["n_m"] = p["k_tm"] * p["k_um"] / (p["I_m"] * p["R_m"])
    p["n_t"] = p["k_tt"] * p["k_ut"] / (p["I_t"] * p["R_t"])
    p["a_m"] = (p["k_tm"] * p["k_vm"] / p["R_m"] + p["f_vm"]) / p["I_m"]
    p["a_t"] = (p["k_tt"] * p["k_vt"] / p["R_t"] + p["f_vt"]) / p["I_t"]
    return p


P = with_derived(PAPER)


def _sat(u: float, u_max: float) -> float:
    return u_max if u > u_max else (-u_max if u < -u_max else u)


def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


def _gamma(w_m: float, w_t: float, p: dict) -> tuple[float, float]:
    """Gamma(omega), Eq. 11."""
    c_qm = p["C_Qm_pos"] if w_m >= 0.0 else p["C_Qm_neg"]
    g_m = -p["a_m"] * w_m - c_qm / p["I_m"] * w_m * abs(w_m)
    g_t = -p["a_t"] * w_t - p["C_Qt"] / p["I_t"] * w_t * abs(w_t)
    return g_m, g_t


def _mass(s: float, c: float, p: dict) -> tuple[float, float, float]:
    """M(q), Eq. 46."""
    m11 = p["J1"] + p["J2"]
    m12 = p["h"] * (p["lm_T2"] * c - p["lm_T1"] * s)
    m22 = p["J1"] * c * c + p["J2"] * s * s + p["J3"] + p["h"] ** 2 * (p["m_T1"] + p["m_T2"])
    return m11, m12, m22


def _coriolis(s: float, c: float, dpsi: float, dphi: float, p: dict):
    """C(q, q_dot), Eq. 47 as printed: (C11, C12, C21, C22)."""
    s2 = 2.0 * s * c
    c12 = 0.5 * (p["J1"] - p["J2"]) * s2 * dphi
    c21 = -p["h"] * (p["lm_T1"] * c + p["lm_T2"] * s) * dpsi
    c22 = (p["J2"] - p["J1"]) * s2 * dpsi
    return 0.0, c12, c21, c22


def _input_matrix(c: float, main_pos: bool, tail_pos: bool, p: dict):
    """E(q), Eq. 48, coefficients chosen by the rotor directions."""
    c_tm = p["C_Tm_pos"] if main_pos else p["C_Tm_neg"]
    c_rm = p["C_Rm_pos"] if main_pos else p["C_Rm_neg"]
    c_tt = p["C_Tt_pos"] if tail_pos else p["C_Tt_neg"]
    return c_tm * p["l_m"], -p["C_Rt"], -c_rm * c, c_tt * p["l_t"] * c


def _gravity(s: float, c: float, p: dict) -> float:
    return p["g"] * (p["lm_T1"] * c + p["lm_T2"] * s)


def _friction(dpsi: float, dphi: float, p: dict) -> tuple[float, float]:
    return (p["f_vpsi"] * dpsi + p["f_cpsi"] * _sign(dpsi),
            p["f_vphi"] * dphi + p["f_cphi"] * _sign(dphi))


def _pushes(angle: float, accel: float, lower: float, upper: float) -> bool:
    return (angle >= upper and accel > 0.0) or (angle <= lower and accel < 0.0)


def plant_rhs(x, u_m: float, u_t: float, p: dict = P) -> list[float]:
    """dx/dt for state x = [psi, phi, dpsi, dphi, omega_m, omega_t] and voltages in V."""
    psi, phi, dpsi, dphi, w_m, w_t = x
    u_max = p["u_max"]
    g_m, g_t = _gamma(w_m, w_t, p)
    dw_m = p["n_m"] * _sat(u_m, u_max) + g_m
    dw_t = p["n_t"] * _sat(u_t, u_max) + g_t
    s, c = math.sin(psi), math.cos(psi)
    e11, e12, e21, e22 = _input_matrix(c, w_m >= 0.0, w_t >= 0.0, p)
    om_m, om_t = w_m * abs(w_m), w_t * abs(w_t)
    c11, c12, c21, c22 = _coriolis(s, c, dpsi, dphi, p)
    f_psi, f_phi = _friction(dpsi, dphi, p)
    t_psi = -p["k_gt"] * dw_t
    t_phi = p["C_c"] * (phi - p["phi_0"]) - p["k_gm"] * dw_m * c
    r_psi = (e11 * om_m + e12 * om_t - (c11 * dpsi + c12 * dphi)
             - _gravity(s, c, p) - f_psi - t_psi)
    r_phi = e21 * om_m + e22 * om_t - (c21 * dpsi + c22 * dphi) - f_phi - t_phi
    m11, m12, m22 = _mass(s, c, p)
    det = m11 * m22 - m12 * m12
    dd_psi = (m22 * r_psi - m12 * r_phi) / det
    dd_phi = (m11 * r_phi - m12 * r_psi) / det
    # resting contact at the stops (as twinrotor.model.plant)
    lo_psi, hi_psi, lo_phi, hi_phi = p["psi_min"], p["psi_max"], p["phi_min"], p["phi_max"]
    at_psi = (psi >= hi_psi and dpsi >= 0.0) or (psi <= lo_psi and dpsi <= 0.0)
    at_phi = (phi >= hi_phi and dphi >= 0.0) or (phi <= lo_phi and dphi <= 0.0)
    hold_psi = at_psi and _pushes(psi, dd_psi, lo_psi, hi_psi)
    hold_phi = at_phi and _pushes(phi, dd_phi, lo_phi, hi_phi)
    if hold_psi and not hold_phi:
        dd_psi, dd_phi = 0.0, r_phi / m22
        if at_phi and _pushes(phi, dd_phi, lo_phi, hi_phi):
            dd_phi = 0.0
    elif hold_phi and not hold_psi:
        dd_phi, dd_psi = 0.0, r_psi / m11
        if at_psi and _pushes(psi, dd_psi, lo_psi, hi_psi):
            dd_psi = 0.0
    elif hold_psi and hold_phi:
        dd_psi = dd_phi = 0.0
    return [0.0 if at_psi else dpsi, 0.0 if at_phi else dphi, dd_psi, dd_phi, dw_m, dw_t]


def reference(t: float) -> tuple[float, ...]:
    """Eqs. 65-68: (psi*, phi*, dpsi*, dphi*, ddpsi*, ddphi*)."""
    q = [0.4, 0.0]
    dq = [0.0, 0.0]
    ddq = [0.0, 0.0]
    for axis, terms in ((0, ((0.2, 0.0785), (0.1, 0.0157))),
                        (1, ((0.8, 0.157), (0.3, 0.0785), (0.3, 0.0157)))):
        for a, w in terms:
            s, c = math.sin(w * t), math.cos(w * t)
            q[axis] += a * s
            dq[axis] += a * w * c
            ddq[axis] -= a * w * w * s
    return q[0], q[1], dq[0], dq[1], ddq[0], ddq[1]


def cascade(t: float, x, p: dict = P, gains: dict = GAINS) -> tuple[float, float]:
    """The paper's cascade controller, Eqs. 55-64: saturated voltages (u_m, u_t)."""
    psi, phi, dpsi, dphi, w_m, w_t = x
    r = reference(t)
    kp_e, kd_m, kp_m = gains["kp_e"], gains["kd_m"], gains["kp_m"]
    g_psi = r[4] - kd_m[0] * (dpsi - r[2]) - kp_m[0] * (psi - r[0])  # Eq. 62
    g_phi = r[5] - kd_m[1] * (dphi - r[3]) - kp_m[1] * (phi - r[1])
    s, c = math.sin(psi), math.cos(psi)
    m11, m12, m22 = _mass(s, c, p)
    c11, c12, c21, c22 = _coriolis(s, c, dpsi, dphi, p)
    f_psi, f_phi = _friction(dpsi, dphi, p)
    d_psi = c11 * dpsi + c12 * dphi + _gravity(s, c, p) + f_psi  # Eq. 59
    d_phi = c21 * dpsi + c22 * dphi + f_phi + p["C_c"] * (phi - p["phi_0"])  # Eq. 60
    w_psi = m11 * g_psi + m12 * g_phi + d_psi
    w_phi = m12 * g_psi + m22 * g_phi + d_phi
    if abs(c) < 1e-6:
        raise ZeroDivisionError(f"E(q) singular at t = {t} s")
    for main_pos, tail_pos in ((True, True), (True, False), (False, True), (False, False)):
        e11, e12, e21, e22 = _input_matrix(c, main_pos, tail_pos, p)  # Eq. 61
        det = e11 * e22 - e12 * e21
        om_m = (e22 * w_psi - e12 * w_phi) / det
        om_t = (e11 * w_phi - e21 * w_psi) / det
        if (om_m >= 0.0) == main_pos and (om_t >= 0.0) == tail_pos:
            break
    else:
        e11, e12, e21, e22 = _input_matrix(c, w_m >= 0.0, w_t >= 0.0, p)
        det = e11 * e22 - e12 * e21
        om_m = (e22 * w_psi - e12 * w_phi) / det
        om_t = (e11 * w_phi - e21 * w_psi) / det
    w_m_ref = math.copysign(math.sqrt(abs(om_m)), om_m)  # Eq. 64
    w_t_ref = math.copysign(math.sqrt(abs(om_t)), om_t)
    ge_m = -kp_e[0] * (w_m - w_m_ref)  # Eq. 56
    ge_t = -kp_e[1] * (w_t - w_t_ref)
    g_m, g_t = _gamma(w_m, w_t, p)
    u_max = p["u_max"]
    return _sat((ge_m - g_m) / p["n_m"], u_max), _sat((ge_t - g_t) / p["n_t"], u_max)  # Eq. 55


def closed_loop_rhs(t: float, x, p: dict = P, gains: dict = GAINS) -> np.ndarray:
    """dx/dt of the loop with the controller evaluated continuously (for solve_ivp)."""
    u_m, u_t = cascade(t, x, p, gains)
    return np.array(plant_rhs(x, u_m, u_t, p))


def nlsys_updfcn(t: float, x, u, params) -> np.ndarray:
    """The same right-hand side with python-control's ``updfcn(t, x, u, params)`` signature
    (the system has no external input: ``u`` is empty)."""
    return closed_loop_rhs(t, x)
