"""The predictive stage's re-plan: tangent-linear Jacobian against forward differences.

cascade-robust's receding horizon (``twinrotor.control.horizon.plan``, the shipped
settings: a 3 s horizon of 60 segments of 0.05 s, RK4 of 10 ms, an error sample every 2
steps, 3 Levenberg-Marquardt iterations; ``--model-step 0.005`` for the finer model the
stage had before, with a sample every 4 steps) follows the paper's reference for ``--duration``
s on a plant whose Table 1-5 entries are scaled by factors in [0.9, 1.1] (``--seed``),
re-planning every segment with acceleration offsets learnt as ``replan`` does. At each
re-plan the *same* problem (state, warm start, offsets, reference) is solved twice:

- ``tangent``: the shipped solver, whose Jacobian is carried along one rollout
  (``rollout_jacobian``);
- ``fd``: the same solver with the forward-difference Jacobian it had before (a column per
  planned voltage, re-simulated from its segment's start, step 1e-4 V: ``fd_eps``).

Prints the median and 90th percentile time of each, their ratio, the Jacobians' largest
relative difference, and the final costs' ratio (the tangent plan's cost over the fd
plan's, and how often either is more than 1 % lower; the loop follows the tangent
plan). Writes benchmarks/results/plan.json.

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


def timed_plan(z, x, acc, local, u_last, p, fd_eps: float | None) -> tuple[float, float]:
    """plan() on z in place: (seconds, final cost)."""
    boundaries = np.empty((N_SEG + 1, 6))
    start = time.perf_counter()
    cost = horizon.plan(z, x, acc, local, 0, 1, u_last, p, N_SEG, SEG_STEPS, EVERY, H,
                        WEIGHT, ITERATIONS, p[P.u_max], boundaries, fd_eps)
    return time.perf_counter() - start, cost


def jacobian_difference(x, z, acc, local, p) -> float:
    """Largest |J_tangent - J_fd| over the largest |J_fd| at one plan (fd step 1e-6 V), on
    the columns of voltages at least 1e-3 V inside the limit: at a voltage within the fd
    step of u_max the difference crosses the saturation, and the two differ by design
    (the tangent is the derivative inside the limit)."""
    n_samples = N_SEG * SEG_STEPS // EVERY
    r = np.empty(2 * n_samples)
    jac = np.zeros((2 * n_samples, 2 * N_SEG))
    boundaries = np.empty((N_SEG + 1, 6))
    horizon.rollout_jacobian(x, z, N_SEG, SEG_STEPS, EVERY, H, p, acc, local, 0, 1, r, jac,
                             boundaries)
    fd = horizon.fd_jacobian(x, z, N_SEG, SEG_STEPS, EVERY, H, p, acc, local, 0, 1,
                             boundaries, 1e-6)
    inside = np.abs(z) < p[P.u_max] - 1e-3
    return float(np.abs(jac - fd)[:, inside].max() / np.abs(fd).max())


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
    # compile both paths before timing
    for fd_eps in (None, FD_EPS):
        timed_plan(z.copy(), x, acc, horizon.taylor_reference(sample, N_SEG * SEG_STEPS + 1, H),
                   u_last,
                   nominal, fd_eps)
    times: dict[str, list[float]] = {"tangent": [], "fd": []}
    cost_ratio, jac_diff, errors = [], [], []
    n_plans = round(args.duration / segment)
    for k in range(n_plans):
        t = k * segment
        local = horizon.taylor_reference(reference.evaluate(t), N_SEG * SEG_STEPS + 1, H)
        z_fd = z.copy()
        dt_fd, cost_fd = timed_plan(z_fd, x, acc, local, u_last, nominal, FD_EPS)
        dt_tan, cost_tan = timed_plan(z, x, acc, local, u_last, nominal, None)
        times["fd"].append(dt_fd)
        times["tangent"].append(dt_tan)
        cost_ratio.append(cost_tan / cost_fd)
        if k % 20 == 0:
            jac_diff.append(jacobian_difference(x, z, acc, local, nominal))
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
    late = np.array(errors[len(errors) // 2:])
    result = {
        "plans": n_plans,
        "model_step": H,
        "median_ms": {k: 1e3 * v for k, v in med.items()},
        "p90_ms": {k: 1e3 * v for k, v in p90.items()},
        "speed_up_median": med["fd"] / med["tangent"],
        "jacobian_max_rel_diff": max(jac_diff),
        "cost_ratio_median": float(np.median(cost_ratio)),
        "cost_ratio_max": float(np.max(cost_ratio)),
        "share_tangent_worse_1pct": float(np.mean(np.array(cost_ratio) > 1.01)),
        "share_tangent_better_1pct": float(np.mean(np.array(cost_ratio) < 0.99)),
        "max_abs_error_second_half_rad": late.max(axis=0).tolist(),
    }
    print(f"{n_plans} re-plans of a 3 s horizon (60 segments, RK4 of {1e3 * H:g} ms, "
          "3 iterations), same problems:")
    for name in ("tangent", "fd"):
        print(f"  {name:8s} median {1e3 * med[name]:6.2f} ms   p90 {1e3 * p90[name]:6.2f} ms")
    print(f"  fd / tangent (median): {result['speed_up_median']:.2f}x")
    print(f"  Jacobians: largest relative difference {result['jacobian_max_rel_diff']:.1e}")
    print(f"  final cost tangent / fd: median {result['cost_ratio_median']:.4f}, "
          f"max {result['cost_ratio_max']:.4f}; tangent > 1 % worse in "
          f"{100 * result['share_tangent_worse_1pct']:.1f} % of the plans, > 1 % better in "
          f"{100 * result['share_tangent_better_1pct']:.1f} %")
    print(f"  tracking over the second half: max |e_psi| {late[:, 0].max():.4f} rad, "
          f"max |e_phi| {late[:, 1].max():.4f} rad")
    RESULTS.parent.mkdir(exist_ok=True)
    out = RESULTS if H == 0.01 else RESULTS.with_name(f"plan-{H:g}.json")
    out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
