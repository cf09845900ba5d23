"""Equation-error pre-fit: a linear regression that gives the simulation-error fit its start.

With one axis locked, the free axis obeys one row of Eq. 45 divided by its (constant)
inertia, and that row is *linear* in the experiment's lumps (``lumps.LUMPS``):

* yaw locked (pitch-swing, pitch-thrust), M11 = J1 + J2, Eqs. 45-53:
  psi'' = t_m+- Om_m - r_t Om_t - g_c cos psi - g_s sin psi - v_psi psi'
  - c_psi sgn psi' + k_t omega_t'
* pitch locked at psi_l (yaw), M22(psi_l) = rho M22(0):
  rho phi'' = cos psi_l (t_t+- Om_t - r_m+- Om_m + k_m omega_m') - k_c (phi - phi_0)
  - v_phi phi' - c_phi sgn phi'

with Om = omega |omega| (the +- coefficient chosen by the sign of omega, Eq. 48). The
angle's rate and acceleration come from a Savitzky-Golay filter of the encoder signal
(window ``WINDOW``, cubic: the encoder's counts are smoothed over 0.15 s), and the
rotor speeds from the log's voltages replayed through the rotor model (Eq. 9) with the
rotor lumps already fitted, so the regressors carry no tacho noise. Every regressor is
passed through the same smoothing filter as the angle, so both sides of the equation see
the same filter (the state-variable-filter form of equation error).

Equation error is biased by the filtering and by the Coulomb sign near rest, but it has
no local minima: it lands within a few per cent, where the simulation-error cost is
convex. The simulation-error fit starting from the base values instead can end in a
distant minimum: a lightly damped beam matched by the wrong frequency, or (yaw) every
lump ten or more times too large, which shrinks the inertia and lets the yaw angle
follow its quasi-static response phi = torque / k_c, the same for any common scale.
"""

from __future__ import annotations

import math

import numpy as np

from twinrotor.identify.data import Log
from twinrotor.identify.lumps import apply_lumps
from twinrotor.model.terms import mass_matrix
from twinrotor.parameters import Parameters

__all__ = ["WINDOW", "equation_error", "smooth"]

WINDOW = 0.15  # s, Savitzky-Golay window of the pre-fit
DEADBAND = 0.02  # rad/s, |rate| below which the Coulomb sign counts as 0 (at rest)


def smooth(y: np.ndarray, dt: float, deriv: int = 0) -> np.ndarray:
    """Savitzky-Golay fit of order 3 over ``WINDOW`` s of samples dt apart (an odd count,
    at least 5), or its ``deriv``-th derivative.

    scipy.signal is imported here rather than with the module: it takes about 1.5 s to
    import, and ``import twinrotor`` (every CLI start) imports this package.
    """
    from scipy.signal import savgol_filter

    window = max(5, round(WINDOW / dt) | 1)
    return savgol_filter(y, window, 3, deriv=deriv, delta=dt, mode="interp")


def _regressors(log: Log, params: Parameters, rotors: np.ndarray) -> tuple[np.ndarray, dict]:
    """(filtered acceleration times the inertia ratio, {lump: filtered regressor})."""
    d = log.data
    w_m, w_t = rotors[:, 0], rotors[:, 1]
    dw_m, dw_t = np.gradient(w_m, log.dt), np.gradient(w_t, log.dt)
    om_m, om_t = w_m * np.abs(w_m), w_t * np.abs(w_t)
    pos_m, pos_t = w_m >= 0.0, w_t >= 0.0
    if log.lock == "phi":
        psi = d["psi"]
        rate, acc = smooth(psi, log.dt, 1), smooth(psi, log.dt, 2)
        sgn = np.where(np.abs(rate) < DEADBAND, 0.0, np.sign(rate))
        reg = {"t_m_pos": om_m * pos_m, "t_m_neg": om_m * ~pos_m, "r_t": -om_t,
               "g_c": -np.cos(psi), "g_s": -np.sin(psi), "v_psi": -rate, "c_psi": -sgn,
               "k_t": dw_t}
        lhs = acc
    else:
        phi, psi_l = d["phi"], float(np.median(d["psi"]))
        rate, acc = smooth(phi, log.dt, 1), smooth(phi, log.dt, 2)
        sgn = np.where(np.abs(rate) < DEADBAND, 0.0, np.sign(rate))
        c = math.cos(psi_l)
        rho = mass_matrix(np.array([psi_l, 0.0]), params)[1, 1] / mass_matrix(
            np.zeros(2), params)[1, 1]
        reg = {"t_t_pos": c * om_t * pos_t, "t_t_neg": c * om_t * ~pos_t,
               "r_m_pos": -c * om_m * pos_m, "r_m_neg": -c * om_m * ~pos_m,
               "k_m": c * dw_m, "k_c": -(phi - params.phi_0), "v_phi": -rate, "c_phi": -sgn}
        lhs = rho * acc
    return lhs, {k: (v if k in ("v_psi", "v_phi") else smooth(v.astype(float), log.dt))
                 for k, v in reg.items()}


def equation_error(logs: list[Log], base: Parameters, held: dict[str, float],
                   names: list[str], rotor_speeds: list[np.ndarray]) -> dict[str, float] | None:
    """Least-squares estimates of the lumps ``names`` from the equation error of the
    free axis (module docstring), the other lumps at ``held``; ``rotor_speeds[i]`` is
    (n + 1, 2) of log i. Only the logs with one axis locked count; None when there
    is none (rotors, coupled) or the
    regression is singular."""
    pairs = [(log, w) for log, w in zip(logs, rotor_speeds, strict=True)
             if log.lock in ("phi", "psi")]  # an unlocked log (yaw-free) has two axes
    if not pairs:
        return None
    params = apply_lumps(base, held)
    rows, rhs = [], []
    for log, rotors in pairs:
        lhs, reg = _regressors(log, params, rotors)
        edge = max(5, round(WINDOW / log.dt))  # the filter's ends are extrapolated
        keep = slice(edge, lhs.size - edge)
        y = lhs - sum(held[k] * v for k, v in reg.items() if k not in names)
        rows.append(np.column_stack([reg[k][keep] for k in names]))
        rhs.append(y[keep])
    a, b = np.concatenate(rows), np.concatenate(rhs)
    norm = np.linalg.norm(a, axis=0)
    if np.any(norm == 0.0):
        return None
    x, *_ = np.linalg.lstsq(a / norm, b, rcond=None)
    x = x / norm
    if not np.all(np.isfinite(x)):
        return None
    return dict(zip(names, (float(v) for v in x), strict=True))
