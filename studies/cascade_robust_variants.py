"""Screen cascade-robust variants on the ±10 % Monte Carlo study, one line per variant.

Reported in docs/robust-cascade-limits.md (How the law's settings were chosen).

The study of ``configs/montecarlo-cascade-robust.toml`` (same seed, so the same plants)
with one or more ``[controller]`` keys changed.

Run: ``python studies/cascade_robust_variants.py --runs 200 base "ki_m=[2,1]"
"observer_time=[0.5,0.2] kp_e=[10.5,3]"`` (a variant is space-separated key=JSON pairs;
``base`` the config as shipped; ``--uncertainty 0.2`` for the ±20 % level).

``--plants 46,93,109`` runs only those plants of the 1000-run study (same draws, by index)
and prints each one's max error after 20 s (mrad): the screening of docs/controllers.md's
"The 26, sorted", with ``--plants misses`` for the 26 plants the shipped config misses,
and ``--plants handover`` for the plants on which the supervisor hands over to the
predictive stage (found as the plants whose errors change when a stage that costs next to
nothing, a one-segment horizon of one model step, is switched on: the hand-over is decided
by the law alone, before the stage's settings matter). With ``handover`` each variant's
line also gives the in-band share of the whole study, the other plants counted as the law
leaves them: the way to screen the stage's own settings (``model_step``, ``horizon``,
``iterations``, ...) at the cost of the hand-over plants alone.
"""

from __future__ import annotations

import argparse
import json
import time
import tomllib
from pathlib import Path

from twinrotor.control import cascade_robust_stages as stages
from twinrotor.montecarlo import run_montecarlo

STUDY = Path(__file__).resolve().parents[1] / "configs" / "montecarlo-cascade-robust.toml"
# the plants of the 1000-run ±10 % study that the shipped config misses (exact_model_limit.py)
MISSES = (46, 93, 109, 122, 131, 225, 236, 293, 336, 351, 371, 406, 439, 443, 591, 603, 610,
          651, 685, 721, 761, 771, 779, 901, 946, 959)


def variant(spec: str) -> dict[str, object]:
    """{key: value} of a variant: 'base' or space-separated key=JSON pairs."""
    if spec == "base":
        return {}
    out = {}
    for item in spec.split():
        key, _, value = item.partition("=")
        out[key] = json.loads(value)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("variants", nargs="+")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--uncertainty", type=float, default=None)
    ap.add_argument("--plants", help="comma-separated plant indices of the 1000-run study, "
                    "or 'misses'")
    args = ap.parse_args()
    with STUDY.open("rb") as fh:
        study = tomllib.load(fh)
    for spec in args.variants:
        # the law alone: the predictive stage off unless a variant sets it
        flat, _ = stages.flatten(study["controller"])  # variants name the design's keys
        data = dict(study, controller={**flat, "horizon": 0.0, **variant(spec)})
        if args.plants == "handover":
            screen_stage(spec, study, args.uncertainty)
            continue
        if args.plants:
            plants = MISSES if args.plants == "misses" else [int(i) for i in
                                                             args.plants.split(",")]
            screen(spec, data, plants, args.uncertainty)
            continue
        start = time.perf_counter()
        res = run_montecarlo(data, runs=args.runs, uncertainty=args.uncertainty,
                             progress=False, plots=False)  # fmt: skip
        e = res.table["e_max_after"]
        print(f"{spec:45s} in band {100 * res.summary['fraction_in_band']:5.1f} %  "
              f"lost {100 * (e > 0.3).mean():4.1f} %  median {1e3 * e.median():.2f} mrad  "
              f"p95 {1e3 * e.quantile(0.95):.1f} mrad  ({time.perf_counter() - start:.0f} s)",
              flush=True)  # fmt: skip


_HANDOVER: dict = {}  # the law's errors and the hand-over plants, found once per run


def screen_stage(spec: str, study: dict, uncertainty: float | None) -> None:
    """One line: the variant of the shipped config (predictive stage as shipped unless
    the variant changes it) on the hand-over plants, its time, and the whole study's
    in-band share with the other plants as the law leaves them."""
    import numpy as np

    from exact_model_limit import settled_errors  # beside this file, in studies/
    from twinrotor.config import from_dict
    from twinrotor.montecarlo.engine import draw
    from twinrotor.montecarlo.settings import resolve_settings

    def config(changes: dict):
        """The study's config with ``changes`` (design keys) in their sub-tables."""
        controller = {k: dict(v) if isinstance(v, dict) else v
                      for k, v in study["controller"].items()}
        for key, value in changes.items():
            controller.setdefault(stages.STAGE_OF[key], {})[key] = value
        data = {k: v for k, v in study.items() if k != "montecarlo"}
        return from_dict(dict(data, controller=controller))

    cfg = config({})
    settings = resolve_settings(study["montecarlo"], runs=1000, uncertainty=uncertainty)
    draws = draw(cfg, settings)
    if not _HANDOVER:
        start = time.perf_counter()
        law = settled_errors(config({"horizon": 0.0}), draws)
        cheap = settled_errors(config({"horizon": 0.05, "segment": 0.05, "model_step": 0.05,
                                       "iterations": 1}), draws)
        plants = np.flatnonzero(~((law == cheap) | (np.isnan(law) & np.isnan(cheap))))
        _HANDOVER.update(law=law, plants=plants)
        print(f"hand-over plants: {len(plants)} of {len(law)} ({time.perf_counter() - start:.0f} s"
              f" to find them): {' '.join(map(str, plants))}", flush=True)
    law, plants = _HANDOVER["law"], _HANDOVER["plants"]
    start = time.perf_counter()
    e = settled_errors(config(variant(spec)), draws, runs=plants)
    elapsed = time.perf_counter() - start
    whole = law < settings.band
    whole[plants] = e < settings.band
    print(f"{spec:45s} hand-over plants in band {(e < settings.band).sum()} / {len(e)}, "
          f"study {100 * whole.mean():.1f} %  ({elapsed:.0f} s)", flush=True)


def screen(spec: str, data: dict, plants, uncertainty: float | None) -> None:
    """One line: how many of ``plants`` (indices of the 1000-run draws) end in the band,
    and each one's max error after the settle time (mrad)."""
    import numpy as np

    from exact_model_limit import settled_errors  # beside this file, in studies/
    from twinrotor.config import from_dict
    from twinrotor.montecarlo.engine import draw
    from twinrotor.montecarlo.settings import resolve_settings

    data = dict(data)
    table = data.pop("montecarlo")
    cfg = from_dict(data)
    settings = resolve_settings(table, runs=1000, uncertainty=uncertainty)
    start = time.perf_counter()
    e = settled_errors(cfg, draw(cfg, settings), runs=np.asarray(plants))
    print(f"{spec:45s} in band {(e < settings.band).sum()} / {len(e)}  mrad: "
          + " ".join(f"{1e3 * v:.0f}" for v in e)
          + f"  ({time.perf_counter() - start:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
