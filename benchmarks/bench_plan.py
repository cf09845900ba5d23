"""The predictive stage's re-plan: its derivative against the exact one and forward differences.

cascade-robust's receding horizon (``twinrotor.control.horizon.plan``, the shipped
settings: a 3 s horizon of 60 segments of 0.05 s, RK4 of 10 ms, an error sample every 2
steps, 3 Levenberg-Marquardt iterations; ``--model-step 0.005`` for the finer model the
stage had before, with a sample every 4 steps) follows the paper's reference for ``--duration``
s on a plant whose Table 1-5 entries are scaled by factors in [0.9, 1.1] (``--seed``),
re-planning every segment with acceleration offsets learnt as ``replan`` does. At each
re-plan the *same* problem (state, warm start, offsets, reference) is solved three ways:

- ``planner``: the shipped solver, whose Jacobian is carried along one rollout
  (``rollout_jacobian``) with the model's derivative taken once per RK4 step;
- ``exact``: the same, with the derivative taken at each of the four RK4 stages (the
  step's exact tangent, four times the model evaluations);
- ``fd``: the same solver with the forward-difference Jacobian it had before (a column per
  planned voltage, re-simulated from its segment's start, step 1e-4 V: ``fd_eps``).

Prints the median and 90th percentile time of each, their ratios to the planner's, the
Jacobians' largest relative difference from the forward differences, and the final costs'
ratios (the planner's cost over each other's, and how often either is more than 1 %
lower; the loop follows the planner's plan). Writes benchmarks/results/plan.json.

    python benchmarks/bench_plan.py                 # 10 s, 200 re-plans
    python benchmarks/bench_plan.py --duration 2    # a smoke run
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from twinrotor.control import horizon
from twinrotor.model import layout as P
from twinrotor.parameters import Parameters
from twinrotor.references import PaperReference
from twinrotor.simulation.blas import ONE_BLAS_THREAD

RESULTS = Path(__file__).resolve().parent / "results" / "plan.json"  # plan-H.json off 10 ms
N_SEG, WEIGHT, ITERATIONS, GAIN = 60, 0.03, 3, 0.2
SEGMENT, SAMPLE = 0.05, 0.02  # s: the re-planning period, the error samples' spacing
SEG_STEPS, EVERY, H = 5, 2, 0.01  # the shipped model step; main() may change them
FD_EPS = 1e-4  # the forward-difference step the solver used


def scaled_plant(seed: int) -> np.ndarray:
    """The paper's parameters, each positive lumped entry scaled by a factor in [0.9, 1.1]."""
    p = Parameters().to_vector()
    rng = np.random.default_rng(seed)
    scale = rng.uniform(0.9, 1.1, p.size)
    scale[P.u_max] = 1.0
    return p * scale


SOLVERS = {"planner": (None, False), "exact": (None, True), "fd": (FD_EPS, True)}


def timed_plan(z, x, acc, local, u_last, p, solver: str) -> tuple[float, float]:
    """plan() on z in place with one of SOLVERS: (seconds, final cost)."""
    fd_eps, every_stage = SOLVERS[solver]
    boundaries = np.empty((N_SEG + 1, 6))
    start = time.perf_counter()
    cost = horizon.plan(z, x, acc, local, 0, 1, u_last, p, N_SEG, SEG_STEPS, EVERY, H,
                        WEIGHT, ITERATIONS, p[P.u_max], boundaries, fd_eps, every_stage)
    return time.perf_counter() - start, cost


def jacobian_differences(x, z, acc, local, p) -> dict[str, float]:
    """Largest |J - J_fd| over the largest |J_fd| at one plan (fd step 1e-6 V) of the
    planner's and the exact derivative, on the columns of voltages at least 1e-3 V inside
    the limit: at a voltage within the fd step of u_max the difference crosses the
    saturation, and the two differ by design (the tangent is the derivative inside the
    limit)."""
    n_samples = N_SEG * SEG_STEPS // EVERY
    r = np.empty(2 * n_samples)
    boundaries = np.empty((N_SEG + 1, 6))
    jac = {}
    for name, every_stage in (("planner", False), ("exact", True)):
        jac[name] = np.zeros((2 * n_samples, 2 * N_SEG))
        horizon.rollout_jacobian(x, z, N_SEG, SEG_STEPS, EVERY, H, p, acc, local, 0, 1, r,
                                 jac[name], boundaries, every_stage)
    fd = horizon.fd_jacobian(x, z, N_SEG, SEG_STEPS, EVERY, H, p, acc, local, 0, 1,
                             boundaries, 1e-6)
    inside = np.abs(z) < p[P.u_max] - 1e-3
    return {name: float(np.abs(j - fd)[:, inside].max() / np.abs(fd).max())
            for name, j in jac.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="s of reference followed")
    ap.add_argument("--seed", type=int, default=7, help="seed of the plant's scale factors")
    ap.add_argument("--model-step", type=float, default=0.01, help="RK4 step of the model (s)")
    args = ap.parse_args()
    global SEG_STEPS, EVERY, H
    H = args.model_step
    SEG_STEPS, EVERY = round(SEGMENT / H), round(SAMPLE / H)
    nominal, plant = Parameters().to_vector(), scaled_plant(args.seed)
    reference = PaperReference()
    sample = reference.evaluate(0.0)
    x = np.array([sample[0], sample[1], 0.0, 0.0, 0.0, 0.0])
    z, acc, u_last = np.zeros(2 * N_SEG), np.zeros(4), np.zeros(2)
    segment = SEG_STEPS * H
    for solver in SOLVERS:  # compile every path before timing
        timed_plan(z.copy(), x, acc, horizon.taylor_reference(sample, N_SEG * SEG_STEPS + 1, H),
                   u_last, nominal, solver)
    times: dict[str, list[float]] = {name: [] for name in SOLVERS}
    costs: dict[str, list[float]] = {name: [] for name in SOLVERS}
    jac_diff: dict[str, list[float]] = {"planner": [], "exact": []}
    errors = []
    n_plans = round(args.duration / segment)
    with ONE_BLAS_THREAD:  # as the loops plan
        for k in range(n_plans):
            t = k * segment
            local = horizon.taylor_reference(reference.evaluate(t), N_SEG * SEG_STEPS + 1, H)
            for solver in ("fd", "exact", "planner"):  # the loop follows the last one's plan
                z_solver = z.copy()
                seconds, cost = timed_plan(z_solver, x, acc, local, u_last, nominal, solver)
                times[solver].append(seconds)
                costs[solver].append(cost)
            z = z_solver
            if k % 20 == 0:
                for name, value in jacobian_differences(x, z, acc, local, nominal).items():
                    jac_diff[name].append(value)
            predicted = x.copy()
            for _ in range(SEG_STEPS):  # the model's prediction and the plant's response
                horizon.model_step(predicted, z[0], z[N_SEG], nominal, acc, H)
                horizon.model_step(x, z[0], z[N_SEG], plant, np.zeros(4), H)
            acc += GAIN * (x[2:] - predicted[2:]) / segment
            u_last[:] = z[0], z[N_SEG]
            for a in range(2):
                z[a * N_SEG:(a + 1) * N_SEG - 1] = z[a * N_SEG + 1:(a + 1) * N_SEG].copy()
            errors.append(np.abs(x[:2] - reference.evaluate(t + segment)[:2]))
    med = {name: float(np.median(v)) for name, v in times.items()}
    p90 = {name: float(np.percentile(v, 90)) for name, v in times.items()}
    planner = np.array(costs["planner"])
    ratios = {name: planner / np.array(costs[name]) for name in ("exact", "fd")}
    late = np.array(errors[len(errors) // 2:])
    result = {
        "plans": n_plans,
        "model_step": H,
        "median_ms": {k: 1e3 * v for k, v in med.items()},
        "p90_ms": {k: 1e3 * v for k, v in p90.items()},
        "time_over_planner_median": {k: med[k] / med["planner"] for k in ("exact", "fd")},
        "jacobian_max_rel_diff_from_fd": {k: max(v) for k, v in jac_diff.items()},
        "cost_planner_over": {k: {
            "median": float(np.median(v)), "max": float(np.max(v)),
            "share_planner_worse_1pct": float(np.mean(v > 1.01)),
            "share_planner_better_1pct": float(np.mean(v < 0.99))} for k, v in ratios.items()},
        "max_abs_error_second_half_rad": late.max(axis=0).tolist(),
    }
    print(f"{n_plans} re-plans of a 3 s horizon (60 segments, RK4 of {1e3 * H:g} ms, "
          "3 iterations), same problems:")
    for name in SOLVERS:
        ratio = "" if name == "planner" else f"   {med[name] / med['planner']:.2f}x the planner"
        print(f"  {name:8s} median {1e3 * med[name]:6.2f} ms   p90 {1e3 * p90[name]:6.2f} ms"
              + ratio)
    for name, v in result["jacobian_max_rel_diff_from_fd"].items():
        print(f"  Jacobian of {name}: largest relative difference from fd {v:.1e}")
    for name, c in result["cost_planner_over"].items():
        print(f"  final cost planner / {name}: median {c['median']:.4f}, max {c['max']:.4f}; "
              f"planner > 1 % worse in {100 * c['share_planner_worse_1pct']:.1f} % of the "
              f"plans, > 1 % better in {100 * c['share_planner_better_1pct']:.1f} %")
    print(f"  tracking over the second half: max |e_psi| {late[:, 0].max():.4f} rad, "
          f"max |e_phi| {late[:, 1].max():.4f} rad")
    RESULTS.parent.mkdir(exist_ok=True)
    out = RESULTS if H == 0.01 else RESULTS.with_name(f"plan-{H:g}.json")
    out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
