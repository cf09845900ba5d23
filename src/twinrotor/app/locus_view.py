"""The pole map of the page: the closed-loop poles in the s plane and a root locus, as a PNG.

Drawn by matplotlib (its object interface, no pyplot: safe in the server's worker
threads) into an image the page shows as it shows its tables, so nothing of it is a
Bokeh model the session has to keep in step. Left of the imaginary axis (dashed) is
stable: |z| < 1 is Re s < 0 for s = ln(z)/dt.
"""

from __future__ import annotations

import io

import numpy as np

from twinrotor.closed_loop import ClosedLoopPoles

__all__ = ["pole_map_png"]

WIDTH_PX, HEIGHT_PX, DPI = 370, 300, 100


def pole_map_png(closed: ClosedLoopPoles | str, locus: list | str | None,
                 label: str) -> bytes:  # fmt: skip
    """The PNG: ``closed``'s poles (black crosses) and, when ``locus`` is the list of
    ``runs.locus_at``, its poles coloured by the factor of the gain ``label`` (0.25x dark
    to 4x yellow); a message (str) or None draws no locus and says why in the title."""
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    fig = Figure(figsize=(WIDTH_PX / DPI, HEIGHT_PX / DPI), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    ax.axvline(0.0, color="#b35900", linestyle="--", linewidth=1)
    points = [(f, s) for f, poles in (locus if isinstance(locus, list) else [])
              if isinstance(poles, ClosedLoopPoles) for s in poles.s]  # fmt: skip
    if points:
        f, s = np.array([p[0] for p in points]), np.array([p[1] for p in points])
        dots = ax.scatter(s.real, s.imag, c=f, cmap="viridis", s=14,
                          norm=LogNorm(0.25, 4.0))  # fmt: skip
        bar = fig.colorbar(dots, ax=ax, ticks=[0.25, 0.5, 1, 2, 4], format="×%g", pad=0.01)
        bar.ax.minorticks_off()
        bar.ax.tick_params(labelsize=7)
    if isinstance(closed, ClosedLoopPoles):
        ax.scatter(closed.s.real, closed.s.imag, marker="x", s=40, color="black",
                   linewidths=1.5)  # fmt: skip
    if isinstance(locus, list):
        title = f"root locus: {label}"
    elif isinstance(locus, str):
        title = f"no root locus: {locus[:50]}"
    else:
        title = "closed-loop poles"
    ax.set_title(title, fontsize=8)
    ax.set_xlabel("Re s [1/s]", fontsize=8)
    ax.set_ylabel("Im s [1/s]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    out = io.BytesIO()
    fig.savefig(out, format="png")
    return out.getvalue()
