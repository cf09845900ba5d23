"""The lumped coefficients that motion data determine, and the rule back to Tables 1-5.

Motion logs (angles, rotor speeds, voltages) determine only ratios: every torque enters
Eq. 45 divided by an inertia and every motor constant enters Eq. 9 divided by I_m R_m.
The coefficients below are what the experiments determine (``Lump.experiment``):

========  ==============================  ================================
rotors    n_m = k_tm k_um / (I_m R_m)      a_m = (k_tm k_vm / R_m + f_vm) / I_m
          q_m_pos = C_Qm_pos / I_m         q_m_neg = C_Qm_neg / I_m
          n_t, a_t, q_t = C_Qt / I_t       (the same for the tail rotor)
pitch-    g_c = g l_T1 m_T1 / M11          g_s = g l_T2 m_T2 / M11
swing     v_psi = f_vpsi / M11             c_psi = f_cpsi / M11
pitch-    t_m_pos = C_Tm_pos l_m / M11     t_m_neg = C_Tm_neg l_m / M11
thrust    r_t = C_Rt / M11                 k_t = k_gt / M11
yaw       t_t_pos = C_Tt_pos l_t / M22     t_t_neg = C_Tt_neg l_t / M22
          r_m_pos = C_Rm_pos / M22         r_m_neg = C_Rm_neg / M22
          k_c = C_c / M22                  v_phi = f_vphi / M22
          c_phi = f_cphi / M22             k_m = k_gm / M22
========  ==============================  ================================

with M11 = J1 + J2 (Eq. 46) and M22 = M22(psi = 0) = J1 + J3 + h^2 (m_T1 + m_T2).

The rule back to Table 1-5 entries (``apply_lumps``), so that the output is an
ordinary parameter set whose lumps are exactly the fitted ones:

* rotors: k_tm, R_m, I_m are kept; k_um = n_m I_m R_m / k_tm; f_vm and k_vm are both
  scaled by a_m / a_m(base) (the split of the damping between back-EMF and bearing
  friction is not observable); C_Qm_pos/neg = q_m_pos/neg I_m. The same for the tail.
* gravity: every length and mass is kept except the main motor mass m_mr and the
  counterweight m_cb, which solve the (linear) pair g_c, g_s; M11 and M22 then follow
  from the masses of Table 3 (the absolute inertia is not observable without a known
  torque: it is the mass model's);
* every other torque coefficient is its lump times M11 or M22 (and divided by l_m or
  l_t for the thrusts).

The model's structural terms (``parameters.STRUCTURAL_TERMS``) have lumps of their own,
``TERM_LUMPS``, fitted by the structure selection (``identify.structure``) rather than by
the staged fit, and mapped back by the same rule:

========  ==============================  ================================
pitch     s_psi = f_spsi / M11             d_psi = f_qpsi / M11
yaw       s_phi = f_sphi / M22             d_phi = f_qphi / M22
          k_c3 = C_c3 / M22              k_c2 = C_c2 / M22
          k_rl = C_Rm_lin / M22
rotors    b_m_pos, b_m_neg, b_t_pos,       k_gy (s/rad): ratios already
          b_t_neg (rad/s)
========  ==============================  ================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twinrotor.parameters import ParameterError, Parameters

__all__ = ["LUMPS", "TERM_LUMPS", "Lump", "apply_lumps", "lumps_of", "term_lumps_of"]


@dataclass(frozen=True)
class Lump:
    name: str
    formula: str
    unit: str
    experiment: str


LUMPS: dict[str, Lump] = {
    lump.name: lump
    for lump in (
        Lump("n_m", "k_tm k_um / (I_m R_m)", "rad/(s^2 V)", "rotors"),
        Lump("a_m", "(k_tm k_vm / R_m + f_vm) / I_m", "1/s", "rotors"),
        Lump("q_m_pos", "C_Qm_pos / I_m", "1/rad", "rotors"),
        Lump("q_m_neg", "C_Qm_neg / I_m", "1/rad", "rotors"),
        Lump("n_t", "k_tt k_ut / (I_t R_t)", "rad/(s^2 V)", "rotors"),
        Lump("a_t", "(k_tt k_vt / R_t + f_vt) / I_t", "1/s", "rotors"),
        Lump("q_t", "C_Qt / I_t", "1/rad", "rotors"),
        Lump("g_c", "g l_T1 m_T1 / M11", "1/s^2", "pitch-swing"),
        Lump("g_s", "g l_T2 m_T2 / M11", "1/s^2", "pitch-swing"),
        Lump("v_psi", "f_vpsi / M11", "1/s", "pitch-swing"),
        Lump("c_psi", "f_cpsi / M11", "1/s^2", "pitch-swing"),
        Lump("t_m_pos", "C_Tm_pos l_m / M11", "1/rad^2", "pitch-thrust"),
        Lump("t_m_neg", "C_Tm_neg l_m / M11", "1/rad^2", "pitch-thrust"),
        Lump("r_t", "C_Rt / M11", "1/rad^2", "pitch-thrust"),
        Lump("k_t", "k_gt / M11", "1/rad", "pitch-thrust"),
        Lump("t_t_pos", "C_Tt_pos l_t / M22", "1/rad^2", "yaw"),
        Lump("t_t_neg", "C_Tt_neg l_t / M22", "1/rad^2", "yaw"),
        Lump("r_m_pos", "C_Rm_pos / M22", "1/rad^2", "yaw"),
        Lump("r_m_neg", "C_Rm_neg / M22", "1/rad^2", "yaw"),
        Lump("k_c", "C_c / M22", "1/s^2", "yaw"),
        Lump("v_phi", "f_vphi / M22", "1/s", "yaw"),
        Lump("c_phi", "f_cphi / M22", "1/s^2", "yaw"),
        Lump("k_m", "k_gm / M22", "1/rad", "yaw"),
    )
}

# the structural terms' lumps (fitted by ``identify.structure``; experiment: the one
# whose free axis shows them)
TERM_LUMPS: dict[str, Lump] = {
    lump.name: lump
    for lump in (
        Lump("s_psi", "f_spsi / M11", "1/s^2", "pitch-swing"),
        Lump("d_psi", "f_qpsi / M11", "1/rad", "pitch-swing"),
        Lump("s_phi", "f_sphi / M22", "1/s^2", "yaw"),
        Lump("d_phi", "f_qphi / M22", "1/rad", "yaw"),
        Lump("k_c3", "C_c3 / M22", "1/(s^2 rad^2)", "yaw"),
        Lump("k_c2", "C_c2 / M22", "1/(s^2 rad)", "yaw"),
        Lump("k_rl", "C_Rm_lin / M22", "1/(s rad)", "yaw"),
        Lump("k_gy", "k_gy", "s/rad", "coupled"),
        Lump("b_m_pos", "b_m_pos", "rad/s", "pitch-thrust"),
        Lump("b_m_neg", "b_m_neg", "rad/s", "pitch-thrust"),
        Lump("b_t_pos", "b_t_pos", "rad/s", "yaw"),
        Lump("b_t_neg", "b_t_neg", "rad/s", "yaw"),
    )
}

# mechanical lumps: (Table entry, inertia it is divided by, length it is multiplied by)
_TORQUES = {
    "v_psi": ("f_vpsi", "M11", None), "c_psi": ("f_cpsi", "M11", None),
    "t_m_pos": ("C_Tm_pos", "M11", "l_m"), "t_m_neg": ("C_Tm_neg", "M11", "l_m"),
    "r_t": ("C_Rt", "M11", None), "k_t": ("k_gt", "M11", None),
    "t_t_pos": ("C_Tt_pos", "M22", "l_t"), "t_t_neg": ("C_Tt_neg", "M22", "l_t"),
    "r_m_pos": ("C_Rm_pos", "M22", None), "r_m_neg": ("C_Rm_neg", "M22", None),
    "k_c": ("C_c", "M22", None), "v_phi": ("f_vphi", "M22", None),
    "c_phi": ("f_cphi", "M22", None), "k_m": ("k_gm", "M22", None),
}  # fmt: skip
_TERM_TORQUES = {
    "s_psi": ("f_spsi", "M11"), "d_psi": ("f_qpsi", "M11"), "s_phi": ("f_sphi", "M22"),
    "d_phi": ("f_qphi", "M22"), "k_c3": ("C_c3", "M22"), "k_c2": ("C_c2", "M22"),
    "k_rl": ("C_Rm_lin", "M22"),
    "k_gy": ("k_gy", None),
    "b_m_pos": ("b_m_pos", None), "b_m_neg": ("b_m_neg", None),
    "b_t_pos": ("b_t_pos", None), "b_t_neg": ("b_t_neg", None),
}  # fmt: skip


# public names of the two tables above, for the structure selection
TORQUE_LUMPS = _TORQUES
TERM_TORQUE_LUMPS = _TERM_TORQUES


def _inertias(p: Parameters) -> dict[str, float]:
    d = p.derived
    return {"M11": d["J1"] + d["J2"], "M22": d["J1"] + d["J3"] + p.h**2 * (d["m_T1"] + d["m_T2"])}


def lumps_of(p: Parameters) -> dict[str, float]:
    """Every lumped coefficient of ``LUMPS`` for the parameter set ``p``."""
    d = p.derived
    inertia = _inertias(p)
    out = {
        "n_m": d["n_m"], "a_m": d["a_m"], "q_m_pos": p.C_Qm_pos / p.I_m,
        "q_m_neg": p.C_Qm_neg / p.I_m, "n_t": d["n_t"], "a_t": d["a_t"], "q_t": p.C_Qt / p.I_t,
        "g_c": p.g * d["lm_T1"] / inertia["M11"], "g_s": p.g * d["lm_T2"] / inertia["M11"],
    }  # fmt: skip
    for lump, (entry, m, length) in _TORQUES.items():
        out[lump] = getattr(p, entry) * (1.0 if length is None else getattr(p, length)) / inertia[m]
    return {name: out[name] for name in LUMPS}


def term_lumps_of(p: Parameters) -> dict[str, float]:
    """Every structural term's lump of ``TERM_LUMPS`` for the parameter set ``p``."""
    inertia = _inertias(p)
    return {lump: getattr(p, entry) / (1.0 if m is None else inertia[m])
            for lump, (entry, m) in _TERM_TORQUES.items()}


def apply_lumps(base: Parameters, values: dict[str, float]) -> Parameters:
    """The Table 1-5 parameter set whose lumps are ``values`` (others: those of ``base``),
    by the rule of the module docstring; ``values`` may hold ``TERM_LUMPS`` too."""
    unknown = [k for k in values if k not in LUMPS and k not in TERM_LUMPS]
    if unknown:
        raise ParameterError(f"unknown lumped coefficient {unknown[0]!r}")
    terms = {k: float(v) for k, v in values.items() if k in TERM_LUMPS}
    values = {k: v for k, v in values.items() if k in LUMPS}
    target = lumps_of(base) | {k: float(v) for k, v in values.items()}
    b = base
    new: dict[str, float] = {}
    for rotor, k_t, res, ine, k_u, k_v, f_v in (
        ("m", "k_tm", "R_m", "I_m", "k_um", "k_vm", "f_vm"),
        ("t", "k_tt", "R_t", "I_t", "k_ut", "k_vt", "f_vt"),
    ):
        kt, r, inertia = getattr(b, k_t), getattr(b, res), getattr(b, ine)
        new[k_u] = target[f"n_{rotor}"] * inertia * r / kt
        scale = target[f"a_{rotor}"] / b.derived[f"a_{rotor}"]
        new[k_v] = getattr(b, k_v) * scale
        new[f_v] = getattr(b, f_v) * scale
    new["C_Qm_pos"] = target["q_m_pos"] * b.I_m
    new["C_Qm_neg"] = target["q_m_neg"] * b.I_m
    new["C_Qt"] = target["q_t"] * b.I_t
    new["m_mr"], new["m_cb"] = _gravity_masses(b, target["g_c"], target["g_s"])
    p = b.with_overrides(**new)
    inertia = _inertias(p)
    torques = {}
    for lump, (entry, m, length) in _TORQUES.items():
        torques[entry] = target[lump] * inertia[m] / (1.0 if length is None else getattr(p, length))
    term_target = term_lumps_of(base) | terms
    for lump, (entry, m) in _TERM_TORQUES.items():
        torques[entry] = term_target[lump] * (1.0 if m is None else inertia[m])
    return p.with_overrides(**torques)


def _gravity_masses(b: Parameters, g_c: float, g_s: float) -> tuple[float, float]:
    """(m_mr, m_cb) giving g l_T1 m_T1 = g_c M11 and g l_T2 m_T2 = g_s M11, all else kept.

    l_T1 m_T1 = sign (A1 + m_mr l_m), l_T2 m_T2 = A2 + m_cb l_cb and
    M11 = B0 + m_mr l_m^2 + m_cb l_cb^2 (Eqs. 18-24) are linear in the two masses.
    """
    d = b.derived
    sign = b.l_T1_sign
    a1 = sign * d["lm_T1"] - b.m_mr * b.l_m
    a2 = d["lm_T2"] - b.m_cb * b.l_cb
    b0 = d["J1"] + d["J2"] - b.m_mr * b.l_m**2 - b.m_cb * b.l_cb**2
    g = b.g
    matrix = np.array([[g * sign * b.l_m - g_c * b.l_m**2, -g_c * b.l_cb**2],
                       [-g_s * b.l_m**2, g * b.l_cb - g_s * b.l_cb**2]])
    rhs = np.array([g_c * b0 - g * sign * a1, g_s * b0 - g * a2])
    m_mr, m_cb = np.linalg.solve(matrix, rhs)
    if not (m_mr > 0.0 and m_cb > 0.0):
        raise ParameterError(
            f"g_c = {g_c:.6g}, g_s = {g_s:.6g} 1/s^2 need m_mr = {m_mr:.4g} kg and "
            f"m_cb = {m_cb:.4g} kg: not a physical mass distribution"
        )
    return float(m_mr), float(m_cb)
