"""Identification: recovery, 95 % interval coverage, speed, and closing the loop.

Run:  python benchmarks/bench_identify.py --seeds 50 --workers 2          (coverage, timing)
      python benchmarks/bench_identify.py --seeds 100 --loop --workers 2  (and closing the loop)
      python benchmarks/bench_identify.py --seeds 3 --loop                (a smoke run)
      python benchmarks/bench_identify.py --speed 5                       (one 60 s log, alone)

Synthetic rigs: the ``paper`` preset with every lumped coefficient scaled by its own
factor in [0.8, 1.2] (``tests/test_identify.synthetic_rig``, seeds 1001, 1002, ...),
logs of the four open-loop experiments (rotors, pitch-swing, pitch-thrust, yaw; with
``--extra`` also yaw-free and coupled) with 4096-count encoders and 1 rad/s tacho noise,
no rates. Per seed: identify from the four logs; the relative error of every lump and
whether its 95 % interval holds the truth; the time of each stage (a stage fits one
60-90 s log). With ``--loop``: the paper's cascade on the paper scenario (60 s) on the
rig, with the nominal model and then the identified model as the controller's model;
whether |e_psi| and |e_phi| stay within 0.01 rad after 20 s.

Each seed's result is appended as one JSON line to ``--out`` (default
benchmarks/results/identify.jsonl) as soon as it is done, and seeds already in the file
are skipped: an interrupted run resumes, and a partial run still gives figures. The
summary goes to the same name with ``.json``.
``--speed N`` times identification from one 60 s log (pitch-thrust: the costliest
60 s stage, with the rotors held at their fitted values) N times in this process and
prints the median; run it alone for a figure comparable with the 30 s goal.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

ROTOR_TOL, TOL = 0.01, 0.03


def one_seed(seed: int, loop: bool, extra: bool = False) -> dict:
    import twinrotor as tr
    from test_identify import FOUR, record, synthetic_rig
    from twinrotor.identify.lumps import LUMPS

    rig, truth = synthetic_rig(seed)
    names = [*FOUR, *(("yaw-free", "coupled") if extra else ())]
    with tempfile.TemporaryDirectory() as tmp:
        logs = [record(name, rig, Path(tmp), seed) for name in names]
        start = time.perf_counter()
        result = tr.identify(logs)
        wall = time.perf_counter() - start
    table = result.table
    out = {"seed": seed, "wall_s": wall,
           "stage_s": {s.experiment: s.wall for s in result.stages},
           "covered": {n: bool(table.loc[n, "ci_low"] <= truth[n] <= table.loc[n, "ci_high"])
                       for n in LUMPS if table.loc[n, "status"] != "held"},
           "rel_error": {n: float(result.lumps[n] / truth[n] - 1) for n in LUMPS}}
    out["recovered"] = all(abs(e) <= (ROTOR_TOL if LUMPS[n].experiment == "rotors" else TOL)
                           for n, e in out["rel_error"].items())
    if loop:
        out["within_nominal"] = within_band(rig, tr.Parameters())
        out["within_identified"] = within_band(rig, result.params)
    return out


def within_band(rig, model) -> bool:
    import twinrotor as tr

    cfg = tr.SimulationConfig(params=rig,
                              controller=tr.CascadeController(params=model), duration=60.0)
    try:
        r = tr.simulate(cfg, record_every=10)
    except (RuntimeError, tr.ControllerError):
        return False
    late = r.t >= 20.0
    e = np.maximum(np.abs(r["psi"] - r["psi_ref"]), np.abs(r["phi"] - r["phi_ref"]))[late]
    return bool(np.all(e < 0.01))


def _worker(args: tuple[int, bool, bool]) -> dict:
    return one_seed(*args)


def summarise(rows: list[dict]) -> dict:
    cov = [c for r in rows for c in r["covered"].values()]
    out = {"seeds": len(rows), "coverage": float(np.mean(cov)), "n_intervals": len(cov),
           "recovered": int(sum(r["recovered"] for r in rows)),
           "not_recovered": [r["seed"] for r in rows if not r["recovered"]],
           "worst_rel_error": max(abs(e) for r in rows for e in r["rel_error"].values()),
           "median_identify_s_four_logs": float(np.median([r["wall_s"] for r in rows]))}
    stages = {k for r in rows for k in r["stage_s"]}
    out["median_stage_s"] = {k: float(np.median([r["stage_s"][k] for r in rows
                                                 if k in r["stage_s"]])) for k in stages}
    looped = [r for r in rows if "within_nominal" in r]
    if looped:
        out |= {"loop_rigs": len(looped),
                "within_nominal": float(np.mean([r["within_nominal"] for r in looped])),
                "within_identified": float(np.mean([r["within_identified"] for r in looped]))}
    return out


def speed(repeats: int) -> None:
    import twinrotor as tr
    from test_identify import record, synthetic_rig

    rig, _ = synthetic_rig(1001)
    with tempfile.TemporaryDirectory() as tmp:
        rotors = tr.identify([record("rotors", rig, Path(tmp), 1001)])
        log = record("pitch-thrust", rig, Path(tmp), 1001)
        walls = []
        for _ in range(repeats + 1):  # the first run compiles
            start = time.perf_counter()
            tr.identify([log], base=rotors.params)
            walls.append(time.perf_counter() - start)
    print(f"identify from one 60 s log (pitch-thrust): median {np.median(walls[1:]):.1f} s "
          f"over {repeats} runs (min {min(walls[1:]):.1f} s); load {os.getloadavg()[0]:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=0, help="rigs 1001 .. 1000 + SEEDS")
    ap.add_argument("--loop", action="store_true", help="also close the loop on each rig")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--extra", action="store_true",
                    help="also record and fit the yaw-free and coupled experiments")
    ap.add_argument("--speed", type=int, default=0, help="time one 60 s log N times")
    ap.add_argument("--out", type=Path,
                    default=Path(__file__).parent / "results" / "identify.jsonl")
    args = ap.parse_args()
    if args.speed:
        speed(args.speed)
    if not args.seeds:
        return
    args.out.parent.mkdir(parents=True, exist_ok=True)
    done = {}
    if args.out.exists():
        for line in args.out.read_text().splitlines():
            row = json.loads(line)
            done[row["seed"]] = row
    todo = [s for s in range(1001, 1001 + args.seeds)
            if s not in done or (args.loop and "within_nominal" not in done[s])]
    print(f"load {os.getloadavg()[0]:.1f}; {len(todo)} seeds to run", flush=True)
    with args.out.open("a") as fh:
        if args.workers > 1:
            os.environ.setdefault("NUMBA_NUM_THREADS", "1")
            pool = ProcessPoolExecutor(args.workers)
            results = pool.map(_worker, [(s, args.loop, args.extra) for s in todo])
        else:
            results = (one_seed(s, args.loop, args.extra) for s in todo)
        for row in results:
            done[row["seed"]] = row
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            print(f"seed {row['seed']}: {row['wall_s']:.1f} s, recovered {row['recovered']}, "
                  f"worst {100 * max(abs(e) for e in row['rel_error'].values()):.2f} %"
                  + (f", within: nominal {row['within_nominal']}, identified "
                     f"{row['within_identified']}" if "within_nominal" in row else ""),
                  flush=True)
    if args.workers > 1:
        pool.shutdown()
    rows = [done[s] for s in range(1001, 1001 + args.seeds) if s in done]
    out = summarise(rows) | {"load_end": os.getloadavg()}
    args.out.with_suffix(".json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))
    print(f"95 % interval coverage {100 * out['coverage']:.1f} % over {out['n_intervals']} "
          f"intervals ({out['seeds']} rigs); recovered {out['recovered']}/{out['seeds']}; "
          f"worst relative error {100 * out['worst_rel_error']:.2f} %")
    if "loop_rigs" in out:
        print(f"within 0.01 rad after 20 s: nominal model {100 * out['within_nominal']:.1f} %, "
              f"identified model {100 * out['within_identified']:.1f} % "
              f"({out['loop_rigs']} rigs)")


if __name__ == "__main__":
    main()
