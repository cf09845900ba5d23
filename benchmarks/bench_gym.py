"""Environment steps per second: single env, native vector env, Gymnasium's SyncVectorEnv.

One env step = one 10 ms control period = 10 RK4 steps of the full plant (defaults).
Each figure is the median of ``--repeats`` timed runs after a warm-up (compilation is
excluded and reported separately). Actions are drawn once beforehand, so the timing is
the env's alone. Run:  python benchmarks/bench_gym.py [--steps 2000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numba
import numpy as np

from twinrotor.gym import TwinRotorEnv, TwinRotorVectorEnv


def _median_rate(fn, n_env_steps: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return n_env_steps / statistics.median(times)


def bench_single(steps: int, repeats: int) -> float:
    env = TwinRotorEnv(episode_time=1e9, terminate_at_stops=False)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, 2))

    def run() -> None:
        for a in actions:
            env.step(a)

    run()
    return _median_rate(run, steps, repeats)


def bench_vector(n: int, steps: int, repeats: int, parallel: bool) -> float:
    venv = TwinRotorVectorEnv(n, parallel=parallel, episode_time=1e9, terminate_at_stops=False)
    venv.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, n, 2))

    def run() -> None:
        for a in actions:
            venv.step(a)

    run()
    return _median_rate(run, steps * n, repeats)


def bench_sync(n: int, steps: int, repeats: int) -> float:
    import gymnasium

    venv = gymnasium.vector.SyncVectorEnv(
        [lambda: TwinRotorEnv(episode_time=1e9, terminate_at_stops=False)] * n
    )
    venv.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, n, 2))

    def run() -> None:
        for a in actions:
            venv.step(a)

    run()
    return _median_rate(run, steps * n, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per timed run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 256])
    args = parser.parse_args()

    start = time.perf_counter()
    TwinRotorEnv().reset(seed=0)
    env = TwinRotorEnv()
    env.reset(seed=0)
    env.step(np.zeros(2))
    v = TwinRotorVectorEnv(2)
    v.reset(seed=0)
    v.step(np.zeros((2, 2)))
    warm = time.perf_counter() - start
    print(f"numba threads: {numba.get_num_threads()}, cpus: {os.cpu_count()}; "
          f"first env + vector step (load or compile): {warm:.2f} s")

    rows = [("TwinRotorEnv", 1, bench_single(args.steps, args.repeats))]
    for n in args.sizes:
        steps = max(50, args.steps // max(1, n // 16))
        for parallel in (False, True):
            name = f"TwinRotorVectorEnv/{'prange' if parallel else 'serial'}"
            rows.append((name, n, bench_vector(n, steps, args.repeats, parallel)))
    n_sync = 64
    rows.append(("SyncVectorEnv", n_sync, bench_sync(n_sync, max(50, args.steps // 8),
                                                    args.repeats)))
    base = rows[0][2]
    print(f"\n{'env':<26} {'num_envs':>8} {'env steps/s':>12} {'vs single':>10} "
          f"{'sim s/wall s':>13}")
    for name, n, rate in rows:
        print(f"{name:<26} {n:>8} {rate:>12,.0f} {rate / base:>9.1f}x {rate * 0.01:>13,.0f}")


if __name__ == "__main__":
    main()
