"""The identification report: summary.txt, table.csv, correlation.csv, quality.csv,
verdicts.csv, identified.toml (only when every stage is good, or when asked for) and the
figures (measured against simulated, and residuals; the held-out windows shaded)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twinrotor.identify import validation as V
from twinrotor.identify.fit import CHANNEL_COLUMN, _initial_state, simulate_log

__all__ = ["plot_fits", "summary_text", "write_report"]

UNITS = {"psi": "rad", "phi": "rad", "omega_m": "rad/s", "omega_t": "rad/s"}


def summary_text(result) -> str:
    table = result.table
    lines = ["twinrotor identify", "", "Lumped coefficients (95 % intervals from the Jacobian "
             "at the optimum; 'held' = not fitted; 'lower/upper bound' = stopped on the "
             "fit's bound, no interval; a lump fitted by two experiments is their "
             "precision-weighted mean):", ""]
    lines.append(f"{'name':9}{'experiment':21}{'initial':>13}{'estimate':>13}"
                 f"{'95 % interval':>28}{'change':>9}  {'unit':12}formula")
    for name, r in table.iterrows():
        ci = (f"[{r.ci_low:.5g}, {r.ci_high:.5g}]" if np.isfinite(r.ci_low) else r.status)
        lines.append(f"{name:9}{r.experiment:21}{r.initial:13.5g}{r.estimate:13.5g}{ci:>28}"
                     f"{100 * r.rel_change:8.2f}%  {r.unit:12}{r.formula}")
    lines += ["", "Stages:"]
    for s in result.stages:
        lines.append(f"  {s.experiment}: {len(s.names)} coefficients, {s.n_residuals} residuals,"
                     f" condition number {s.condition:.3g} (column-normalised Jacobian), "
                     f"residual std {np.sqrt(s.s2):.3g} (noise units), {s.nfev} evaluations")
    lines += ["", "Fit quality (NRMSE = |y - y_sim| / |y - mean y|, VAF in %; 'fit': the "
              "samples the fit saw, 'held-out': the others, 'validate': --validate logs):"]
    for q in result.quality:
        chans = [k[:-6] for k in q if k.endswith("_nrmse")]
        cells = ", ".join([f"{c}: NRMSE {q[c + '_nrmse']:.4f}, VAF {q[c + '_vaf']:.3f}"
                           for c in chans] +
                          [f"{k[:-6]}: stood still, the model moves it {q[k]:.3g} rad"
                           for k in q if k.endswith("_still")])
        lines.append(f"  [{q['role']}] {q['experiment']} {q['log']}: {cells}")
    if result.warnings:
        lines += ["", "Warnings:"] + [f"  {w}" for w in result.warnings]
    lines += ["", "The identified Table 1-5 set is identified.toml (rule: twinrotor.identify."
              "lumps); the correlation matrix is correlation.csv."]
    if not result.good:
        lines.append("A stage is not good: twinrotor identify writes identified.toml only "
                     "with --accept-poor-fit, marked POOR FIT inside.")
    return "\n".join(lines + verdict_lines(result)) + "\n"


def verdict_lines(result) -> list[str]:
    """The verdict section: one line a stage, then its reasons and what is likely missing."""
    source = "held-out" if result.holdout else "fitted"
    lines = ["", f"Verdict per stage (good: {source} VAF >= {V.GOOD_VAF:g} % and NRMSE <= "
             f"{V.GOOD_NRMSE:g} on every channel, every lump excited (Cramer-Rao std <= "
             f"{V.EXCITATION:.0%}) and off the bounds; failed: a locked axis moved by more "
             f"than {V.LOCK_TOLERANCE:g} rad, or a VAF below {V.FAILED_VAF:g} %; else poor):"]
    for v in result.verdicts:
        cells = ", ".join(f"{c} VAF {vaf:.3f} %, NRMSE {nrmse:.4f}"
                          for c, (vaf, nrmse) in v.scores.items())
        lines.append(f"  {v.stage:13}{v.verdict.upper() if not v.good else v.verdict:8}{cells}")
        lines += [f"  {'':21}- {r}" for r in v.reasons]
        lines += [f"  {'':21}likely missing: {m}" for m in v.missing]
    if not result.verdicts:
        lines.append("  (no stage was run)")
    return lines


def plot_fits(result, folder: Path, formats: tuple[str, ...] = ("png",)) -> list[Path]:
    """One figure per log, measured against simulated and the residuals, saved to folder.

    Drawn on ``matplotlib.figure.Figure`` without pyplot: the caller's backend (a
    notebook's inline one, say) is left alone.
    """
    from matplotlib.figure import Figure

    written = []
    p = result.params.to_vector()[None, :]
    for role, logs in (("fit", result.logs), ("validate", result.validation)):
        for i, log in enumerate(logs):
            rec = simulate_log(log, p, _initial_state(log, {})[None, :])[0]
            chans = log.experiment.channels
            fig = Figure(figsize=(6 * len(chans), 5.5))
            axes = fig.subplots(2, len(chans), squeeze=False, sharex=True)
            t = log.data["t"]
            held = (V.holdout_mask(t.size, log.dt) if role == "fit" and result.holdout
                    else np.zeros(t.size, dtype=bool))
            edges = np.flatnonzero(np.diff(np.r_[0, held.astype(int), 0]))
            for j, c in enumerate(chans):
                for a, b in zip(edges[::2], edges[1::2], strict=True):
                    for ax in axes[:, j]:
                        ax.axvspan(t[a], t[b - 1], color="0.9", lw=0,
                                   label="held out" if a == edges[0] and ax is axes[0, j]
                                   else None)
                sim = rec[:, CHANNEL_COLUMN[c]]
                axes[0, j].plot(t, log.data[c], lw=0.8, label="measured")
                axes[0, j].plot(t, sim, lw=0.8, ls="--", label="simulated (identified)")
                axes[0, j].set_ylabel(f"{c} [{UNITS[c]}]")
                axes[0, j].legend(loc="best", fontsize=8)
                axes[1, j].plot(t, log.data[c] - sim, lw=0.6, color="C3")
                axes[1, j].set_ylabel(f"residual {c} [{UNITS[c]}]")
                axes[1, j].set_xlabel("t [s]")
            fig.suptitle(f"{role}: {log.experiment.name} ({Path(log.path).parent.name})")
            fig.tight_layout()
            for fmt in formats:
                path = folder / f"{role}-{i + 1}-{log.experiment.name}.{fmt}"
                fig.savefig(path, dpi=110)
                written.append(path)
    return written


def verdict_table(result):  # -> pandas.DataFrame
    """One row per stage: verdict, worst validation VAF and NRMSE per channel, reasons."""
    import pandas as pd

    rows = []
    for v in result.verdicts:
        row = {"stage": v.stage, "verdict": v.verdict}
        for c, (vaf, nrmse) in v.scores.items():
            row |= {f"{c}_vaf": vaf, f"{c}_nrmse": nrmse}
        rows.append(row | {"reasons": "; ".join(v.reasons),
                           "likely_missing": "; ".join(v.missing)})
    return pd.DataFrame(rows, columns=None if rows else ["stage", "verdict"])


def write_report(result, folder: Path, plots: bool = True, model: bool | None = None
                 ) -> list[Path]:
    """Write the report into ``folder``; ``identified.toml`` only if ``model`` (default:
    when every stage's verdict is good; when one is not, the file is marked so)."""
    import pandas as pd

    folder = Path(folder)
    model = result.good if model is None else model
    files = {"summary.txt": result.summary()}
    if model:
        files = {"identified.toml": result.to_toml()} | files
    for name, text in files.items():
        (folder / name).write_text(text)
    result.table.to_csv(folder / "table.csv")
    result.correlation().to_csv(folder / "correlation.csv")
    pd.DataFrame(result.quality).to_csv(folder / "quality.csv", index=False)
    verdict_table(result).to_csv(folder / "verdicts.csv", index=False)
    written = [folder / n for n in (*files, "table.csv", "correlation.csv", "quality.csv",
                                    "verdicts.csv")]
    if plots:
        written += result.plot(folder)
    return written
