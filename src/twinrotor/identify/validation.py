"""Honest identification: held-out data, checks of the data, and a verdict per stage.

**Held-out data.** Of every log, the fit never sees the samples of one window in
``HOLDOUT_EVERY`` of ``HOLDOUT_WINDOW`` s (t in [6, 9), [21, 24), [36, 39), ... s: spread
over the whole program, so that every part of the experiment is both fitted and held
out; a log too short for one window holds out its last ``HOLDOUT_TAIL``). The
identified model, simulated over the whole log from its start with the logged voltages,
is scored on those samples alone, and on every ``--validate`` log.

**Scores** per channel y (the angle or rotor speed the experiment excites), e = y - y_sim:
NRMSE = |e| / |y - mean y| and VAF = 100 (1 - var e / var y) %. VAF ignores a constant
offset, NRMSE does not.

**Checks of the data.** The axes the experiment locks did not move by more than
``LOCK_TOLERANCE`` (a pinned beam reads the same count, give or take a few); a log
whose locked axis moved is not fitted, nor is one whose run stopped before its end (the
``reason`` of the ``timing.json`` beside it, a soft limit say). Every lump of the stage is
excited: its Cramér-Rao standard deviation (the inverse Fisher information J^T J of the residuals in
noise units, as if they were white) is at most ``EXCITATION`` of its value. No lump
sits on the fit's bound (a factor ``fit.BOUND`` from its base value), where its
interval means nothing.

A free axis that stood still (its readings span at most ``STILL_SPAN``: a rig whose tail
rotor puts no torque on the pitch, say) has no variance for a VAF to explain; it is scored
instead by how far the identified model moves it, and must stay within
``LOCK_TOLERANCE``.

**Verdict** of a stage:

* ``failed``: a locked axis moved or a run stopped early, or on some channel the held-out
  VAF is below ``FAILED_VAF`` (or the simulation diverged);
* ``poor``: on some channel the held-out VAF is below ``GOOD_VAF`` or the NRMSE above
  ``GOOD_NRMSE``, or a lump is on its bound or not excited;
* ``good``: none of these.

``twinrotor identify`` exits with ``EXIT_POOR_FIT`` when a stage is poor or failed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twinrotor.identify.data import Log
from twinrotor.identify.lumps import LUMPS, TERM_LUMPS

__all__ = [
    "EXCITATION",
    "EXIT_POOR_FIT",
    "FAILED_VAF",
    "GOOD_NRMSE",
    "GOOD_VAF",
    "HOLDOUT_EVERY",
    "HOLDOUT_WINDOW",
    "LOCK_TOLERANCE",
    "Verdict",
    "holdout_mask",
    "judge",
    "lock_problems",
    "scores",
    "stop_problems",
]

HOLDOUT_WINDOW = 3.0  # s, the held-out windows
HOLDOUT_EVERY = 5  # one window in 5 held out (20 % of the log) ...
HOLDOUT_FIRST = 2  # ... starting with the third (t = 6 s): not the initial transient
HOLDOUT_TAIL = 0.2  # share of a log too short for one window held out at its end
GOOD_VAF = 95.0  # %, held-out VAF of every channel for a good stage
GOOD_NRMSE = 0.25  # and held-out NRMSE
FAILED_VAF = 50.0  # %, below it on any channel the stage failed
LOCK_TOLERANCE = 0.02  # rad (13 counts of a 4096-count encoder), span of a locked axis
STILL_SPAN = 0.005  # rad (3 counts): a free axis whose readings span no more stood still
EXCITATION = 0.1  # largest Cramér-Rao std of a lump, relative to its value
EXIT_POOR_FIT = 3  # exit code of `twinrotor identify` when a stage is poor or failed

LOCKED = {"both": ("psi", "phi"), "phi": ("phi",), "psi": ("psi",), "none": ()}
AXIS = {"psi": "the pitch (psi)", "phi": "the yaw (phi)"}

#: what a poor fit of a stage's channel most likely lacks
MISSING = {
    "rotors": "the rotor model of Eqs. 7-11 (a drive dead zone or gain curve, a drag law "
              "other than omega |omega|, a tacho scale or offset)",
    "pitch-swing": "the pitch friction law (Eq. 50: viscous + Coulomb; stiction or "
                   "another law), gravity's form (Eqs. 18-24) or a cable pull on the pitch",
    "pitch-thrust": "the main rotor's thrust curve (Eq. 48: C_Tm+- omega |omega|, "
                    "other forms or an offset), the tail rotor's reaction torque on the pitch "
                    "(C_Rt, k_gt)",
    "yaw": "the cable (Eq. 51: C_c (phi - phi_0); a nonlinear or offset cable), the yaw "
           "friction law, the tail rotor's thrust curve or the main rotor's reaction "
           "torques on the yaw (C_Rm+-, k_gm)",
    "coupled": "a coupling between the axes that the locked experiments do not show "
               "(reaction and gyroscopic torques, Eqs. 45-53), or a term of a locked stage",
}


def holdout_mask(n_samples: int, dt: float) -> np.ndarray:
    """True for the samples of a log (t_k = k dt) that the fit does not see."""
    t = dt * np.arange(n_samples)
    mask = np.floor(t / HOLDOUT_WINDOW + 1e-9).astype(int) % HOLDOUT_EVERY == HOLDOUT_FIRST
    if not mask.any():
        mask = t >= (1.0 - HOLDOUT_TAIL) * t[-1]
    return mask


def scores(y: np.ndarray, y_sim: np.ndarray) -> tuple[float, float]:
    """(NRMSE, VAF in %) of ``y_sim`` against ``y`` (module docstring); NaN if it diverged."""
    e = y - y_sim
    if y.size < 2 or not np.all(np.isfinite(e)):
        return float("nan"), float("nan")
    spread = np.linalg.norm(y - y.mean())
    if spread == 0.0:
        return float("nan"), float("nan")
    return float(np.linalg.norm(e) / spread), float(100.0 * (1.0 - np.var(e) / np.var(y)))


def lock_problems(log: Log) -> list[str]:
    """One message per axis that ``log``'s experiment locks but that moved."""
    out = []
    for c in LOCKED[log.lock]:
        y = log.data[c]
        span = float(np.ptp(y))
        if span > LOCK_TOLERANCE:
            out.append(f"{AXIS[c]} is locked in this experiment but moved by {span:.3g} rad "
                       f"(from {y.min():.3g} to {y.max():.3g} rad; at most {LOCK_TOLERANCE:g}) "
                       f"in {log.path}: pin it and record the log again")
    return out


def stop_problems(log: Log) -> list[str]:
    """A message if ``log`` is a run that stopped before its end (the ``reason`` of the
    ``timing.json`` that ``twinrotor run`` writes beside it is not "completed")."""
    import json

    timing = Path(log.path).parent / "timing.json"
    try:
        reason = json.loads(timing.read_text()).get("reason", "completed")
    except (OSError, ValueError, AttributeError):
        return []
    if reason == "completed":
        return []
    return [f"the run of {log.path} stopped after {log.duration:.3g} s ({reason}): it is "
            "not the whole experiment; fix the cause and record it again"]


@dataclass
class Verdict:
    """A stage's verdict (``good``, ``poor`` or ``failed``), why, and what is likely
    missing; ``scores``: channel -> (worst held-out VAF %, worst NRMSE)."""

    stage: str
    verdict: str
    reasons: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    scores: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def good(self) -> bool:
        return self.verdict == "good"

    def line(self) -> str:
        """One line: the stage, the verdict and its first reason."""
        why = f": {self.reasons[0]}" if self.reasons else ""
        return f"stage {self.stage!r} {self.verdict}{why}"


def _worse(a: str, b: str) -> str:
    order = ("good", "poor", "failed")
    return max(a, b, key=order.index)


_ROTOR_FORM = ("the rotor slows with less quadratic drag than Eq. 11's omega |omega| form: a "
               "rotor that is a first-order lag of a static curve of its voltage (the Feedback "
               "manual's form) has none, and its curve is not in the model")
#: (lump, bound side) -> what a lump on that bound most likely says about the rig
BOUND_HINTS: dict[tuple[str, str], str] = {
    (q, "lower"): _ROTOR_FORM for q in ("q_m_pos", "q_m_neg", "q_t")}


def bound_hint(name: str, side: str) -> str:
    """What to look at when lump ``name`` ends on its ``side`` ("lower", "upper") bound."""
    lump = LUMPS.get(name) or TERM_LUMPS.get(name)
    head = f"the term {name}{f' = {lump.formula}' if lump else ''} scales has another form "
    head += "on this rig"
    hint = BOUND_HINTS.get((name, side))
    return f"{head}: {hint}" if hint else (f"{head}, or the base value is far off (start from "
                                           "a closer --base)")


def judge(stage: str, rows: list[dict], refused: list[str], on_bound: dict[str, str],
          unexcited: dict[str, float | None], bound: float) -> Verdict:
    """The verdict of ``stage`` (module docstring) from its validation ``rows`` (quality
    rows with ``{channel}_vaf`` and ``{channel}_nrmse``), why its logs were refused
    (``refused``: ``lock_problems`` and ``stop_problems``), the lumps on a bound (name ->
    "lower" or "upper") and the lumps not excited (name -> Cramér-Rao std relative to its
    value, None: a zero Jacobian column)."""
    if refused:
        return Verdict(stage, "failed", list(refused),
                       ["a log that is not the experiment (a pinned axis that moved, a run "
                        "stopped early): the stage was not fitted, its lumps are held"])
    v = Verdict(stage, "good")
    for c in dict.fromkeys(k[:-6] for r in rows for k in r if k.endswith("_still")):
        moved = max(r[f"{c}_still"] for r in rows if f"{c}_still" in r)
        if moved > LOCK_TOLERANCE:
            v.verdict = _worse(v.verdict, "poor")
            v.reasons.append(f"{c}: the rig's {c} stood still (within {STILL_SPAN:g} rad), "
                             f"the identified model moves it by {moved:.3g} rad")
            if MISSING.get(stage) and MISSING[stage] not in v.missing:
                v.missing.append(MISSING[stage])
    channels = [k[:-4] for r in rows for k in r if k.endswith("_vaf")]
    for c in dict.fromkeys(channels):
        vafs = [r[f"{c}_vaf"] for r in rows if f"{c}_vaf" in r]
        nrmses = [r[f"{c}_nrmse"] for r in rows if f"{c}_nrmse" in r]
        vaf = float(np.min(vafs)) if np.all(np.isfinite(vafs)) else float("nan")
        nrmse = float(np.max(nrmses)) if np.all(np.isfinite(nrmses)) else float("nan")
        v.scores[c] = (vaf, nrmse)
        if not (np.isfinite(vaf) and np.isfinite(nrmse)):
            v.verdict = "failed"
            v.reasons.append(f"{c}: the identified model's simulation diverged on the "
                             "held-out data")
        elif vaf < FAILED_VAF or vaf < GOOD_VAF or nrmse > GOOD_NRMSE:
            v.verdict = _worse(v.verdict, "failed" if vaf < FAILED_VAF else "poor")
            v.reasons.append(f"{c}: held-out VAF {vaf:.1f} % (good >= {GOOD_VAF:g} %, "
                             f"failed < {FAILED_VAF:g} %), NRMSE {nrmse:.3f} (good <= "
                             f"{GOOD_NRMSE:g})")
        else:
            continue
        if MISSING.get(stage) and MISSING[stage] not in v.missing:
            v.missing.append(MISSING[stage])
    for name, side in on_bound.items():
        v.verdict = _worse(v.verdict, "poor")
        factor = f"{bound:g} times" if side == "upper" else f"1/{bound:g} of"
        v.reasons.append(f"{name} is on the {side} bound of the fit ({factor} its base value): "
                         "no interval")
        v.missing.append(bound_hint(name, side))
    for name, rel in unexcited.items():
        v.verdict = _worse(v.verdict, "poor")
        how = ("its Jacobian column is zero" if rel is None else
               f"Cramer-Rao std {rel:.0%} of its value, at most {EXCITATION:.0%}")
        v.reasons.append(f"{name} is not excited by the logs ({how})")
        v.missing.append(f"a log that excites {name} (twinrotor experiment --list says what "
                         f"the {stage} experiment plays)")
    return v
