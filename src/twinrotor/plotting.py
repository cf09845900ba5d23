"""Figures of the paper's Section 4 (Figures 6-11) and helpers; matplotlib at the edge.

Every function takes ``ax=`` (a pair of Axes, pitch/main first) or creates a figure,
and returns the Axes it drew on. Units are SI, symbols as in the paper.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from twinrotor.simulation.run import Result

__all__ = [
    "PAPER_FIGURES",
    "in_two_processes",
    "plot_gamma",
    "plot_rotor_speeds",
    "plot_speed_error",
    "plot_tracking",
    "plot_tracking_error",
    "plot_voltages",
    "save_paper_figures",
]  # fmt: skip


def _axes(ax, title: str):
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5), constrained_layout=True)
    fig.suptitle(title)
    return ax


def _pair(result: Result, ax, title: str, series, ylabels):
    ax = _axes(ax, title)
    t = result.t
    for axis, lines, ylabel in zip(ax, series, ylabels, strict=True):
        for values, label, style in lines:
            axis.plot(t, values, style, label=label, lw=1.2)
        axis.set_ylabel(ylabel)
        axis.grid(True, alpha=0.3)
        if len(lines) > 1:
            axis.legend(loc="best", fontsize=8)
    ax[-1].set_xlabel("t [s]")
    return ax


def plot_tracking(result: Result, ax=None):
    """Figure 6: q and q* (rad)."""
    return _pair(result, ax, "Fig. 6: generalised coordinates q and reference q*", [
        [(result["psi"], "ψ", "-"), (result["psi_ref"], "ψ*", "--")],
        [(result["phi"], "φ", "-"), (result["phi_ref"], "φ*", "--")],
    ], ["ψ [rad]", "φ [rad]"])  # fmt: skip


def plot_tracking_error(result: Result, ax=None):
    """Figure 7: e_q = q - q* (rad)."""
    return _pair(result, ax, "Fig. 7: tracking error e_q = q − q*", [
        [(result["psi"] - result["psi_ref"], "e_ψ", "-")],
        [(result["phi"] - result["phi_ref"], "e_φ", "-")],
    ], ["e_ψ [rad]", "e_φ [rad]"])  # fmt: skip


def plot_gamma(result: Result, ax=None):
    """Figure 8: auxiliary control input gamma_m of Eq. 62 (rad/s^2)."""
    return _pair(result, ax, "Fig. 8: auxiliary control input γ_m (Eq. 62)", [
        [(result["gamma_psi"], "γ_ψ", "-")], [(result["gamma_phi"], "γ_φ", "-")],
    ], ["γ_ψ [rad/s²]", "γ_φ [rad/s²]"])  # fmt: skip


def plot_rotor_speeds(result: Result, ax=None):
    """Figure 9: omega and omega* (rad/s)."""
    return _pair(result, ax, "Fig. 9: rotor speeds ω and references ω* (Eq. 64)", [
        [(result["omega_m"], "ω_m", "-"), (result["omega_m_ref"], "ω_m*", "--")],
        [(result["omega_t"], "ω_t", "-"), (result["omega_t_ref"], "ω_t*", "--")],
    ], ["ω_m [rad/s]", "ω_t [rad/s]"])  # fmt: skip


def plot_speed_error(result: Result, ax=None):
    """Figure 10: e_omega = omega - omega* (rad/s)."""
    return _pair(result, ax, "Fig. 10: rotor-speed error e_ω = ω − ω*", [
        [(result["omega_m"] - result["omega_m_ref"], "e_ωm", "-")],
        [(result["omega_t"] - result["omega_t_ref"], "e_ωt", "-")],
    ], ["e_ωm [rad/s]", "e_ωt [rad/s]"])  # fmt: skip


def plot_voltages(result: Result, ax=None):
    """Figure 11: input voltages u after saturation (V)."""
    u_max = result.config.params.u_max
    ax = _pair(result, ax, "Fig. 11: input voltages u (after saturation)", [
        [(result["u_m"], "u_m", "-")], [(result["u_t"], "u_t", "-")],
    ], ["u_m [V]", "u_t [V]"])  # fmt: skip
    for axis in ax:
        for level in (-u_max, u_max):
            axis.axhline(level, color="0.5", lw=0.8, ls=":")
    return ax


PAPER_FIGURES = {
    "fig06_q": plot_tracking,
    "fig07_e_q": plot_tracking_error,
    "fig08_gamma_m": plot_gamma,
    "fig09_omega": plot_rotor_speeds,
    "fig10_e_omega": plot_speed_error,
    "fig11_u": plot_voltages,
}


MAX_POINTS = 20_000  # points per curve of the saved figures


def thinning(rows: int, max_points: int = MAX_POINTS) -> int:
    """The stride that ``save_paper_figures`` draws a record of ``rows`` rows with."""
    return max(1, int(np.ceil(rows / max_points)))


def save_paper_figures(result: Result, folder: Path, *, formats: tuple[str, ...] = ("png",),
                       max_points: int = MAX_POINTS, workers: int = 1) -> list[Path]:
    """Figures 6-11 into ``folder`` (PNG, and PDF if asked); long runs are thinned for drawing.

    Drawn through pyplot with the current backend, each figure closed once saved; the
    backend is the caller's choice (``twinrotor simulate`` selects Agg). ``workers=2``
    draws every other figure in a forked process (:func:`in_two_processes`): the same
    files in about half the time (1.6 -> 0.8 s for the paper run).
    """
    stride = thinning(result.record.shape[0], max_points)
    thin = Result(result.config, result.record[::stride], result.metrics,
                  result.final_state, result.wall_time)
    jobs = [functools.partial(_draw, thin, name, Path(folder), formats)
            for name in PAPER_FIGURES]
    return [path for paths in in_two_processes(jobs, workers) for path in paths]


_FORKED_JOBS: list[Callable[[], Any]] = []  # what a forked process of in_two_processes runs


def _run_forked(indices: list[int]) -> list[Any]:
    return [_FORKED_JOBS[i]() for i in indices]


def in_two_processes(jobs: Sequence[Callable[[], Any]], workers: int = 2) -> list[Any]:
    """Call each of ``jobs`` (functions of no argument that draw and save figures) and
    return their results in order, every other one in a forked process when ``workers``
    is 2 or more, on Linux with two cores or more (elsewhere all in this one).

    Drawing a figure is pure Python under one GIL, so two processes take about half the
    time. The forked process inherits the jobs and their data (nothing is pickled but
    the results) and matplotlib, imported here before the fork; an error in it is raised
    here.
    """
    global _FORKED_JOBS
    jobs = list(jobs)
    if (workers < 2 or len(jobs) < 2 or not sys.platform.startswith("linux")
            or (os.cpu_count() or 1) < 2):
        return [job() for job in jobs]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import matplotlib.pyplot  # noqa: F401  (imported once, before the fork)

    _FORKED_JOBS = jobs
    try:
        with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork")) as pool:
            theirs = pool.submit(_run_forked, list(range(1, len(jobs), 2)))
            ours = [job() for job in jobs[0::2]]
            theirs = theirs.result()  # raises what the forked process raised
    finally:
        _FORKED_JOBS = []
    results: list[Any] = [None] * len(jobs)
    results[0::2], results[1::2] = ours, theirs
    return results


def _draw(result: Result, name: str, folder: Path, formats: tuple[str, ...]) -> list[Path]:
    """Figure ``name`` of ``PAPER_FIGURES`` for ``result`` (as drawn) into ``folder``, one
    file a format."""
    import matplotlib.pyplot as plt

    ax = PAPER_FIGURES[name](result)
    fig = ax[0].figure
    written = [folder / f"{name}.{fmt}" for fmt in formats]
    for path in written:
        fig.savefig(path, dpi=110)
    plt.close(fig)
    return written
