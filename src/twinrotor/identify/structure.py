"""Structure selection: which of the model's structural terms a rig's logs call for.

The staged fit (``identify.fit``) fits the paper's lumps. A rig whose friction, cable,
couplings or thrust curves differ in *form* leaves a misfit no value of those lumps
removes. This module asks, term by term (``parameters.STRUCTURAL_TERMS``), whether adding
it explains the misfit on data the fit did not use, and keeps it only if it pays for its
coefficients.

Equation error, from the model's own kernels. For every sample of a log (angles and
rates from a Savitzky-Golay filter, ``prefit.smooth``; rotor speeds the filtered tacho),
the free axes obey Eq. 45: M(q) q_ddot = r(x, u), where r is the right-hand side the
compiled plant computes with parameter vector p. The residual torque
e = M q_ddot_meas - r(x, u; p) is what the model misses. Every structural term is linear
in its coefficients and every torque coefficient of Tables 4-5 enters r linearly too, so
the column of a coefficient is the change of M q_ddot_model when that entry of p changes
by one unit (evaluated by the plant, not written again here). Rows: the free axes of each
log (pitch for yaw locked, yaw for pitch locked, both when unlocked), each axis' rows in
units of the base model's residual on it, taken every ``STRIDE`` s (the filter's
correlation length, so that the rows are about independent). An axis' rows slower than
``DEADBAND`` are left out: there the filtered rate's sign, and with it every Coulomb-like
torque, is the encoder's noise.

Selection: the rows are split into alternating blocks of ``BLOCK`` s, even blocks to fit,
odd blocks held out. Each candidate set is fitted by least squares on the fit blocks,
together with corrections of the paper's torque coefficients of the same axes (so a term
is kept only for what a retuned base model could not do), and scored by BIC on the
held-out blocks, BIC = n ln(RSS / n) + k ln n (n held-out rows, k coefficients). Forward
selection adds, while the BIC falls by more than ``MIN_GAIN``, the term that lowers it
most; a term whose fitted coefficients leave their physical range (a negative friction,
a thrust curve that is not monotonic) is not kept. The Stribeck velocity is chosen from
``STRIBECK_VELOCITIES`` by the held-out error. The report (``StructureChoice``) says for
every term whether it was kept and why: its BIC change, the held-out residual before and
after, or the bound it broke.

The kept terms' coefficients (and the corrected base coefficients) are returned as a
parameter set through the lump rule (``lumps.apply_lumps``), ready for the simulation-error
fit to polish or for a controller to use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from twinrotor.identify.data import Log
from twinrotor.identify.fit import BOUND
from twinrotor.identify.lumps import (
    TERM_TORQUE_LUMPS,
    TORQUE_LUMPS,
    apply_lumps,
    lumps_of,
    term_lumps_of,
)
from twinrotor.identify.prefit import WINDOW, smooth
from twinrotor.model import layout as P
from twinrotor.model.mechanical import mass_matrix
from twinrotor.model.plant import plant_rhs
from twinrotor.model.trig import sin_cos
from twinrotor.parameters import STRUCTURAL_TERMS, Parameters

__all__ = ["StructureChoice", "TermDecision", "select_structure", "term_columns"]

STRIDE = 0.05  # s between rows
BLOCK = 5.0  # s, alternating fit / held-out blocks
MIN_GAIN = 10.0  # a term must lower the held-out BIC by more than this
STOP_MARGIN = 0.03  # rad: samples this close to a stop are left out
DEADBAND = 0.02  # rad/s: an axis' rows slower than this are left out (prefit.DEADBAND)
STRIBECK_VELOCITIES = (0.03, 0.1, 0.3)  # rad/s

# each term's coefficient entries, by axis they act on (0 pitch, 1 yaw, None both)
TERM_ENTRIES: dict[str, tuple[str, ...]] = {
    "stribeck_friction": ("f_spsi", "f_sphi"),
    "quadratic_drag": ("f_qpsi", "f_qphi"),
    "cubic_cable": ("C_c3",),
    "asymmetric_cable": ("C_c2",),
    "gyroscopic": ("k_gy",),
    "linear_thrust": ("b_m_pos", "b_m_neg", "b_t_pos", "b_t_neg"),
    "linear_reaction": ("C_Rm_lin",),
}
# the paper's torque coefficients a term competes with (refitted alongside), by axis
BASE_ENTRIES = {
    0: ("lm_T1", "lm_T2", "f_vpsi", "f_cpsi", "C_Tm_pos", "C_Tm_neg", "C_Rt", "k_gt"),
    1: ("C_c", "f_vphi", "f_cphi", "C_Tt_pos", "C_Tt_neg", "C_Rm_pos", "C_Rm_neg", "k_gm"),
}
NON_NEGATIVE = {"f_spsi", "f_sphi", "f_qpsi", "f_qphi", "b_m_pos", "b_m_neg", "b_t_pos",
                "b_t_neg", "C_Rm_lin"}
# an entry's probe step for its column (the torques are linear in each entry)
_PROBE = 1.0


@njit(cache=True, error_model="numpy")
def _model_torques(states, volts, p, out) -> None:
    """out[k] = M(q_k) q_ddot_model(x_k, u_k): the right-hand side r of Eq. 45, N m."""
    d = np.empty(6)
    for k in range(states.shape[0]):
        plant_rhs(states[k], volts[k, 0], volts[k, 1], p, 0.0, 0.0, d)
        s, c = sin_cos(states[k, 0])
        m11, m12, m22 = mass_matrix(s, c, p)
        out[k, 0] = m11 * d[2] + m12 * d[3]
        out[k, 1] = m12 * d[2] + m22 * d[3]


@dataclass
class _Rows:
    """The sampled states of the logs, their measured M q_ddot, and which rows count."""

    states: np.ndarray  # (n, 6)
    volts: np.ndarray  # (n, 2)
    measured: np.ndarray  # (n, 2), M(q) q_ddot from the filtered angles, N m
    free: np.ndarray  # (n, 2) bool: the axis is free in its log and moving
    held_out: np.ndarray  # (n,) bool: the row belongs to a held-out block


def _rows(logs: list[Log], p: np.ndarray) -> _Rows:
    parts = []
    for log in logs:
        if log.lock == "both":
            continue
        d = log.data
        dt = log.dt
        q = np.column_stack([d["psi"], d["phi"]])
        rate = np.column_stack([smooth(q[:, 0], dt, 1), smooth(q[:, 1], dt, 1)])
        acc = np.column_stack([smooth(q[:, 0], dt, 2), smooth(q[:, 1], dt, 2)])
        ang = np.column_stack([smooth(q[:, 0], dt), smooth(q[:, 1], dt)])
        w = np.column_stack([smooth(d["omega_m"], dt), smooth(d["omega_t"], dt)])
        free = np.array([log.lock in ("phi", "none"), log.lock in ("psi", "none")])
        rate[:, ~free] = 0.0
        acc[:, ~free] = 0.0
        edge = max(5, round(WINDOW / dt))
        step = max(1, round(STRIDE / dt))
        idx = np.arange(edge, d["t"].size - edge, step)
        idx = idx[(ang[idx, 0] > p[P.psi_min] + STOP_MARGIN)
                  & (ang[idx, 0] < p[P.psi_max] - STOP_MARGIN)
                  & (ang[idx, 1] > p[P.phi_min] + STOP_MARGIN)
                  & (ang[idx, 1] < p[P.phi_max] - STOP_MARGIN)]
        states = np.column_stack([ang, rate, w])[idx]
        volts = np.column_stack([d["u_m"], d["u_t"]])[idx]
        s, c = np.sin(states[:, 0]), np.cos(states[:, 0])
        m11 = p[P.J1] + p[P.J2]
        m12 = p[P.h] * (p[P.lm_T2] * c - p[P.lm_T1] * s)
        m22 = p[P.J1] * c * c + p[P.J2] * s * s + p[P.J3] + p[P.h] ** 2 * (p[P.m_T1]
                                                                           + p[P.m_T2])
        a = acc[idx]
        measured = np.column_stack([m11 * a[:, 0] + m12 * a[:, 1],
                                    m12 * a[:, 0] + m22 * a[:, 1]])
        held = (np.floor(d["t"][idx] / BLOCK) % 2) == 1
        # near rest the filtered rate's sign is noise, and so are the Coulomb and
        # Stribeck torques computed from it: such rows of an axis do not count
        moving = np.abs(states[:, 2:4]) >= DEADBAND
        parts.append((states, volts, measured, free[None, :] & moving, held))
    if not parts:
        raise ValueError("structure selection needs logs with a free axis "
                         "(pitch-swing, pitch-thrust, yaw, yaw-free or coupled)")
    return _Rows(*(np.concatenate([part[i] for part in parts]) for i in range(5)))


def _torques(rows: _Rows, p: np.ndarray) -> np.ndarray:
    """The model's M q_ddot (the right-hand side r of Eq. 45) at the rows, N m."""
    out = np.empty((rows.states.shape[0], 2))
    _model_torques(rows.states, rows.volts, p, out)
    return out


def term_columns(rows: _Rows, p: np.ndarray, entries: tuple[str, ...]) -> np.ndarray:
    """(n, 2, len(entries)): the change of the model's torque per unit of each entry of p
    (linear in each entry, so one probe each)."""
    base = _torques(rows, p)
    cols = np.empty((base.shape[0], 2, len(entries)))
    for j, name in enumerate(entries):
        probe = p.copy()
        probe[getattr(P, name)] += _PROBE
        cols[:, :, j] = (_torques(rows, probe) - base) / _PROBE
    return cols


@dataclass
class TermDecision:
    """What the selection made of one term."""

    term: str
    kept: bool
    reason: str
    bic_change: float = math.nan  # held-out BIC with the term minus without (at its step)
    held_out_rss: tuple[float, float] = (math.nan, math.nan)  # without, with
    coefficients: dict[str, float] = field(default_factory=dict)


@dataclass
class StructureChoice:
    """The selection's result: the kept terms, every term's decision, the parameter set."""

    kept: tuple[str, ...]
    decisions: dict[str, TermDecision]
    params: Parameters  # the returned set (``identify``: the one it used)
    bic: float
    n_held_out: int
    terms_params: Parameters | None = None  # the base set with only the kept terms added
    used: bool = False  # identify used the set with the terms (it validated better)
    note: str = ""  # identify's account of the comparison

    def summary(self) -> str:
        lines = [f"structure: kept {', '.join(self.kept) or 'no term'} "
                 f"(held-out BIC {self.bic:.1f} on {self.n_held_out} rows)"]
        for d in self.decisions.values():
            mark = "kept" if d.kept else "left out"
            coef = ", ".join(f"{k} = {v:.4g}" for k, v in d.coefficients.items())
            lines.append(f"  {d.term}: {mark}, {d.reason}" + (f" ({coef})" if coef else ""))
        if self.note:
            lines.append(f"  the model with the kept terms: {self.note}")
        return "\n".join(lines)


def _fit(y: np.ndarray, a: np.ndarray, fit_rows: np.ndarray) -> np.ndarray:
    """Least squares on the rows ``fit_rows``, by the normal equations of the columns
    scaled to unit norm (with a 1e-12 ridge for collinear ones). Written with einsum:
    LAPACK's threaded least squares took 0.5-0.9 s per call on a loaded 2-core machine
    (thread contention), this 0.03 s."""
    a, y = a[fit_rows], y[fit_rows]
    norm = np.sqrt(np.einsum("ij,ij->j", a, a))
    norm[norm == 0.0] = 1.0
    a = a / norm
    gram = np.einsum("ij,ik->jk", a, a) + 1e-12 * np.eye(a.shape[1])
    return np.linalg.solve(gram, np.einsum("ij,i->j", a, y)) / norm


def _bic(rss: float, n: int, k: int) -> float:
    return n * math.log(max(rss, 1e-300) / n) + k * math.log(n)


# Terms offered only when asked for (``candidates``, ``identify --terms``): on the
# Feedback-form rig of tests/foreign_rigs.py the linear reaction was selected and improved
# the coupled stage's held-out yaw VAF from 25 % to 52 %, but cascade-robust built on the
# grown model held the rig's yaw within 10.4 mrad after 20 s instead of 5.7 mrad
# (docs/identification.md, "On a rig that is not this model").
OFFERED_ONLY = ("linear_reaction",)
DEFAULT_CANDIDATES = tuple(t for t in STRUCTURAL_TERMS if t not in OFFERED_ONLY)


def select_structure(logs: list[Log], base: Parameters,
                     candidates: tuple[str, ...] | None = None) -> StructureChoice:
    """Forward selection of the structural terms the logs call for (module docstring),
    starting from ``base`` (the staged fit's parameter set), among ``candidates``
    (default ``DEFAULT_CANDIDATES``: every term but those ``OFFERED_ONLY``)."""
    candidates = DEFAULT_CANDIDATES if candidates is None else tuple(candidates)
    unknown = [c for c in candidates if c not in STRUCTURAL_TERMS]
    if unknown:
        raise ValueError(f"unknown structural term {unknown[0]!r} "
                         f"(known: {', '.join(STRUCTURAL_TERMS)})")
    p0 = base.to_vector()
    rows = _rows(logs, p0)
    residual = rows.measured - _torques(rows, p0)
    scale = np.array([np.std(residual[rows.free[:, a], a]) if rows.free[:, a].any() else 1.0
                      for a in range(2)])
    scale[scale == 0.0] = 1.0
    mask = rows.free.ravel()  # rows (sample, axis) that count, flattened
    y = (residual / scale).ravel()[mask]
    fit_rows = ~np.repeat(rows.held_out, 2)[mask]
    held = ~fit_rows
    n = int(held.sum())
    axes = [a for a in range(2) if rows.free[:, a].any()]
    base_entries = tuple(e for a in axes for e in BASE_ENTRIES[a])

    def design(entries: tuple[str, ...], p: np.ndarray) -> np.ndarray:
        cols = term_columns(rows, p, entries)
        a = (cols / scale[None, :, None]).reshape(-1, len(entries))[mask]
        return a

    base_cols = design(base_entries, p0)
    excited = np.linalg.norm(base_cols[fit_rows], axis=0) > 0.0
    base_entries = tuple(e for e, ok in zip(base_entries, excited, strict=True) if ok)
    base_cols = base_cols[:, excited]

    def score(term_entries: tuple[str, ...], cols: np.ndarray):
        a = np.column_stack([base_cols, cols]) if cols.size else base_cols
        x = _fit(y, a, fit_rows)
        rss = float(np.sum((y[held] - a[held] @ x) ** 2))
        return _bic(rss, n, a.shape[1]), rss, x

    term_cols: dict[str, tuple[tuple[str, ...], np.ndarray, np.ndarray]] = {}
    for term in candidates:
        entries = TERM_ENTRIES[term]
        probe = p0.copy()
        best = None
        for v_s in (STRIBECK_VELOCITIES if term == "stribeck_friction" else (None,)):
            if v_s is not None:
                probe[P.v_spsi] = probe[P.v_sphi] = v_s
            cols = design(entries, probe)
            live = np.linalg.norm(cols[fit_rows], axis=0) > 1e-12 * (
                1.0 + np.linalg.norm(base_cols[fit_rows]))
            used = tuple(e for e, ok in zip(entries, live, strict=True) if ok)
            cand = (used, cols[:, live], probe.copy())
            if best is None or (used and score(used, cand[1])[1] < best[3]):
                best = (*cand, score(used, cand[1])[1] if used else math.inf)
        term_cols[term] = best[:3]

    decisions: dict[str, TermDecision] = {}
    for term in candidates:
        if not term_cols[term][0]:
            decisions[term] = TermDecision(term, False, "not excited by these logs")
    kept: list[str] = []
    bic, rss, _ = score((), np.zeros((y.size, 0)))
    remaining = [t for t in candidates if t not in decisions]
    while remaining:
        trials = {}
        for term in remaining:
            entries = tuple(e for t in [*kept, term] for e in term_cols[t][0])
            cols = np.column_stack([term_cols[t][1] for t in [*kept, term]])
            t_bic, t_rss, t_x = score(entries, cols)
            coef = dict(zip(entries, t_x[len(base_entries):], strict=True))
            bad = [e for e in term_cols[term][0] if e in NON_NEGATIVE and coef[e] < 0.0]
            if bad:
                decisions[term] = TermDecision(
                    term, False, f"fitted {bad[0]} = {coef[bad[0]]:.3g} < 0: not physical",
                    t_bic - bic, (rss, t_rss))
            else:
                trials[term] = (t_bic, t_rss)
        remaining = list(trials)
        if not trials:
            break
        term = min(trials, key=lambda t: trials[t][0])
        t_bic, t_rss = trials[term]
        if bic - t_bic <= MIN_GAIN:
            for other, (o_bic, o_rss) in trials.items():
                decisions[other] = TermDecision(
                    other, False, f"held-out BIC {o_bic - bic:+.1f} (needs < "
                    f"{-MIN_GAIN:.0f})", o_bic - bic, (rss, o_rss))
            break
        decisions[term] = TermDecision(
            term, True, f"held-out BIC {t_bic - bic:+.1f}, held-out residual "
            f"{100 * (1 - t_rss / rss):.0f} % lower", t_bic - bic, (rss, t_rss))
        kept.append(term)
        remaining.remove(term)
        bic, rss = t_bic, t_rss
    for term in candidates:
        decisions.setdefault(term, TermDecision(term, False, "not tried"))
    params, terms_params = _result_params(base, p0, kept, term_cols, base_entries, y,
                                          fit_rows, base_cols, decisions)
    return StructureChoice(tuple(kept), {t: decisions[t] for t in candidates}, params, bic, n,
                           terms_params)


def _within_fit_range(value: float, base: float) -> float:
    """A corrected lump kept in the staged fit's range [base / BOUND, base * BOUND] (the
    regression's correction is a first guess: it may be negative, or zero for a
    coefficient the model needs positive); a lump that is zero stays non-negative."""
    if base > 0.0:
        return min(max(value, base / BOUND), base * BOUND)
    return max(value, 0.0)


def _result_params(base: Parameters, p0: np.ndarray, kept: list[str], term_cols: dict,
                   base_entries: tuple[str, ...], y: np.ndarray, fit_rows: np.ndarray,
                   base_cols: np.ndarray, decisions: dict) -> tuple[Parameters, Parameters]:
    """``base`` with the kept terms' coefficients and the corrected base coefficients,
    through the lump rule (the corrections are fitted on every row); and ``base`` with
    the kept terms' coefficients alone (for a simulation-error fit of the rest)."""
    entries = [e for t in kept for e in term_cols[t][0]]
    cols = [base_cols] + [term_cols[t][1] for t in kept]
    a = np.column_stack(cols)
    x = _fit(y, a, np.ones_like(fit_rows))
    delta = dict(zip(list(base_entries) + entries, x, strict=True))
    for t in kept:  # report the coefficients fitted on all rows
        decisions[t].coefficients = {e: delta[e] for e in term_cols[t][0]}
    p = p0.copy()
    for name, dv in delta.items():
        p[getattr(P, name)] += dv
    if "stribeck_friction" in kept:
        v_s = term_cols["stribeck_friction"][2][P.v_spsi]
        base = base.with_overrides(v_spsi=float(v_s), v_sphi=float(v_s))
    inertia = {"M11": p0[P.J1] + p0[P.J2],
               "M22": p0[P.J1] + p0[P.J3] + p0[P.h] ** 2 * (p0[P.m_T1] + p0[P.m_T2])}
    lumps = lumps_of(base)
    target: dict[str, float] = {}
    for lump, (entry, m, length) in TORQUE_LUMPS.items():
        if entry in delta:
            scale = 1.0 if length is None else getattr(base, length)
            target[lump] = _within_fit_range(lumps[lump] + delta[entry] * scale / inertia[m],
                                             lumps[lump])
    if "lm_T1" in delta:
        target["g_c"] = p0[P.g] * p[P.lm_T1] / inertia["M11"]
    if "lm_T2" in delta:
        target["g_s"] = p0[P.g] * p[P.lm_T2] / inertia["M11"]
    terms = term_lumps_of(base)
    term_target: dict[str, float] = {}
    for lump, (entry, m) in TERM_TORQUE_LUMPS.items():
        if entry in delta:
            value = terms[lump] + delta[entry] / (1.0 if m is None else inertia[m])
            term_target[lump] = max(value, 0.0) if entry in NON_NEGATIVE else value
    return apply_lumps(base, target | term_target), apply_lumps(base, term_target)

