"""Screen cascade-robust variants: the Monte Carlo study of
``configs/montecarlo-cascade-robust.toml`` (same seed, so the same plants) with one or more
``[controller]`` keys changed, one line per variant.

Run: ``python benchmarks/cascade_robust_variants.py --runs 200 base "ki_m=[2,1]"
"observer_time=[0.5,0.2] kp_e=[10.5,3]"`` (a variant is space-separated key=JSON pairs;
``base`` the config as shipped; ``--uncertainty 0.2`` for the ±20 % level).
"""

from __future__ import annotations

import argparse
import json
import time
import tomllib
from pathlib import Path

from twinrotor.montecarlo import run_montecarlo

STUDY = Path(__file__).resolve().parents[1] / "configs" / "montecarlo-cascade-robust.toml"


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
    args = ap.parse_args()
    with STUDY.open("rb") as fh:
        study = tomllib.load(fh)
    for spec in args.variants:
        data = dict(study, controller={**study["controller"], **variant(spec)})
        start = time.perf_counter()
        res = run_montecarlo(data, runs=args.runs, uncertainty=args.uncertainty,
                             progress=False, plots=False)  # fmt: skip
        e = res.table["e_max_after"]
        print(f"{spec:45s} in band {100 * res.summary['fraction_in_band']:5.1f} %  "
              f"lost {100 * (e > 0.3).mean():4.1f} %  median {1e3 * e.median():.2f} mrad  "
              f"p95 {1e3 * e.quantile(0.95):.1f} mrad  ({time.perf_counter() - start:.0f} s)",
              flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
