"""The batch in SIMD lanes against the scalar batch loop, in the same process, alternating.

Run:  python benchmarks/bench_lanes.py                 (1000 plants x 60 s, 3 rounds)
      python benchmarks/bench_lanes.py --runs 200 --duration 10 --rounds 5

Each round times ``simulate_batch(params=..., lanes=True)`` and then ``lanes=False`` on
the same 1000 plants at +-10 % (the paper's scenario, metrics only, 2 threads), and
checks that both give the same metrics, final states and statuses bit for bit. Prints
wall and CPU time per round, their medians and the ratio scalar / lanes; the machine is
shared, so the same-round ratio is the figure to compare.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

from twinrotor.sampling import sample_parameter_vectors
from twinrotor.simulation.batch import simulate_batch


def _timed(params: np.ndarray, duration: float, lanes: bool):
    t0, c0 = time.perf_counter(), time.process_time()
    res = simulate_batch(params=params, duration=duration, threads=2, lanes=lanes)
    return time.perf_counter() - t0, time.process_time() - c0, res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None, help="also write the figures as JSON")
    args = ap.parse_args(argv)
    params = sample_parameter_vectors(np.random.default_rng(1), args.runs, spread=0.1)
    for lanes in (True, False):  # compile (or load) both kernels outside the timing
        simulate_batch(n_runs=2, duration=0.01, threads=2, lanes=lanes)
    out: dict = {"runs": args.runs, "duration_s": args.duration, "loadavg_before": os.getloadavg(),
                 "lanes": [], "scalar": []}
    for i in range(args.rounds):
        wall_l, cpu_l, a = _timed(params, args.duration, True)
        wall_s, cpu_s, b = _timed(params, args.duration, False)
        same = (np.array_equal(a.metrics, b.metrics, equal_nan=True)
                and np.array_equal(a.final_states, b.final_states)
                and np.array_equal(a.status, b.status))
        if not same:
            raise AssertionError("lanes and scalar loop disagree")
        out["lanes"].append({"wall_s": wall_l, "cpu_s": cpu_l})
        out["scalar"].append({"wall_s": wall_s, "cpu_s": cpu_s})
        print(f"round {i + 1}: lanes {wall_l:.2f} s wall, {cpu_l:.1f} s CPU; scalar "
              f"{wall_s:.2f} s wall, {cpu_s:.1f} s CPU; bit for bit equal", flush=True)
    for key in ("wall_s", "cpu_s"):
        med_l = statistics.median(r[key] for r in out["lanes"])
        med_s = statistics.median(r[key] for r in out["scalar"])
        ratios = [s[key] / ln[key] for s, ln in zip(out["scalar"], out["lanes"], strict=True)]
        out[f"median_{key}"] = {"lanes": med_l, "scalar": med_s,
                                "ratio_median": statistics.median(ratios)}
        print(f"median {key[:-2]}: lanes {med_l:.2f} s, scalar {med_s:.2f} s; scalar / lanes "
              f"{statistics.median(ratios):.2f}x (same-round ratios "
              f"{', '.join(f'{r:.2f}' for r in ratios)})")
    out["loadavg_after"] = os.getloadavg()
    print(f"load average before {out['loadavg_before']}, after {out['loadavg_after']}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
