"""The identification report: summary.txt, table.csv, correlation.csv, quality.csv,
identified.toml and the figures (measured against simulated, and residuals)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twinrotor.identify.fit import CHANNEL_COLUMN, _initial_state, simulate_log

__all__ = ["plot_fits", "summary_text", "write_report"]

UNITS = {"psi": "rad", "phi": "rad", "omega_m": "rad/s", "omega_t": "rad/s"}


def summary_text(result) -> str:
    table = result.table
    lines = ["twinrotor identify", "", "Lumped coefficients (95 % intervals from the Jacobian "
             "at the optimum; 'held' = not fitted; a lump fitted by two experiments is their "
             "precision-weighted mean):", ""]
    lines.append(f"{'name':9}{'experiment':21}{'initial':>13}{'estimate':>13}"
                 f"{'95 % interval':>28}{'change':>9}  {'unit':12}formula")
    for name, r in table.iterrows():
        ci = (f"[{r.ci_low:.5g}, {r.ci_high:.5g}]" if r.status != "held" else "held")
        lines.append(f"{name:9}{r.experiment:21}{r.initial:13.5g}{r.estimate:13.5g}{ci:>28}"
                     f"{100 * r.rel_change:8.2f}%  {r.unit:12}{r.formula}")
    lines += ["", "Stages:"]
    for s in result.stages:
        lines.append(f"  {s.experiment}: {len(s.names)} coefficients, {s.n_residuals} residuals,"
                     f" condition number {s.condition:.3g} (column-normalised Jacobian), "
                     f"residual std {np.sqrt(s.s2):.3g} (noise units), {s.nfev} evaluations")
    lines += ["", "Fit quality (NRMSE = |y - y_sim| / |y - mean y|, VAF in %):"]
    for q in result.quality:
        chans = [k[:-6] for k in q if k.endswith("_nrmse")]
        cells = ", ".join(f"{c}: NRMSE {q[c + '_nrmse']:.4f}, VAF {q[c + '_vaf']:.3f}"
                          for c in chans)
        lines.append(f"  [{q['role']}] {q['experiment']} {q['log']}: {cells}")
    if result.warnings:
        lines += ["", "Warnings:"] + [f"  {w}" for w in result.warnings]
    lines += ["", "The identified Table 1-5 set is identified.toml (rule: twinrotor.identify."
              "lumps); the correlation matrix is correlation.csv."]
    return "\n".join(lines) + "\n"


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
            for j, c in enumerate(chans):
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


def write_report(result, folder: Path, plots: bool = True) -> list[Path]:
    import pandas as pd

    folder = Path(folder)
    files = {"identified.toml": result.to_toml(), "summary.txt": result.summary()}
    for name, text in files.items():
        (folder / name).write_text(text)
    result.table.to_csv(folder / "table.csv")
    result.correlation().to_csv(folder / "correlation.csv")
    pd.DataFrame(result.quality).to_csv(folder / "quality.csv", index=False)
    written = [folder / n for n in (*files, "table.csv", "correlation.csv", "quality.csv")]
    if plots:
        written += result.plot(folder)
    return written
