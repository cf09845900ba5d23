"""A/B timing of the 400 s paper run: this checkout against a git revision and the C loop.

Run:  python benchmarks/bench_ab.py REV [--rounds 5] [--duration 400]
      python benchmarks/bench_ab.py REV --vector-env 256   (env steps/s of the vector env)

REV's ``src/`` is extracted into a temporary folder (``git archive``) and run with the
same interpreter; each round times, in fresh processes one after the other, REV's
``simulate()``, this checkout's and the C reference (``bench_c_reference``), so a
machine shared with other jobs loads them alike. Each child warms its kernel first and
reports the best of 3 calls; the script prints best and median over the rounds, the
ratios, and whether the two final states are bit for bit equal (and how far apart).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

_CHILD = r"""
import json, sys, time
import twinrotor
duration, every = float(sys.argv[1]), int(sys.argv[2])
twinrotor.simulate(duration=0.01)
times, cpu = [], []
for _ in range(3):
    t0, c0 = time.perf_counter(), time.thread_time()
    r = twinrotor.simulate(duration=duration, record_every=every)
    times.append(time.perf_counter() - t0)
    cpu.append(time.thread_time() - c0)
print(json.dumps({"best": min(times), "cpu": min(cpu), "final": r.final_state.tolist(),
                  "metrics": r.metrics, "file": twinrotor.__file__}))
"""


_GYM_CHILD = r"""
import json, sys
sys.path.insert(0, sys.argv[2])
import bench_gym
n, parallel = int(sys.argv[1]), sys.argv[3] == "1"
print(json.dumps({"rate": bench_gym.bench_vector(n, 200, 5, parallel=parallel)}))
"""


def _gym_child(src: Path | None, n: int, parallel: bool = True) -> float:
    """Env steps/s of the native vector env of n envs (median of 5 x 200 steps)."""
    import os

    env = None if src is None else {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run([sys.executable, "-c", _GYM_CHILD, str(n), str(HERE),
                          "1" if parallel else "0"],
                         capture_output=True, text=True, check=False, env=env, cwd="/")
    if out.returncode:
        raise RuntimeError(f"child failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])["rate"]


def _child(src: Path | None, duration: float, every: int) -> dict:
    env = None
    if src is not None:
        import os

        env = {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run([sys.executable, "-c", _CHILD, str(duration), str(every)],
                         capture_output=True, text=True, check=False, env=env, cwd="/")
    if out.returncode:
        raise RuntimeError(f"child failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=400.0)
    ap.add_argument("--record-every", type=int, default=1000)
    ap.add_argument("--vector-env", type=int, default=0, metavar="N",
                    help="time the native vector env of N envs (prange) instead")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.rev, "src"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
        if args.vector_env:
            rates: dict[str, list[float]] = {"rev": [], "this": []}
            for _ in range(args.rounds):
                rates["rev"].append(_gym_child(tmp / "src", args.vector_env))
                rates["this"].append(_gym_child(None, args.vector_env))
            for name, r in rates.items():
                print(f"{name:>4}: vector env N={args.vector_env}: best {max(r) / 1e3:.0f} k, "
                      f"median {statistics.median(r) / 1e3:.0f} k env steps/s")
            print(f"this/rev best {max(rates['this']) / max(rates['rev']):.2f}x")
        else:
            ab(tmp / "src", None, args.rounds, args.duration, args.record_every)
    return 0


def ab(src_a: Path, src_b: Path | None, rounds: int, duration: float, every: int) -> None:
    """Print the A/B/C timings: package sources ``src_a`` ("rev"), ``src_b`` ("this",
    None for the installed checkout) and the C reference."""
    import bench_c_reference as cref
    from twinrotor.config import SimulationConfig

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        exe = cref.build(tmp)
        inp = tmp / "input.txt"
        cref.write_input(SimulationConfig(duration=duration), inp)
        rows: dict[str, list[float]] = {"rev": [], "this": [], "c": []}
        cpu: dict[str, list[float]] = {"rev": [], "this": [], "c": []}
        for _ in range(rounds):
            a = _child(src_a, duration, every)
            b = _child(src_b, duration, every)
            c = cref.run_c(exe, inp, every)
            rows["rev"].append(a["best"])
            rows["this"].append(b["best"])
            rows["c"].append(c["seconds"])
            cpu["rev"].append(a["cpu"])
            cpu["this"].append(b["cpu"])
            cpu["c"].append(c["cpu_seconds"])
    diff = np.abs(np.array(a["final"]) - np.array(b["final"]))
    met = max(abs(a["metrics"][k] - b["metrics"][k]) for k in a["metrics"]
              if a["metrics"][k] == a["metrics"][k])
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    for name, t in rows.items():
        print(f"{name:>4}: wall best {min(t) * 1e3:7.1f} ms, median "
              f"{statistics.median(t) * 1e3:7.1f} ms; CPU best {min(cpu[name]) * 1e3:7.1f} ms, "
              f"median {statistics.median(cpu[name]) * 1e3:7.1f} ms")
    print(f"CPU time: this/rev best {min(cpu['this']) / min(cpu['rev']):.3f}, median "
          f"{statistics.median(cpu['this']) / statistics.median(cpu['rev']):.3f}; this/C best "
          f"{min(cpu['this']) / min(cpu['c']):.2f}, "
          f"rev/C best {min(cpu['rev']) / min(cpu['c']):.2f}")
    print(f"this/rev best {min(rows['this']) / min(rows['rev']):.3f}, median "
          f"{statistics.median(rows['this']) / statistics.median(rows['rev']):.3f}; "
          f"this/C best {min(rows['this']) / min(rows['c']):.2f}, rev/C best "
          f"{min(rows['rev']) / min(rows['c']):.2f}")
    print(f"final state: bit-equal {bool(np.all(diff == 0))}, max |diff| {diff.max():.2e}; "
          f"max metric diff {met:.2e}; load {uptime.split('load average:')[1].strip()}")


if __name__ == "__main__":
    raise SystemExit(main())
