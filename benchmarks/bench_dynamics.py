"""Cost of one state-derivative evaluation: compiled ``plant_rhs`` vs the NumPy wrapper.

Run:  python benchmarks/bench_dynamics.py [--evaluations 1000000] [--repeats 7]

The compiled figure is the median over ``--repeats`` runs of a compiled loop that calls
``plant_rhs`` ``--evaluations`` times on states that change every call (angles inside the
stops, both rotor directions, so every branch and the direction-dependent coefficients are
exercised), divided by the number of calls. The loop accumulates the derivatives so the
compiler cannot drop any call. The wrapper figure times ``twinrotor.model.terms.dynamics``
(input checks, parameter vector, allocation, dispatch) from Python on the same states.
No assertion is made on either figure: this is a report, not a test.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numba
import numpy as np
from numba import njit

from twinrotor.model.plant import plant_rhs
from twinrotor.model.terms import dynamics
from twinrotor.parameters import PRESETS


@njit(cache=True)
def _rhs_loop(states, voltages, p, n: int) -> float:
    """Call plant_rhs n times, cycling through the given states; return a checksum."""
    out = np.empty(6)
    x = np.empty(6)
    m = states.shape[0]
    acc = 0.0
    for i in range(n):
        k = i % m
        for j in range(6):
            x[j] = states[k, j]
        # A per-call perturbation, so no two consecutive calls see the same state.
        x[0] += 1e-9 * i
        plant_rhs(x, voltages[k, 0], voltages[k, 1], p, 0.0, 0.0, out)
        acc += out[2] + out[3] + 1e-6 * (out[4] + out[5])
    return acc


def _states(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    p = PRESETS["paper"]
    states = np.column_stack(
        [
            rng.uniform(p.psi_min + 0.05, p.psi_max - 0.05, n),
            rng.uniform(p.phi_min + 0.05, p.phi_max - 0.05, n),
            rng.uniform(-2.0, 2.0, (n, 2)),
            rng.uniform(-400.0, 400.0, (n, 2)),
        ]
    )
    voltages = rng.uniform(-2.5, 2.5, (n, 2))
    return np.ascontiguousarray(states), np.ascontiguousarray(voltages)


def bench_compiled(n: int, repeats: int) -> list[float]:
    states, voltages = _states(1024)
    p = PRESETS["paper"].to_vector()
    _rhs_loop(states, voltages, p, 10)  # compile (or load from cache) outside the timing
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        _rhs_loop(states, voltages, p, n)
        per_call.append((time.perf_counter() - t0) / n * 1e9)
    return per_call


def bench_wrapper(n: int, repeats: int) -> list[float]:
    states, voltages = _states(1024, seed=1)
    dynamics(states[0], voltages[0])  # warm up
    m = states.shape[0]
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(n):
            dynamics(states[i % m], voltages[i % m])
        per_call.append((time.perf_counter() - t0) / n * 1e9)
    return per_call


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--evaluations", type=int, default=1_000_000, help="compiled calls/run")
    parser.add_argument("--wrapper-evaluations", type=int, default=20_000, help="wrapper calls")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    compiled = bench_compiled(args.evaluations, args.repeats)
    wrapper = bench_wrapper(args.wrapper_evaluations, args.repeats)
    c_med, w_med = statistics.median(compiled), statistics.median(wrapper)
    print(f"python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}")
    print(f"machine: {platform.machine()} {platform.processor() or ''}".rstrip())
    print(
        f"plant_rhs (compiled loop, {args.evaluations:.0e} evaluations x {args.repeats}): "
        f"median {c_med:.1f} ns/eval (min {min(compiled):.1f}, max {max(compiled):.1f})"
    )
    print(
        f"terms.dynamics (NumPy wrapper, {args.wrapper_evaluations} calls x {args.repeats}): "
        f"median {w_med / 1e3:.2f} us/call (min {min(wrapper) / 1e3:.2f}, "
        f"max {max(wrapper) / 1e3:.2f})"
    )
    print(f"ratio wrapper / compiled: {w_med / c_med:.0f}x")


if __name__ == "__main__":
    main()
