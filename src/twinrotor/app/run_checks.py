"""What a run that did not fail can still get wrong, said on the page: saturation, a limit
cycle, an unstable linearized loop.

A run that diverges stops with an error (``SimulationDiverged``); these are the runs
that end and whose metrics look like numbers. Each check looks at the settled part of
the run (t >= the metrics' ``settle_time``), where the start's transient is over:

* **saturation**: a voltage at +-u_max during more than :data:`SATURATION_SHARE` of it;
* **limit cycle**: a tracking error that keeps swinging: in the last half of the settled
  part its peak-to-peak exceeds :data:`CYCLE_BANDS` times the metrics' band and it
  crosses its mean at least :data:`CYCLE_CROSSINGS` times (a slow drift does not);
* **unstable loop**: a closed-loop pole of the sampled loop linearized at the operating
  point shown (``twinrotor.closed_loop``) on or outside the unit circle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twinrotor import Result
from twinrotor.closed_loop import ClosedLoopPoles

__all__ = ["RunWarning", "loop_warning", "run_warnings"]

SATURATION_SHARE = 0.2  # of the settled time
CYCLE_BANDS = 5.0  # peak-to-peak, in metric bands
CYCLE_CROSSINGS = 6  # crossings of the mean in the last half of the settled time


@dataclass(frozen=True)
class RunWarning:
    """One warning: ``kind`` (saturation, limit-cycle, unstable), the signal, the text."""

    kind: str
    signal: str
    text: str


MIN_SETTLED = 10  # samples of the settled part below which nothing is checked


def run_warnings(result: Result) -> list[RunWarning]:
    """The saturation and limit-cycle warnings of ``result`` (see the module docstring);
    none for a run that ends before its settled part begins (all of it is the start)."""
    out: list[RunWarning] = []
    mask = result.t >= result.config.options.settle_time
    if np.count_nonzero(mask) < MIN_SETTLED:
        return out
    t0 = float(result.t[mask][0])
    u_max = result.config.params.u_max
    for name in ("u_m", "u_t"):
        share = float(np.mean(np.abs(result[name][mask]) >= u_max * (1 - 1e-9)))
        if share > SATURATION_SHARE:
            out.append(RunWarning("saturation", name, f"{name} is saturated {100 * share:.0f} %"
                                  f" of the time after t = {t0:g} s"))  # fmt: skip
    band = result.config.options.band
    t = result.t[mask]
    late = t >= t[0] + 0.5 * (t[-1] - t[0])
    for axis, symbol in (("psi", "ψ"), ("phi", "φ")):
        e = (result[axis + "_ref"] - result[axis])[mask][late]
        swing = float(np.ptp(e))  # MIN_SETTLED leaves at least 5 samples here
        centred = np.sign(e - e.mean())
        crossings = int(np.count_nonzero(centred[1:] * centred[:-1] < 0))
        if swing > CYCLE_BANDS * band and crossings >= CYCLE_CROSSINGS:
            span = float(t[late][-1] - t[late][0])
            period = 2.0 * span / crossings
            out.append(RunWarning(
                "limit-cycle", "e_" + axis,
                f"e_{symbol} keeps swinging: {swing:.3g} rad peak to peak, about every "
                f"{period:.2g} s, until the end (a limit cycle?)",
            ))  # fmt: skip
    return out


def loop_warning(poles: ClosedLoopPoles) -> RunWarning | None:
    """A warning when the linearized sampled loop is not stable, else None."""
    if poles.stable:
        return None
    p = poles.point
    worst = poles.s[np.argmax(np.abs(poles.z))]
    return RunWarning(
        "unstable", "poles",
        f"the loop linearized at ψ = {p.psi:+.3f}, φ = {p.phi:+.3f} rad is unstable: a pole "
        f"at s = {worst.real:+.3g} {'±' if worst.imag else ''}"
        f"{f'{abs(worst.imag):.3g}j ' if worst.imag else ''}1/s (|z| = "
        f"{poles.spectral_radius:.4f} at the controller period {1000 * poles.dt:g} ms)",
    )  # fmt: skip
