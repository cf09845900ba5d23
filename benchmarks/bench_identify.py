"""Identification: 95 % interval coverage, speed, and closing the loop on identified rigs.

Run:  python benchmarks/bench_identify.py --seeds 50            (coverage and timing)
      python benchmarks/bench_identify.py --loop 100            (closing the loop)
      python benchmarks/bench_identify.py --seeds 3 --loop 3    (a smoke run)

Synthetic rigs: the ``paper`` preset with every lumped coefficient scaled by its own
factor in [0.8, 1.2] (``tests/test_identify.synthetic_rig``), logs of the four
experiments with 4096-count encoders and 1 rad/s tacho noise, no rates. Per seed:
identify from the four logs; count, for every fitted lump, whether its 95 % interval
holds the truth; time each stage (a stage fits one 60-90 s log). Closing the loop: the
paper's cascade on the paper scenario (60 s) on each rig, with the nominal model and
then the identified model as the controller's model; the fraction of rigs whose
|e_psi| and |e_phi| stay within 0.01 rad after 20 s. Writes
benchmarks/results/identify.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import twinrotor as tr
from test_identify import record, synthetic_rig
from twinrotor.identify.experiments import EXPERIMENTS
from twinrotor.identify.lumps import LUMPS


def one_seed(seed: int, folder: Path) -> dict:
    rig, truth = synthetic_rig(seed)
    logs = [record(name, rig, folder / f"s{seed}", seed) for name in EXPERIMENTS]
    start = time.perf_counter()
    result = tr.identify(logs)
    wall = time.perf_counter() - start
    table = result.table
    covered = {n: bool(table.loc[n, "ci_low"] <= truth[n] <= table.loc[n, "ci_high"])
               for n in LUMPS if table.loc[n, "status"] == "fitted"}
    errors = {n: float(result.lumps[n] / truth[n] - 1) for n in LUMPS}
    return {"seed": seed, "wall_s": wall, "covered": covered, "rel_error": errors,
            "params": result.params, "rig": rig}


def within_band(rig: tr.Parameters, model: tr.Parameters) -> bool:
    cfg = tr.SimulationConfig(params=rig,
                              controller=tr.CascadeController(params=model), duration=60.0)
    try:
        r = tr.simulate(cfg, record_every=10)
    except (RuntimeError, tr.ControllerError):
        return False
    late = r.t >= 20.0
    e = np.maximum(np.abs(r["psi"] - r["psi_ref"]), np.abs(r["phi"] - r["phi_ref"]))[late]
    return bool(np.all(e < 0.01))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=0)
    ap.add_argument("--loop", type=int, default=0)
    args = ap.parse_args()
    out: dict = {"load_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        runs = [one_seed(1000 + s, Path(tmp)) for s in range(max(args.seeds, args.loop))]
    if runs:
        cov = [c for r in runs[: args.seeds or len(runs)] for c in r["covered"].values()]
        worst = max(abs(e) for r in runs for e in r["rel_error"].values())
        walls = [r["wall_s"] for r in runs]
        out |= {"seeds": len(runs), "coverage": float(np.mean(cov)), "n_intervals": len(cov),
                "median_identify_s_four_logs": float(np.median(walls)),
                "worst_rel_error": worst}
        print(f"95 % interval coverage {100 * out['coverage']:.1f} % over {len(cov)} intervals "
              f"({len(runs)} rigs); worst relative error {100 * worst:.2f} %; median "
              f"identify time (four logs) {out['median_identify_s_four_logs']:.1f} s")
    if args.loop:
        nominal = [within_band(r["rig"], tr.Parameters()) for r in runs[: args.loop]]
        ident = [within_band(r["rig"], r["params"]) for r in runs[: args.loop]]
        out |= {"loop_rigs": args.loop, "within_nominal": float(np.mean(nominal)),
                "within_identified": float(np.mean(ident))}
        print(f"within 0.01 rad after 20 s: nominal model {100 * np.mean(nominal):.1f} %, "
              f"identified model {100 * np.mean(ident):.1f} % ({args.loop} rigs)")
    out["load_after"] = os.getloadavg()
    path = Path(__file__).parent / "results" / "identify.json"
    path.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
