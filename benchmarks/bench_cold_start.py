"""The first ``twinrotor simulate`` with an empty kernel cache, then a second one (warm).

Run:  python benchmarks/bench_cold_start.py [--rounds 3] [--no-plots]
      python benchmarks/bench_cold_start.py --rev REV [--rounds 3]   (REV against this checkout)
      python benchmarks/bench_cold_start.py --no-helper [--rounds 3]  (without the helper, too)

Each measurement is a fresh process ``python -m twinrotor.cli simulate --out TMP`` (the
paper's 400 s run, Figures 6-11 included unless ``--no-plots``) with ``NUMBA_CACHE_DIR``
an empty folder: every kernel it runs is compiled. A second process with the same folder
then shows what a warm cache costs (it must not compile anything again). Both are timed
as wall time and as the CPU time of the child (user + system, from ``getrusage``): on a
machine shared with other jobs the wall time grows with the load, the CPU time far less.
With ``--rev`` the revision's ``src/`` (``git archive``) and this checkout alternate,
round after round, so that both see the same load. Prints medians and bests.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
COMMAND = "NUMBA_CACHE_DIR=$(mktemp -d) twinrotor simulate --out TMP"


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _run(env: dict, out: Path, plots: bool) -> dict:
    args = [sys.executable, "-m", "twinrotor.cli", "simulate", "--out", str(out)]
    if not plots:
        args.append("--no-plots")
    cpu0, t0 = _children_cpu(), time.perf_counter()
    done = subprocess.run(args, capture_output=True, text=True, env=env, cwd="/")
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if done.returncode:
        raise RuntimeError(f"twinrotor simulate failed:\n{done.stderr}")
    return {"wall_s": wall, "cpu_s": cpu}


def measure(src: Path | None = None, plots: bool = True, helper: bool = True) -> dict:
    """One cold and one warm ``twinrotor simulate`` (``src``: a package source folder to
    run instead of the installed checkout; ``helper`` False: without the compile helper
    of ``simulation.precompile``)."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp / "cache"),
               "TWINROTOR_COMPILE_HELPER": "1" if helper else "0"}
        if src is not None:
            env["PYTHONPATH"] = str(src)
        cold = _run(env, tmp / "cold", plots)
        warm = _run(env, tmp / "warm", plots)
    return {"cold": cold, "warm": warm}


def cold_start(rounds: int, plots: bool = True, src: Path | None = None) -> dict:
    """``rounds`` measurements: their lists, medians and bests, and the machine's load."""
    runs = [measure(src, plots) for _ in range(rounds)]
    return summarize(runs, plots)


def summarize(runs: list[dict], plots: bool) -> dict:
    r: dict = {"command": COMMAND + ("" if plots else " --no-plots"), "rounds": len(runs),
               "load": _load()}
    for phase in ("cold", "warm"):
        for what in ("wall_s", "cpu_s"):
            values = [run[phase][what] for run in runs]
            r[f"{phase}_{what}"] = values
            r[f"{phase}_{what}_median"] = statistics.median(values)
            r[f"{phase}_{what}_best"] = min(values)
    return r


def describe(r: dict) -> str:
    return (f"cold: wall median {r['cold_wall_s_median']:.1f} s (best "
            f"{r['cold_wall_s_best']:.1f}), CPU median {r['cold_cpu_s_median']:.1f} s (best "
            f"{r['cold_cpu_s_best']:.1f}); warm: wall median {r['warm_wall_s_median']:.1f} s, "
            f"CPU median {r['warm_cpu_s_median']:.1f} s; {r['rounds']} rounds")


def _load() -> str:
    out = subprocess.run(["uptime"], capture_output=True, text=True).stdout
    return out.split("load average:")[-1].strip()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-plots", action="store_true", help="without the figures")
    ap.add_argument("--rev", help="also a git revision's sources, alternating with this one")
    ap.add_argument("--no-helper", action="store_true",
                    help="also this checkout without the compile helper, alternating")
    args = ap.parse_args(argv)
    plots = not args.no_plots
    print(f"load before: {_load()}")
    if args.no_helper:
        off: list[dict] = []
        on: list[dict] = []
        for _ in range(args.rounds):
            off.append(measure(None, plots, helper=False))
            on.append(measure(None, plots))
        print("without the helper: " + describe(summarize(off, plots)))
        print("this: " + describe(summarize(on, plots)))
    elif args.rev is None:
        print("this: " + describe(cold_start(args.rounds, plots)))
    else:
        with tempfile.TemporaryDirectory() as tmp:
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.rev, "src"],
                                     capture_output=True, check=True).stdout
            subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
            rev: list[dict] = []
            this: list[dict] = []
            for _ in range(args.rounds):
                rev.append(measure(Path(tmp) / "src", plots))
                this.append(measure(None, plots))
        print(f"{args.rev}: " + describe(summarize(rev, plots)))
        print("this: " + describe(summarize(this, plots)))
    print(f"load after: {_load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
