"""Which of a Monte Carlo study's misses no law could hold: plants that cannot rest at the
reference's lowest or highest pitch within the voltage limit.

Reported in docs/robust-cascade-limits.md (Plants no law holds).

For each study folder (``twinrotor montecarlo ... --out DIR``: its ``config.toml`` and
``runs.parquet``), the plants are drawn again from the study's own config and seed, and
each is trimmed (``twinrotor.trim``: the voltages that hold psi at rest, phi = 0) at the
smallest and the largest psi* of the reference from the settle time on. A plant for which
either needs more than u_max cannot follow the reference there whatever the law: holding
the pitch at rest is necessary for tracking it (the reference moves slowly), not
sufficient. Prints, per study, the in-band share, the plants that cannot rest, how many of
the misses they are, and the in-band share of the others.

Run: ``python studies/unholdable_plants.py DIR [DIR ...]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from twinrotor.montecarlo import load_study
from twinrotor.montecarlo.engine import draw
from twinrotor.montecarlo.settings import resolve_settings
from twinrotor.parameters import Parameters
from twinrotor.trim import TrimError, trim


def pitch_range(cfg, after: float) -> tuple[float, float]:
    """The smallest and largest psi* from ``after`` to the end of the run (50 ms grid)."""
    t = np.arange(after, cfg.duration, 0.05)
    psi = np.array([cfg.reference.evaluate(s)[0] for s in t])
    return float(psi.min()), float(psi.max())


def cannot_rest(params: np.ndarray, psi_values: tuple[float, ...]) -> bool:
    """Whether holding any of ``psi_values`` at rest (phi = 0) needs more than u_max."""
    p = Parameters.from_vector(params)
    try:
        for psi in psi_values:
            trim(psi, 0.0, p)
    except TrimError:
        return True
    return False


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("studies", nargs="+", type=Path, help="study folders")
    args = ap.parse_args()
    for folder in args.studies:
        cfg, table = load_study(folder / "config.toml")
        settings = resolve_settings(table)
        draws = draw(cfg, settings)
        runs = pd.read_parquet(folder / "runs.parquet")
        psi_lo, psi_hi = pitch_range(cfg, settings.after)
        stuck = np.array([cannot_rest(row, (psi_lo, psi_hi)) for row in draws.params])
        missed = ~runs["in_band"].to_numpy()
        print(f"{folder}: {len(runs)} plants (seed {settings.seed}), "
              f"{100 * (~missed).mean():.1f} % in band; {stuck.sum()} cannot rest at psi* = "
              f"{psi_lo:.3f} or {psi_hi:.3f} rad within u_max, {(stuck & missed).sum()} of "
              f"the {missed.sum()} misses; the others {100 * (~missed[~stuck]).mean():.2f} % "
              "in band", flush=True)


if __name__ == "__main__":
    main()
