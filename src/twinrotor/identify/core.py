"""``identify``: the staged fit over a set of logs, as an :class:`IdentificationResult`.

Stages run in the order of ``EXPERIMENTS`` (rotors, pitch-swing, pitch-thrust, yaw,
coupled): each fits the lumped coefficients its experiment determines (``lumps.LUMPS``),
with everything else held at the base set or at an earlier stage's estimate. The
``yaw-free`` logs join the yaw stage; the ``coupled`` stage fits k_t and k_m again
(``Experiment.refits``, the other lumps held), and the result is the precision-weighted
mean of its estimate and the earlier stage's, w = 1 / std^2 (the two treated as
independent, which they are not quite: both saw the held rotor lumps), or its estimate
alone when no pitch-thrust or yaw log was given. A coefficient
no given log determines is held and named in ``warnings``; asking for it with ``free``
is an error.

Every stage fits its logs without their held-out samples; the identified model is then
scored on those samples and on the ``validate`` logs, and each stage gets a verdict
(``validation``: good, poor or failed). A stage whose logs moved on an axis the
experiment locks, or whose run stopped before its end, is not fitted (failed).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twinrotor._checks import short_repr
from twinrotor.identify.data import Log, read_log
from twinrotor.identify.experiments import EXPERIMENTS
from twinrotor.identify.fit import BOUND as FIT_BOUND
from twinrotor.identify.fit import (
    CHANNEL_COLUMN,
    Z95,
    StageFit,
    _initial_state,
    determined,
    fit_experiment,
    simulate_log,
)
from twinrotor.identify.lumps import LUMPS, apply_lumps, lumps_of
from twinrotor.identify.structure import StructureChoice, select_structure
from twinrotor.identify.validation import (
    AXIS,
    STILL_SPAN,
    Verdict,
    holdout_mask,
    judge,
    lock_problems,
    scores,
    stop_problems,
)
from twinrotor.parameters import Parameters

__all__ = ["IdentificationResult", "fit_quality", "identify"]


@dataclass
class IdentificationResult:
    """Identified parameters (``params``, an ordinary Table 1-5 set), the lumps, the
    per-coefficient ``table``, per-stage fits, fit quality and warnings."""

    params: Parameters
    base: Parameters
    lumps: dict[str, float]
    stages: list[StageFit]
    quality: list[dict]
    warnings: list[str] = field(default_factory=list)
    combined: dict[str, float] = field(default_factory=dict)  # std of refitted lumps
    logs: list[Log] = field(default_factory=list, repr=False)
    validation: list[Log] = field(default_factory=list, repr=False)
    verdicts: list[Verdict] = field(default_factory=list)
    holdout: bool = True  # the fit left the held-out samples out

    @property
    def good(self) -> bool:
        """Every stage's verdict is good."""
        return all(v.good for v in self.verdicts)

    @property
    def poor(self) -> list[Verdict]:
        """The stages whose verdict is poor or failed."""
        return [v for v in self.verdicts if not v.good]
    structure: StructureChoice | None = None  # the structural terms selected, if asked

    @property
    def table(self):  # -> pandas.DataFrame
        """One row per lumped coefficient: initial, estimate, 95 % interval, change;
        ``status`` fitted, combined, held or on bound (no interval)."""
        import pandas as pd

        base = lumps_of(self.base)
        rows = []
        fitted = {n: (s, i) for s in self.stages for i, n in enumerate(s.names)}
        bound = {n: side for s in self.stages for n, side in s.on_bound.items()}
        by = {n: "+".join(s.experiment for s in self.stages if n in s.names) for n in fitted}
        for name, lump in LUMPS.items():
            row = {"name": name, "formula": lump.formula, "unit": lump.unit,
                   "experiment": by.get(name, lump.experiment), "initial": base[name],
                   "estimate": self.lumps[name]}
            if name in bound:
                row |= {"ci_low": np.nan, "ci_high": np.nan, "status": f"{bound[name]} bound"}
            elif name in fitted:
                stage, i = fitted[name]
                half = Z95 * self.combined.get(name, stage.std[i])
                row |= {"ci_low": row["estimate"] - half, "ci_high": row["estimate"] + half,
                        "status": "combined" if name in self.combined else "fitted"}
            else:
                row |= {"ci_low": np.nan, "ci_high": np.nan, "status": "held"}
            row["rel_change"] = row["estimate"] / row["initial"] - 1.0
            rows.append(row)
        return pd.DataFrame(rows).set_index("name")

    def correlation(self):  # -> pandas.DataFrame
        """Correlation matrix of the fitted lumps (stages are fitted apart: zero between)."""
        import pandas as pd

        names = [n for s in self.stages for n in s.names]
        corr = np.zeros((len(names), len(names)))
        at = 0
        for s in self.stages:
            k = len(s.names)
            corr[at:at + k, at:at + k] = s.correlation
            at += k
        return pd.DataFrame(corr, index=names, columns=names)

    def to_toml(self) -> str:
        """``[model.parameters]`` and ``[controller.parameters]`` of the identified set,
        as overrides of the ``paper`` preset."""
        import tomli_w

        from twinrotor.config import POOR_FIT_MARK, _as_preset_and_overrides

        preset, overrides = _as_preset_and_overrides(self.params, "paper")
        header = ("# twinrotor identify: the identified rig. Use as [model] (the plant) or\n"
                  "# [controller] (the controller's model) of a simulate config.\n")
        if not self.good:
            header += "".join(f"{POOR_FIT_MARK} {v.line()}\n" for v in self.poor)
        return header + tomli_w.dumps({
            "model": {"preset": preset, "parameters": overrides},
            "controller": {"preset": preset, "parameters": overrides},
        })

    def summary(self) -> str:
        from twinrotor.identify.report import summary_text

        return summary_text(self)

    def plot(self, folder: str | Path, formats: tuple[str, ...] = ("png",)) -> list[Path]:
        """Measured against simulated signals and the residuals, one figure per log."""
        from twinrotor.identify.report import plot_fits

        return plot_fits(self, Path(folder), formats)


def _as_logs(items: Sequence, experiment: str | None) -> list[Log]:
    return [x if isinstance(x, Log) else read_log(x, experiment) for x in items]


def _log_list(items: Sequence, what: str) -> list:
    """``items`` as a list of paths and Logs, or a ValueError naming ``what`` (a single
    path would otherwise be read as its characters)."""
    single = isinstance(items, str | Path | Log)
    try:
        logs = None if single else list(items)
    except TypeError:
        logs = None
    if logs is None:
        raise ValueError(f"{what} must be a list of logs (paths or Log objects), got "
                         f"{short_repr(items)}" + (f": pass [{items!r}]" if single else ""))
    for x in logs:
        if not isinstance(x, str | Path | Log):
            raise ValueError(f"{what}: a log is a path or a Log object, got {short_repr(x)}")
    return logs


def fit_quality(params: Parameters, log: Log, role: str, mask: np.ndarray | None = None,
                record: np.ndarray | None = None) -> tuple[dict, np.ndarray]:
    """NRMSE and VAF per channel (``validation.scores``) of ``log`` simulated with
    ``params`` from its start, on the samples ``mask`` (default: all); and the record
    (``record``: one already simulated)."""
    if record is None:
        x0 = _initial_state(log, {})
        record = simulate_log(log, params.to_vector()[None, :], x0[None, :])[0]
    mask = np.ones(log.n_steps + 1, dtype=bool) if mask is None else mask
    row: dict = {"log": log.path, "experiment": log.experiment.name,
                 "stage": log.experiment.fit_stage, "role": role,
                 "samples": int(mask.sum())}
    for c in log.experiment.channels:
        y, y_sim = log.data[c][mask], record[mask, CHANNEL_COLUMN[c]]
        if c in AXIS and y.size and np.ptp(y) <= STILL_SPAN and np.all(np.isfinite(y_sim)):
            row[f"{c}_still"] = float(np.max(np.abs(y_sim - y)))  # no variance to explain
            continue
        row[f"{c}_nrmse"], row[f"{c}_vaf"] = scores(y, y_sim)
    return row, record


def _quality(params: Parameters, logs: list[Log], checks: list[Log], holdout: bool
             ) -> list[dict]:
    """Quality rows: per fitted log "fit" (the samples the fit saw) and "held-out";
    per ``checks`` log "validate" (all its samples)."""
    rows = []
    for log in logs:
        held = (holdout_mask(log.n_steps + 1, log.dt) if holdout
                else np.zeros(log.n_steps + 1, dtype=bool))
        row, rec = fit_quality(params, log, "fit", ~held)
        rows.append(row)
        if held.any():
            rows.append(fit_quality(params, log, "held-out", held, rec)[0])
    return rows + [fit_quality(params, log, "validate")[0] for log in checks]


def _verdicts(stages: dict[str, dict], quality: list[dict]) -> list[Verdict]:
    """A verdict per stage run (``validation.judge``), on its held-out and validate
    rows (on its fit rows when there are none)."""
    out = []
    for name, facts in stages.items():
        rows = [q for q in quality if q["stage"] == name and q["role"] != "fit"]
        rows = rows or [q for q in quality if q["stage"] == name]
        fit = facts.get("fit")
        unexcited: dict[str, float | None] = dict.fromkeys(facts.get("zero", ()))
        unexcited |= fit.unexcited if fit is not None else {}
        out.append(judge(name, rows, facts.get("refused", []),
                         fit.on_bound if fit is not None else {}, unexcited, FIT_BOUND))
    return out


def _extend(names: list[str], cov: np.ndarray, fit: StageFit) -> tuple[list[str], np.ndarray]:
    """The joint covariance of all lumps fitted so far, with ``fit``'s block and its
    cross-covariance with the earlier ones."""
    k = len(fit.names)
    out = np.zeros((len(names) + k, len(names) + k))
    out[: len(names), : len(names)] = cov
    out[len(names):, len(names):] = fit.covariance
    if fit.prior_names:
        out[len(names):, : len(names)] = fit.cross
        out[: len(names), len(names):] = fit.cross.T
    return names + list(fit.names), out


def _stages_of(lump: str) -> list[str]:
    """The stages that determine ``lump``: its own experiment's, and any that refit it."""
    return [LUMPS[lump].experiment] + [e.name for e in EXPERIMENTS.values()
                                      if lump in e.refits]


@dataclass
class _Stages:
    """The staged fit's outcome (``_fit_stages``)."""

    current: dict[str, float]
    stages: list[StageFit]
    warnings: list[str]
    combined: dict[str, float]
    run: dict[str, dict]  # stage: {"refused": [...], "zero": [...], "fit": StageFit}


def _fit_stages(logs: list[Log], base: Parameters, free, holdout: bool) -> _Stages:
    """Each experiment's lumps in order, the earlier ones held (module docstring)."""
    current = lumps_of(base)
    joint_names: list[str] = []
    joint_cov = np.zeros((0, 0))
    warnings: list[str] = []
    stages: list[StageFit] = []
    std: dict[str, float] = {}
    combined: dict[str, float] = {}
    run: dict[str, dict] = {}  # stage: {"refused": [...], "zero": [...], "fit": StageFit}
    for name, exp in EXPERIMENTS.items():
        if exp.fit_stage != name:
            continue  # its logs join another stage (yaw-free: yaw)
        group = [log for log in logs if log.experiment.fit_stage == name]
        if not group:
            continue
        names = [n for n in exp.lumps if free is None or n in free]
        if not names:
            continue
        facts = run.setdefault(name, {})
        facts["refused"] = [m for log in group for m in (*lock_problems(log),
                                                            *stop_problems(log))]
        if facts["refused"]:
            warnings.append(f"{name}: not fitted: {facts['refused'][0]}")
            continue
        ok = determined(group, base, current, names, holdout)
        missing = [n for n in names if n not in ok]
        if missing and free is not None:
            raise ValueError(f"--free {missing[0]}: the {name!r} logs do not excite it "
                             "(its Jacobian column is zero)")
        if missing:
            warnings.append(f"{name}: the logs do not determine {', '.join(missing)}; "
                            "held at the base value")
            # by design (yaw-free: the main rotor is off) is no fault of the logs
            facts["zero"] = [n for n in missing
                             if not all(n in log.experiment.omits for log in group)]
        if not ok:
            continue
        start = time.perf_counter()
        fit = fit_experiment(group, base, current, ok, (joint_names, joint_cov), holdout)
        fit.wall = time.perf_counter() - start
        stages.append(fit)
        facts["fit"] = fit
        earlier = {n: (current[n], std[n]) for n in fit.names if n in std}
        joint_names, joint_cov = _extend(joint_names, joint_cov, fit)
        for i, n in enumerate(fit.names):
            current[n], std[n] = float(fit.estimate[i]), float(fit.std[i])
            if n in earlier:  # a refit (coupled): the precision-weighted mean of the two
                (v1, s1), (v2, s2) = earlier[n], (current[n], std[n])
                w1, w2 = 1.0 / s1**2, 1.0 / s2**2
                current[n], std[n] = (w1 * v1 + w2 * v2) / (w1 + w2), (w1 + w2) ** -0.5
                combined[n] = std[n]
            if fit.std[i] > 0.25 * abs(fit.estimate[i]):
                warnings.append(f"{name}: {n} is poorly determined "
                                f"(std {fit.std[i] / abs(fit.estimate[i]):.0%} of its value)")
    return _Stages(current, stages, warnings, combined, run)


def identify(data: Sequence[str | Path | Log], *, base: Parameters | None = None,
             free: Sequence[str] | None = None, validate: Sequence[str | Path | Log] = (),
             experiment: str | None = None, holdout: bool = True,
             structure: bool | Sequence[str] = False) -> IdentificationResult:
    """Fit the lumped coefficients of the model to the logs ``data`` (see module doc).

    ``base`` is the starting parameter set (default: the ``paper`` preset); ``free``
    restricts the fit to these lumps (names of ``lumps.LUMPS``); ``validate`` logs are
    only scored; ``experiment`` names the experiment of logs without a config.toml;
    ``holdout``: leave the held-out samples of every log out of the fit and score the
    result on them (``validation``).
    ``structure`` then selects the model's structural terms the logs call for
    (``identify.structure``), fits every stage again with the kept terms added to the
    staged fit's set, and returns that model if it validates better on the held-out data
    (fewer stages not good, then a lower mean held-out NRMSE), else the staged fit; the
    comparison is in ``result.structure.note``. A list of term names (of
    ``parameters.STRUCTURAL_TERMS``) selects among those instead of the default
    candidates (``structure.DEFAULT_CANDIDATES``).
    """
    base = Parameters() if base is None else base
    if free is not None:
        unknown = [n for n in free if n not in LUMPS]
        if unknown:
            raise ValueError(f"unknown coefficient {unknown[0]!r} in --free "
                             f"(known: {', '.join(LUMPS)})")
    data, validate = _log_list(data, "data"), _log_list(validate, "validate")
    logs = _as_logs(data, experiment)
    checks = _as_logs(validate, experiment)
    if not logs:
        raise ValueError("no logs to identify from")
    present = {log.experiment.fit_stage for log in logs}
    if free is not None:
        for n in free:
            if not present & set(_stages_of(n)):
                raise ValueError(f"--free {n}: no given log determines it (it needs the "
                                 f"{LUMPS[n].experiment!r} experiment)")
    fitted = _fit_stages(logs, base, free, holdout)
    params = apply_lumps(base, fitted.current)
    quality = _quality(params, logs, checks, holdout)
    verdicts = _verdicts(fitted.run, quality)
    candidates = None if isinstance(structure, bool) else tuple(structure)
    choice = select_structure(logs, params, candidates) if structure else None
    if choice is not None and choice.kept:
        # the kept terms on the staged set, every stage fitted again with them (the
        # simulation error, not the equation error), and the model that validates better
        grown = _fit_stages(logs, choice.terms_params, free, holdout)
        g_params = apply_lumps(choice.terms_params, grown.current)
        g_quality = _quality(g_params, logs, checks, holdout)
        g_verdicts = _verdicts(grown.run, g_quality)
        before, after = _merit(verdicts, quality), _merit(g_verdicts, g_quality)
        choice.used = after < before
        choice.note = (f"{'used' if choice.used else 'not used'}: with the terms every stage "
                       f"was fitted again; held-out NRMSE {after[1]:.3g} with them, "
                       f"{before[1]:.3g} without; stages not good {after[0]} with them, "
                       f"{before[0]} without")
        if choice.used:
            fitted, params, quality, verdicts = grown, g_params, g_quality, g_verdicts
        else:
            choice.params = params
    elif choice is not None:
        choice.params = params  # no term kept: the staged fit as it is
    warnings = fitted.warnings
    not_present = [n for n in LUMPS if not present & set(_stages_of(n))]
    if not_present:
        exps = sorted({LUMPS[n].experiment for n in not_present},
                      key=list(EXPERIMENTS).index)
        warnings.append(f"no {', '.join(exps)} log: {', '.join(not_present)} held at the "
                        "base value")
    return IdentificationResult(params, base, fitted.current, fitted.stages, quality,
                                warnings, fitted.combined, logs, checks, verdicts, holdout,
                                choice)


def _merit(verdicts: list[Verdict], quality: list[dict]) -> tuple[int, float]:
    """(stages not good, mean held-out NRMSE over every channel): lower is better; a
    diverged channel counts as infinite."""
    errors = [q[k] for q in quality if q["role"] != "fit" for k in q if k.endswith("_nrmse")]
    mean = float(np.mean(errors)) if errors and np.all(np.isfinite(errors)) else math.inf
    return sum(not v.good for v in verdicts), mean
