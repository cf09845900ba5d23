"""The per-run table, the summary (band fraction, quantiles, worst case), the error
envelope, the printed table and the figures of a Monte Carlo study."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from twinrotor._checks import STATE_NAMES
from twinrotor.config import SimulationConfig
from twinrotor.parameters import PARAMETER_NAMES
from twinrotor.sampling import PERTURBED_NAMES
from twinrotor.simulation import layout as L

from .engine import ChunkOutput, Draws
from .settings import MonteCarloSettings

__all__ = ["QUANTILE_METRICS", "chunk_table", "envelope", "format_summary", "plants_that_rest",
           "plot_envelope", "plot_histograms", "resting_pitches", "summarize"]

# (column, label, unit) of the quantile table; *_settled metrics start at ``after``
QUANTILE_METRICS = (
    ("e_psi_rms", "RMS e_psi", "rad"),
    ("e_phi_rms", "RMS e_phi", "rad"),
    ("e_psi_max_settled", "max|e_psi| t>=after", "rad"),
    ("e_phi_max_settled", "max|e_phi| t>=after", "rad"),
    ("e_max_after", "max|e| t>=after", "rad"),
    ("u_m_peak", "peak |u_m|", "V"),
    ("u_t_peak", "peak |u_t|", "V"),
    ("u_m_sat_time", "time u_m saturated", "s"),
    ("u_t_sat_time", "time u_t saturated", "s"),
)
QUANTILES = (0.05, 0.5, 0.95)
_PARAM_COLUMNS = [PARAMETER_NAMES.index(name) for name in PERTURBED_NAMES]


def chunk_table(cfg: SimulationConfig, settings: MonteCarloSettings, draws: Draws, lo: int,
                out: ChunkOutput):  # -> pandas.DataFrame
    """Rows ``lo .. lo + n`` (n runs in ``out``) of the per-run table: draws, then results.

    Columns: ``run``, ``noise_seed``, the drawn value of every perturbed parameter (by
    name, SI), the initial state ``x0_<state>``, ``status`` (0 = finished), ``failed_at``
    (s, NaN if finished), the kernel's metrics (``twinrotor.simulation.layout.METRICS``,
    with the "settled" ones over t >= ``after`` and the band ``band``), the time each
    input spent at the limit (``u_m_sat_time``, ``u_t_sat_time``, s), ``e_max_after``
    (rad, the larger axis), ``in_band`` (finished and both errors < band from ``after``
    on, at every controller sample) and ``rests`` (the plant can rest at the reference's
    lowest and highest pitch from ``after`` on within +-u_max: ``plants_that_rest``).
    """
    import pandas as pd

    n = out.metrics.shape[0]
    hi = lo + n
    cols: dict[str, Any] = {"run": np.arange(lo, hi), "noise_seed": draws.noise_seeds[lo:hi]}
    params = draws.params[lo:hi][:, _PARAM_COLUMNS]
    cols |= {name: params[:, j] for j, name in enumerate(PERTURBED_NAMES)}
    cols |= {f"x0_{s}": draws.initial_states[lo:hi, j] for j, s in enumerate(STATE_NAMES)}
    ok = out.status[:, 0] == 0
    cols["status"] = out.status[:, 0]
    cols["failed_at"] = np.where(ok, np.nan, out.status[:, 1] * cfg.dt)
    cols |= {name: out.metrics[:, j] for j, name in enumerate(L.METRICS)}
    frame = pd.DataFrame(cols)
    for u in ("u_m", "u_t"):
        frame[f"{u}_sat_time"] = frame[f"{u}_sat_fraction"] * cfg.duration
    frame["e_max_after"] = np.fmax(frame["e_psi_max_settled"], frame["e_phi_max_settled"])
    frame.loc[~ok, "e_max_after"] = np.nan
    frame["in_band"] = (
        ok & (frame["e_psi_max_settled"] < settings.band)
        & (frame["e_phi_max_settled"] < settings.band)
    ).to_numpy()
    frame["rests"] = plants_that_rest(draws.params[lo:hi], resting_pitches(cfg, settings.after))
    return frame


def resting_pitches(cfg: SimulationConfig, after: float) -> tuple[float, float]:
    """The reference's lowest and highest psi* from ``after`` to the end (50 ms apart)."""
    t = np.arange(after, cfg.duration + 1e-9, 0.05)
    psi = np.asarray(cfg.reference.evaluate(t))[..., 0]
    return float(psi.min()), float(psi.max())


def plants_that_rest(params: np.ndarray, pitches: tuple[float, ...]) -> np.ndarray:
    """Per plant (rows of packed parameter vectors): whether it can rest at each of
    ``pitches`` (phi = 0) within +-u_max (``twinrotor.trim``). Resting there is necessary
    to follow a reference that moves slowly through them, not sufficient: a plant that
    cannot is one no law holds (on the ±10 % study's draws, a gravity moment l_T1 m_T1 of
    2-3 times the nominal)."""
    from twinrotor.trim import can_rest

    return np.array([all(can_rest(psi, 0.0, row) for psi in pitches) for row in params],
                    dtype=bool)


def envelope(errors: np.ndarray) -> dict[str, np.ndarray]:
    """Per axis and sample: 5 %, 50 %, 95 % quantiles, min and max over the runs.

    ``errors`` is (N, rows, 2); NaN entries (after a run failed) are left out. Keys
    ``e_psi_q05 e_psi_median e_psi_q95 e_psi_min e_psi_max`` and the same for phi.
    """
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN samples give NaN
        for a, axis in enumerate(("psi", "phi")):
            e = errors[:, :, a].astype(np.float64)
            q = np.nanquantile(e, QUANTILES, axis=0)
            out[f"e_{axis}_q05"], out[f"e_{axis}_median"], out[f"e_{axis}_q95"] = q
            out[f"e_{axis}_min"] = np.nanmin(e, axis=0)
            out[f"e_{axis}_max"] = np.nanmax(e, axis=0)
    return out


def _stat(values: np.ndarray) -> dict[str, float | None]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"q05": None, "median": None, "q95": None, "max": None}
    q = np.quantile(v, QUANTILES)
    return {"q05": float(q[0]), "median": float(q[1]), "q95": float(q[2]),
            "max": float(v.max())}


def summarize(table, cfg: SimulationConfig, settings: MonteCarloSettings,
              extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The study's answer: fraction in the band, quantiles over finished runs, worst case."""
    n = len(table)
    ok = table["status"].to_numpy() == 0
    band, after = settings.band, settings.after

    def frac(mask) -> float:
        return float(np.count_nonzero(mask)) / n if n else float("nan")

    e_after = table["e_max_after"].to_numpy()
    worst: dict[str, Any] = {"run": None, "e_max_after_rad": None}
    if np.isfinite(e_after).any():
        i = int(np.nanargmax(e_after))
        row = table.iloc[i]
        worst = {
            "run": int(row["run"]), "e_max_after_rad": float(e_after[i]),
            "e_psi_max_after_rad": float(row["e_psi_max_settled"]),
            "e_phi_max_after_rad": float(row["e_phi_max_settled"]),
        }  # fmt: skip
    failed = table.loc[~ok, "run"].to_numpy()
    o = cfg.options
    rests = table["rests"].to_numpy(bool) if "rests" in table else np.ones(n, bool)
    in_band = table["in_band"].to_numpy(bool)
    resting = {
        "resting_pitches_rad": list(resting_pitches(cfg, after)),
        "cannot_rest": int((~rests).sum()),
        "misses_that_cannot_rest": int((~rests & ~in_band).sum()),
        "fraction_in_band_of_plants_that_rest": (
            float(in_band[rests].mean()) if rests.any() else float("nan")),
    }
    return {
        "runs": n,
        "finished": int(ok.sum()),
        "failed": int((~ok).sum()),
        "failed_runs": [int(r) for r in failed[:100]],
        "band_rad": band,
        "after_s": after,
        "fraction_in_band": frac(table["in_band"]),
        "fraction_in_band_psi": frac(ok & (table["e_psi_max_settled"].to_numpy() < band)),
        "fraction_in_band_phi": frac(ok & (table["e_phi_max_settled"].to_numpy() < band)),
        "worst_case": worst,
        **resting,
        "quantiles": {col: _stat(table[col].to_numpy(dtype=float))
                      for col, _, _ in QUANTILE_METRICS},
        "units": {col: unit for col, _, unit in QUANTILE_METRICS},
        "settings": settings.to_table() | {
            "duration_s": cfg.duration, "dt_s": cfg.dt, "substeps": cfg.substeps,
            "controller": cfg.controller.name, "preset": cfg.preset,
            "noise_psi": o.noise_psi, "noise_phi": o.noise_phi, "noise_omega": o.noise_omega,
            "resolution_psi": o.resolution_psi, "resolution_phi": o.resolution_phi,
            "delay_s": o.delay_steps * cfg.dt, "torque_psi": o.torque_psi,
            "torque_phi": o.torque_phi, "torque_std": o.torque_std,
        },
    } | (extra or {})


def _spread_text(uncertainty: float, distribution: str) -> str:
    pct = 100 * uncertainty
    return f"±{pct:g} % uniform" if distribution == "uniform" else f"σ = {pct:g} % normal"


def describe(settings: MonteCarloSettings) -> str:
    """'±10 % uniform' or 'σ = 10 % normal', with per-parameter overrides mentioned."""
    text = _spread_text(settings.uncertainty, settings.distribution)
    if settings.uncertainty_per_parameter:
        text += f" ({len(settings.uncertainty_per_parameter)} parameters overridden)"
    return text


def _conditions(s: dict[str, Any]) -> str:
    """One line: initial spread, sampling, sensors, delay, disturbances."""
    init = ", ".join(f"{k} ±{v:g}" for k, v in s["initial_spread"].items() if v) or "none"
    parts = [f"initial spread {init}",
             f"controller period {s['dt_s']:g} s, {s['substeps']} RK4 step(s) per period"]
    sensors = [f"{k} {s[k]:g}" for k in ("noise_psi", "noise_phi", "noise_omega",
                                         "resolution_psi", "resolution_phi") if s[k]]
    parts.append("sensors: " + (", ".join(sensors) if sensors else "ideal"))
    if s["delay_s"]:
        parts.append(f"input delay {s['delay_s']:g} s")
    torques = [f"{k} {s[k]:g}" for k in ("torque_psi", "torque_phi", "torque_std") if s[k]]
    if torques:
        parts.append("disturbance " + ", ".join(torques))
    return "; ".join(parts)


def format_summary(summary: dict[str, Any]) -> str:
    """The printed table of a summary dict."""
    s = summary["settings"]
    band, after = summary["band_rad"], summary["after_s"]
    spread = _spread_text(s["uncertainty"], s["distribution"])
    if s["uncertainty_per_parameter"]:
        spread += f" ({len(s['uncertainty_per_parameter'])} parameters overridden)"
    head = (f"twinrotor montecarlo: {summary['runs']} runs of {s['duration_s']:g} s, "
            f"parameter error {spread}, seed {s['seed']}")
    if "wall_time_s" in summary:
        head += f", {summary['wall_time_s']:.1f} s wall ({summary.get('backend', '')})"
    rows = [head, _conditions(s), f"in the band |e| < {band:g} rad for t >= {after:g} s: "
        f"{100 * summary['fraction_in_band']:.1f} % of runs "
        f"(psi {100 * summary['fraction_in_band_psi']:.1f} %, "
        f"phi {100 * summary['fraction_in_band_phi']:.1f} %); failed runs: {summary['failed']}",
        f"{'':26}{'5 %':>11}{'median':>11}{'95 %':>11}{'worst':>11}",
    ]
    for col, label, unit in QUANTILE_METRICS:
        q = summary["quantiles"][col]
        label = label.replace("after", f"{after:g}s")
        cells = "".join(f"{'-':>11}" if q[k] is None else f"{q[k]:11.3e}"
                        for k in ("q05", "median", "q95", "max"))
        rows.append(f"{label + f' [{unit}]':26}{cells}")
    if summary.get("cannot_rest"):
        lo, hi = summary["resting_pitches_rad"]
        rows.insert(3, f"{summary['cannot_rest']} plant(s) cannot rest at the reference's "
                    f"lowest or highest pitch ({lo:.3f}, {hi:.3f} rad) within the voltage "
                    "limit (no law holds them), "
                    f"{summary['misses_that_cannot_rest']} of the "
                    f"{summary['runs'] - round(summary['fraction_in_band'] * summary['runs'])}"
                    f" misses; the others: "
                    f"{100 * summary['fraction_in_band_of_plants_that_rest']:.1f} % in band")
    w = summary["worst_case"]
    if w["run"] is not None:
        rows.append(f"worst case: run {w['run']}, max|e| = {w['e_max_after_rad']:.3e} rad "
                    f"for t >= {after:g} s")
    return "\n".join(rows)


def plot_envelope(t: np.ndarray, env: dict[str, np.ndarray], settings: MonteCarloSettings,
                  path: Path, title: str = "") -> Path:
    """Median and 5-95 % band of e_psi and e_phi: whole run (left), t >= after (right)."""
    from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

    fig = Figure(figsize=(11, 6), layout="constrained")
    axes = fig.subplots(2, 2, gridspec_kw={"width_ratios": [1, 1.3]})
    late = t >= settings.after - 1e-12
    for row, (axis, sym) in enumerate((("psi", "ψ"), ("phi", "φ"))):
        lo, med, hi = (env[f"e_{axis}_{k}"] for k in ("q05", "median", "q95"))
        mn, mx = env[f"e_{axis}_min"], env[f"e_{axis}_max"]
        for col, ax in enumerate(axes[row]):
            sel = late if col == 1 else slice(None)
            ax.fill_between(t[sel], lo[sel], hi[sel], color="C0", alpha=0.3, lw=0,
                            label="5–95 %")
            ax.plot(t[sel], med[sel], "C0", lw=1.2, label="median")
            ax.plot(t[sel], mn[sel], "C3", lw=0.6, ls=":", label="min / max")
            ax.plot(t[sel], mx[sel], "C3", lw=0.6, ls=":")
            for sign in (-1, 1):
                ax.axhline(sign * settings.band, color="k", lw=0.8, ls="--")
            ax.grid(True, alpha=0.3)
            if col == 0:
                ax.axvline(settings.after, color="k", lw=0.8, ls="-.")
                ax.set_ylabel(f"e_{sym} = {sym} − {sym}* [rad]")
            elif late.any():
                span = np.nanmax(np.abs(np.r_[lo[late], hi[late]]))
                span = max(2.0 * settings.band, 1.3 * span if np.isfinite(span) else 0.0)
                ax.set_ylim(-span, span)
                ax.set_title(f"t ≥ {settings.after:g} s; dashed: ±{settings.band:g} rad",
                             fontsize=9)
        axes[row, 0].legend(loc="upper right", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title or "Monte Carlo envelope of the tracking errors")
    fig.savefig(path, dpi=120)
    return path


def plot_histograms(table, settings: MonteCarloSettings, path: Path, title: str = "") -> Path:
    """Histograms of the main metrics over the finished runs."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    ok = table["status"].to_numpy() == 0
    panels = [
        ("e_psi_max_settled", f"max|e_ψ|, t ≥ {settings.after:g} s [rad]", True),
        ("e_phi_max_settled", f"max|e_φ|, t ≥ {settings.after:g} s [rad]", True),
        ("e_psi_rms", "RMS e_ψ [rad]", True),
        ("e_phi_rms", "RMS e_φ [rad]", True),
        ("u_m_sat_time", "time u_m saturated [s]", False),
        ("u_t_sat_time", "time u_t saturated [s]", False),
    ]
    fig = Figure(figsize=(12, 6), layout="constrained")
    axes = fig.subplots(2, 3)
    for ax, (col, label, log) in zip(axes.flat, panels, strict=True):
        v = table.loc[ok, col].to_numpy(dtype=float)
        v = v[np.isfinite(v)]
        if log:
            v = v[v > 0]
        if v.size:
            if log and v.min() < v.max():
                bins = np.geomspace(v.min(), v.max(), 40)
                ax.set_xscale("log")
                ax.xaxis.set_minor_formatter(NullFormatter())
            else:
                bins = 40
            ax.hist(v, bins=bins, color="C0", alpha=0.8)
        if col.endswith("max_settled"):
            ax.axvline(settings.band, color="k", ls="--", lw=0.8)
        ax.set_xlabel(label)
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_ylabel("runs")
    axes[1, 0].set_ylabel("runs")
    fig.suptitle(title or f"Monte Carlo: {ok.sum()} finished runs")
    fig.savefig(path, dpi=120)
    return path
