"""How fast is twinrotor, side by side with python-control and SciPy, at matched accuracy?

Run:  python benchmarks/bench_speed.py            (full, about 10 min on 2 loaded cores)
      python benchmarks/bench_speed.py --quick    (20 s horizon, fewer repeats, ~2 min)
      python benchmarks/bench_speed.py --goals    (the goals table only, ~4 min; --no-study: ~2)

Prints a table; with --out FILE also writes the raw figures as JSON (the README's come
from --out benchmarks/results/speed.json). Figures
are medians over ``--repeats`` (wall clock, perf_counter); a baseline that takes more
than ``SLOW`` seconds is timed once. The machine is shared: the load average before and
after is in the JSON, and ratios (measured back to back) are more telling than times.

What is timed
(a) ``twinrotor.simulate`` of the paper scenario (60 s and 400 s, dt 1 ms, controller
    sampled every step, RK4), record every step and every 1000th, cache warm, one thread.
(b) The same closed loop written by a user in plain Python (``_numpy_model.py``, checked
    here against ``twinrotor.dynamics`` at random states), integrated by
    ``scipy.integrate.solve_ivp`` (RK45) and by python-control (``nlsys`` +
    ``input_output_response``, RK45), with the controller evaluated continuously.
(c) ``simulate_batch`` throughput (runs/s) for 60 s runs, N = 1, 100, 1000, 2 threads.
(d) JIT compile time: cold (fresh cache folder) and warm (new process, cache present).
(e) Peak RSS of a process running the 1000-run batch with metrics only.
(f) ``twinrotor simulate --no-plots --duration 60`` in a fresh process, cache warm.

Matched accuracy, and against which reference
The baselines solve the *continuous* loop (controller evaluated at every RHS call);
twinrotor solves the *sampled* loop (controller every 1 ms, zero-order hold). The two are
different problems: their exact solutions differ by ~1e-4 rad at 60 s (the start-up and
the Coulomb stiction of the pitch at t ~ 21 s, where the held voltage and the continuous
one select different sliding motions). No tolerance removes that difference, so each
method's *integration* error is measured against a tight solution of its own problem:

* twinrotor: the same sampled loop with 100 RK4 substeps per controller period;
* baselines: ``integrate_continuous`` (DOP853 on the compiled kernels) at rtol 1e-7
  (full) or 1e-10 (quick, 20 s horizon). rtol 1e-10 over 60 s does not finish in 10 min:
  in the stiction episode dpsi chatters around 0 and the step size collapses.

The baseline tolerance is then the loosest of a sweep whose final-angle error is within
2x of twinrotor's ("about as well"); python-control is also timed at the loosest
tolerance that is strictly at least as accurate, when that is a different one.
twinrotor's distance to the continuous reference (the sampling effect, not an
integration error) is reported too.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import _numpy_model as nm  # noqa: E402
import twinrotor  # noqa: E402
from twinrotor.config import SimulationConfig  # noqa: E402
from twinrotor.sampling import sample_parameter_vectors  # noqa: E402
from twinrotor.simulation.accuracy import integrate_continuous  # noqa: E402
from twinrotor.simulation.batch import simulate_batch  # noqa: E402

SLOW = 20.0  # s: a baseline slower than this is timed once
GOALS = {
    "single_400s_s": 0.25,
    "speedup_vs_python_control": 200.0,
    "batch_1000x60s_s": 20.0,
    "batch_1000_peak_rss_mib": 1024.0,
    "cli_60s_s": 2.0,
}


def _median_time(fn, repeats: int) -> tuple[float, list[float], object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        if times[0] > SLOW:
            break
    return statistics.median(times), times, out


def _angle_error(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(x)[:2] - np.asarray(ref)[:2])))


def _log(msg: str) -> None:
    print(msg, flush=True)


# ---------------------------------------------------------------- (b) honesty check
def check_numpy_model(n: int = 2000) -> float:
    """Largest relative difference between the NumPy model and twinrotor.dynamics."""
    rng = np.random.default_rng(0)
    worst = 0.0
    for i in range(n):
        x = np.concatenate([[rng.uniform(-1.1, 1.27), rng.uniform(-2.9, 2.9)],
                            rng.uniform(-2, 2, 2), rng.uniform(-400, 400, 2)])
        if i % 7 == 0:
            x[2] = 0.0  # sgn(0) branch of the Coulomb friction
        if i % 11 == 0:
            x[0] = nm.P["psi_max"]  # resting contact at a stop
        u = rng.uniform(-3.0, 3.0, 2)
        a = twinrotor.dynamics(x, u)
        b = np.array(nm.plant_rhs(x, u[0], u[1]))
        worst = max(worst, float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(a)))))
    if worst > 1e-12:
        raise AssertionError(f"NumPy baseline disagrees with twinrotor.dynamics: {worst:.3e}")
    return worst


# ---------------------------------------------------------------- (a) single runs
def bench_single(repeats: int) -> dict:
    twinrotor.simulate(duration=1.0)  # load the cached kernel outside the timing
    out = {}
    for duration in (60.0, 400.0):
        for every in (1, 1000):
            med, times, res = _median_time(
                lambda d=duration, e=every: twinrotor.simulate(duration=d, record_every=e),
                repeats)
            out[f"{duration:g}s_every{every}"] = {
                "median_s": med, "times_s": times, "kernel_s": res.wall_time,
                "us_per_step": med / round(duration / 1e-3) * 1e6,
            }
            _log(f"  simulate {duration:g} s, record_every={every}: {med:.3f} s")
    return out


# ---------------------------------------------------------------- (b) baselines
def run_solve_ivp(horizon: float, rtol: float, atol: float):
    from scipy.integrate import solve_ivp

    t_eval = np.linspace(0.0, horizon, round(horizon / 1e-3) + 1)
    sol = solve_ivp(nm.closed_loop_rhs, (0.0, horizon), np.zeros(6), method="RK45",
                    rtol=rtol, atol=atol, t_eval=t_eval)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y[:, -1], sol.nfev


def run_python_control(horizon: float, rtol: float, atol: float):
    import control

    sys_ = control.nlsys(nm.nlsys_updfcn, None, states=6, inputs=0, outputs=6,
                         name="trms_cascade")
    t = np.linspace(0.0, horizon, round(horizon / 1e-3) + 1)
    resp = control.input_output_response(sys_, t, 0.0, np.zeros(6), solve_ivp_method="RK45",
                                         solve_ivp_kwargs={"rtol": rtol, "atol": atol})
    return np.asarray(resp.states)[:, -1]


def bench_baselines(horizon: float, repeats: int, quick: bool) -> dict:
    cfg = SimulationConfig(duration=horizon)
    out: dict = {"horizon_s": horizon}
    # references
    ref_rtol = 1e-10 if quick else 1e-7
    t0 = time.perf_counter()
    _, xs = integrate_continuous(cfg, np.zeros(6), 0.0, horizon, ref_rtol, ref_rtol * 1e-2)
    x_cont = xs[-1]
    out["continuous_reference"] = {
        "solver": "integrate_continuous (DOP853, compiled RHS)", "rtol": ref_rtol,
        "atol": ref_rtol * 1e-2, "wall_s": time.perf_counter() - t0,
        "final_state": x_cont.tolist()}
    wall = out["continuous_reference"]["wall_s"]
    _log(f"  continuous reference (rtol {ref_rtol:g}): {wall:.1f} s")
    x_samp = twinrotor.simulate(cfg.replace(substeps=100), record_every=10**9).final_state
    out["sampled_reference"] = {"solver": "twinrotor, 100 RK4 substeps per 1 ms hold",
                                "final_state": x_samp.tolist()}

    med, times, res = _median_time(lambda: twinrotor.simulate(cfg, record_every=1), repeats)
    tr_err = _angle_error(res.final_state, x_samp)
    out["twinrotor"] = {
        "median_s": med, "times_s": times, "final_state": res.final_state.tolist(),
        "angle_error_integration": tr_err,
        "angle_error_vs_continuous": _angle_error(res.final_state, x_cont)}
    _log(f"  twinrotor {horizon:g} s: {med:.3f} s, integration error {tr_err:.2e} rad, "
         f"vs continuous {out['twinrotor']['angle_error_vs_continuous']:.2e} rad")

    sweep = []
    for rtol in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7) if quick else (1e-3, 1e-4, 1e-5):
        atol = rtol * 1e-3
        t0 = time.perf_counter()
        x, nfev = run_solve_ivp(horizon, rtol, atol)
        wall = time.perf_counter() - t0
        err = _angle_error(x, x_cont)
        sweep.append({"rtol": rtol, "atol": atol, "wall_s": wall, "nfev": nfev,
                      "angle_error": err, "final_state": x.tolist()})
        _log(f"  solve_ivp RK45 rtol {rtol:g}: {wall:.2f} s, {nfev} RHS calls, "
             f"error {err:.2e} rad")
    out["solve_ivp_sweep"] = sweep
    # "about as well": the loosest tolerance within 2x of twinrotor's integration error
    ok = [s for s in sweep if s["angle_error"] <= 2.0 * tr_err]
    chosen = ok[0] if ok else sweep[-1]
    out["matched_rtol"] = chosen["rtol"]
    out["matched_atol"] = chosen["atol"]
    out["matched"] = bool(ok)
    strict = [s for s in sweep if s["angle_error"] <= tr_err]
    if strict and strict[0]["rtol"] != chosen["rtol"]:  # also: strictly at least as accurate
        rt, at = strict[0]["rtol"], strict[0]["atol"]
        med, times, x = _median_time(lambda: run_python_control(horizon, rt, at), 1)
        out["python_control_strict"] = {"median_s": med, "times_s": times, "rtol": rt,
                                        "atol": at, "angle_error": _angle_error(x, x_cont)}
        out["speedup_vs_python_control_strict"] = med / out["twinrotor"]["median_s"]
        _log(f"  python-control (rtol {rt:g}, error <= twinrotor's): {med:.2f} s")

    rtol, atol = chosen["rtol"], chosen["atol"]
    med, times, (x, nfev) = _median_time(lambda: run_solve_ivp(horizon, rtol, atol), repeats)
    out["solve_ivp"] = {"median_s": med, "times_s": times, "nfev": nfev, "rtol": rtol,
                        "atol": atol, "angle_error": _angle_error(x, x_cont)}
    _log(f"  solve_ivp (matched rtol {rtol:g}): {med:.2f} s")
    med, times, x = _median_time(lambda: run_python_control(horizon, rtol, atol),
                                 max(1, repeats // 2))
    out["python_control"] = {"median_s": med, "times_s": times, "rtol": rtol, "atol": atol,
                             "angle_error": _angle_error(x, x_cont),
                             "final_state": np.asarray(x).tolist()}
    _log(f"  python-control (matched rtol {rtol:g}): {med:.2f} s")
    tr = out["twinrotor"]["median_s"]
    out["speedup_vs_solve_ivp"] = out["solve_ivp"]["median_s"] / tr
    out["speedup_vs_python_control"] = out["python_control"]["median_s"] / tr
    return out


# ---------------------------------------------------------------- (c, e) batches
_BATCH_CHILD = r"""
import json, resource, sys, time
import numpy as np
from twinrotor.sampling import sample_parameter_vectors
from twinrotor.simulation.batch import simulate_batch
from twinrotor.simulation.lanes import LANES
n, duration = int(sys.argv[1]), float(sys.argv[2])
lanes = {"auto": None, "lanes": True, "scalar": False}[sys.argv[3] if len(sys.argv) > 3 else "auto"]
# load the cached kernel the measured batch takes: its size picks the SIMD lanes or not,
# and a cold lanes cache would otherwise be compiled inside the timed call
simulate_batch(n_runs=min(n, 2 * LANES), duration=0.01, threads=2, lanes=lanes)
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
params = sample_parameter_vectors(np.random.default_rng(1), n, spread=0.1)
t0, c0 = time.perf_counter(), time.process_time()
res = simulate_batch(params=params, duration=duration, threads=2, lanes=lanes)
wall = time.perf_counter() - t0
cpu = time.process_time() - c0
rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"n": n, "wall_s": wall, "cpu_s": cpu, "kernel_s": res.wall_time,
                  "ok": int(res.ok.sum()),
                  "rss_before_mib": rss0 / 1024, "peak_rss_mib": rss1 / 1024,
                  "record_is_none": res.record is None}))
"""


def _child(code: str, *args: str, env: dict | None = None) -> dict:
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          env=env, check=False)
    if proc.returncode:
        raise RuntimeError(f"child failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_batch(ns: list[int], repeats: int, duration: float = 60.0) -> dict:
    simulate_batch(n_runs=2, duration=0.01, threads=2)  # load the cached parallel kernel
    out = {}
    for n in ns:
        if n >= 1000:
            r = _child(_BATCH_CHILD, str(n), str(duration))  # once, and its peak memory
            med, times = r["wall_s"], [r["wall_s"]]
            out[str(n)] = {"median_s": med, "times_s": times, "runs_per_s": n / med,
                           "peak_rss_mib": r["peak_rss_mib"],
                           "rss_before_batch_mib": r["rss_before_mib"],
                           "record_is_none": r["record_is_none"], "ok": r["ok"]}
        else:
            params = sample_parameter_vectors(np.random.default_rng(1), n, spread=0.1)
            med, times, res = _median_time(
                lambda p=params: simulate_batch(params=p, duration=duration, threads=2),
                repeats if n <= 100 else 1)
            out[str(n)] = {"median_s": med, "times_s": times, "runs_per_s": n / med,
                           "ok": int(res.ok.sum())}
        _log(f"  batch N={n} x {duration:g} s: {out[str(n)]['median_s']:.2f} s, "
             f"{out[str(n)]['runs_per_s']:.1f} runs/s")
    return out


# ---------------------------------------------------------------- (d) compile time
_COMPILE_CHILD = r"""
import json, time
t0 = time.perf_counter()
import twinrotor
from twinrotor.simulation.batch import simulate_batch
t1 = time.perf_counter()
twinrotor.simulate(duration=0.01)
t2 = time.perf_counter()
simulate_batch(n_runs=2, duration=0.01, threads=2)
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "simulate_first_call_s": t2 - t1,
                  "batch_first_call_s": t3 - t2, "total_s": t3 - t0}))
"""


def bench_compile() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": tmp}
        cold = _child(_COMPILE_CHILD, env=env)
        _log(f"  cold: {cold['total_s']:.1f} s")
        warm = _child(_COMPILE_CHILD, env=env)
        _log(f"  warm: {warm['total_s']:.2f} s")
    return {"cold": cold, "warm": warm}


# ---------------------------------------------------------------- (f) CLI
def bench_cli(repeats: int) -> dict:
    exe = [sys.executable, "-m", "twinrotor.cli"] if not _which_twinrotor() else ["twinrotor"]
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats + 1):  # the first run only makes sure the cache is warm
            out = Path(tmp) / f"run{i}"
            t0 = time.perf_counter()
            subprocess.run([*exe, "simulate", "--no-plots", "--duration", "60", "--out",
                            str(out)], check=True, capture_output=True)
            if i:
                times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    _log(f"  twinrotor simulate --no-plots --duration 60: {med:.2f} s")
    return {"command": " ".join([*exe, "simulate", "--no-plots", "--duration", "60",
                                 "--out", "TMP"]), "median_s": med, "times_s": times}


def _which_twinrotor() -> bool:
    from shutil import which

    return which("twinrotor") is not None


# ---------------------------------------------------------------- profile
def bench_pieces(n: int = 2_000_000) -> dict:
    """ns per call of the kernels one closed-loop step is made of (compiled loops)."""
    from numba import njit

    from twinrotor.control.dispatch import controller_step
    from twinrotor.model.plant import plant_rhs, rk4_step
    from twinrotor.references import reference_kernel

    @njit
    def loop_rhs(x, p, n):
        out = np.empty(6)
        acc = 0.0
        for i in range(n):
            x[0] = 0.3 + 1e-9 * i
            plant_rhs(x, 1.0, 0.5, p, 0.0, 0.0, out)
            acc += out[2]
        return acc

    @njit
    def loop_rk4(x, p, n):
        work = np.empty((5, 6))
        for _ in range(n):
            rk4_step(x, 1.0, 0.5, p, 0.0, 0.0, 1e-6, work)
        return x[0]

    @njit
    def loop_ctrl(x, ref, g, p, n):
        cstate = np.zeros(8)
        diag = np.empty(4)
        acc = 0.0
        for i in range(n):
            x[0] = 0.3 + 1e-9 * i
            u_m, u_t, _ = controller_step(0, 0.0, x, ref, g, p, cstate, 1e-3, diag)
            acc += u_m + u_t
        return acc

    @njit
    def loop_ref(v, n):
        out = np.empty(6)
        acc = 0.0
        for i in range(n):
            reference_kernel(0, i * 1e-3, v, out)
            acc += out[0]
        return acc

    cfg = SimulationConfig()
    p = cfg.params.to_vector()
    x = np.array([0.3, 0.2, 0.1, -0.1, 200.0, 100.0])
    ref = cfg.reference.evaluate(10.0)
    g = cfg.controller.gains_vector()
    v = cfg.reference.to_vector()
    calls = {
        "plant_rhs": lambda m: loop_rhs(x.copy(), p, m),
        "rk4_step": lambda m: loop_rk4(x.copy(), p, m),
        "controller_step": lambda m: loop_ctrl(x.copy(), ref, g, p, m),
        "reference_kernel": lambda m: loop_ref(v, m),
    }
    out = {}
    for name, fn in calls.items():
        fn(10)  # compile
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            fn(n)
            times.append((time.perf_counter() - t0) / n * 1e9)
        out[name] = statistics.median(times)
        _log(f"  {name}: {out[name]:.0f} ns/call")
    return out


# ---------------------------------------------------------------- report
def _goals(r: dict) -> dict:
    single = r["single"]["400s_every1"]["median_s"]
    b = r["batch"].get("1000")
    res = {
        "single_400s_s": {"value": single, "goal": GOALS["single_400s_s"],
                          "met": single <= GOALS["single_400s_s"]},
        "speedup_vs_python_control": {
            "value": r["baselines"]["speedup_vs_python_control"],
            "goal": GOALS["speedup_vs_python_control"],
            "met": r["baselines"]["speedup_vs_python_control"]
            >= GOALS["speedup_vs_python_control"]},
        "cli_60s_s": {"value": r["cli"]["median_s"], "goal": GOALS["cli_60s_s"],
                      "met": r["cli"]["median_s"] <= GOALS["cli_60s_s"]},
    }
    if b is not None:
        res["batch_1000x60s_s"] = {"value": b["median_s"], "goal": GOALS["batch_1000x60s_s"],
                                   "met": b["median_s"] <= GOALS["batch_1000x60s_s"]}
        res["batch_1000_peak_rss_mib"] = {
            "value": b["peak_rss_mib"], "goal": GOALS["batch_1000_peak_rss_mib"],
            "met": b["peak_rss_mib"] < GOALS["batch_1000_peak_rss_mib"]}
    return res


def print_table(r: dict) -> None:
    s, b, bl = r["single"], r["batch"], r["baselines"]
    h = bl["horizon_s"]
    rows = [("what", "median", "note")]
    for key, label in (("60s_every1", "simulate 60 s, record every step"),
                       ("60s_every1000", "simulate 60 s, record_every=1000"),
                       ("400s_every1", "simulate 400 s, record every step"),
                       ("400s_every1000", "simulate 400 s, record_every=1000")):
        rows.append((label, f"{s[key]['median_s']:.3f} s",
                     f"{s[key]['us_per_step']:.2f} us/step"))
    rows.append((f"twinrotor {h:g} s (accuracy run)", f"{bl['twinrotor']['median_s']:.3f} s",
                 f"integration err {bl['twinrotor']['angle_error_integration']:.1e} rad; "
                 f"vs continuous {bl['twinrotor']['angle_error_vs_continuous']:.1e} rad"))
    rows.append((f"solve_ivp RK45, Python RHS, {h:g} s", f"{bl['solve_ivp']['median_s']:.2f} s",
                 f"rtol {bl['solve_ivp']['rtol']:g}, err {bl['solve_ivp']['angle_error']:.1e} "
                 f"rad, {bl['speedup_vs_solve_ivp']:.0f}x"))
    rows.append((f"python-control nlsys, {h:g} s", f"{bl['python_control']['median_s']:.2f} s",
                 f"rtol {bl['python_control']['rtol']:g}, err "
                 f"{bl['python_control']['angle_error']:.1e} rad, "
                 f"{bl['speedup_vs_python_control']:.0f}x"))
    if "python_control_strict" in bl:
        pcs = bl["python_control_strict"]
        rows.append((f"python-control nlsys, {h:g} s", f"{pcs['median_s']:.2f} s",
                     f"rtol {pcs['rtol']:g}, err {pcs['angle_error']:.1e} rad, "
                     f"{bl['speedup_vs_python_control_strict']:.0f}x"))
    for n, v in b.items():
        note = f"{v['runs_per_s']:.1f} runs/s"
        if "peak_rss_mib" in v:
            note += f", peak RSS {v['peak_rss_mib']:.0f} MiB"
        rows.append((f"batch N={n} x 60 s, 2 threads", f"{v['median_s']:.2f} s", note))
    c = r["compile"]
    rows.append(("JIT compile, cold (fresh cache)", f"{c['cold']['total_s']:.1f} s",
                 f"import {c['cold']['import_s']:.1f} s + first simulate "
                 f"{c['cold']['simulate_first_call_s']:.1f} s + first batch "
                 f"{c['cold']['batch_first_call_s']:.1f} s"))
    rows.append(("JIT, warm cache (new process)", f"{c['warm']['total_s']:.2f} s",
                 f"import {c['warm']['import_s']:.2f} s + simulate "
                 f"{c['warm']['simulate_first_call_s']:.2f} s + batch "
                 f"{c['warm']['batch_first_call_s']:.2f} s"))
    rows.append(("CLI simulate --no-plots --duration 60", f"{r['cli']['median_s']:.2f} s",
                 "fresh process, cache warm"))
    w = [max(len(row[i]) for row in rows) for i in range(3)]
    for i, row in enumerate(rows):
        print(f"| {row[0]:<{w[0]}} | {row[1]:>{w[1]}} | {row[2]:<{w[2]}} |")
        if i == 0:
            print(f"|{'-' * (w[0] + 2)}|{'-' * (w[1] + 2)}|{'-' * (w[2] + 2)}|")
    print("\ngoals:")
    for name, g in r["goals"].items():
        print(f"  {name}: {g['value']:.3g} (goal {g['goal']:g}) {'met' if g['met'] else 'MISSED'}")
    if "pieces_ns" in r:
        print("kernel pieces (ns/call):",
              ", ".join(f"{k} {v:.0f}" for k, v in r["pieces_ns"].items()))


# ---------------------------------------------------------------- speed goals
# scalar_loop_vs_c_reference_400s: simulate() / closed_loop.c, 400 s paper run, record of
# every sample, best of ``repeats`` each, alternated in one run (bench_c_reference.compare);
# wall time, and the threads' own CPU time (which other processes disturb far less);
# _every1000: the same with a record row every 1000th sample (mostly the loop itself)
SPEED_GOALS = {"scalar_loop_vs_c_reference_400s": 1.2,
               "scalar_loop_vs_c_reference_400s_cpu": 1.2,
               "scalar_loop_vs_c_reference_400s_every1000": 1.2, "batch_1000x60s_s": 6.0,
               "vector_env_256_steps_per_s": 400e3, "cold_cli_simulate_s": 5.0,
               "identify_four_logs_s": 10.0, "robust_study_1000_s": 300.0}
ROBUST_STUDY = Path(__file__).resolve().parents[1] / "configs" / "montecarlo-cascade-robust.toml"


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def bench_cold_cli(rounds: int = 3) -> dict:
    """The first ``twinrotor simulate`` (400 s, figures included) with an empty numba
    cache, and a second one with that cache: median of ``rounds`` (bench_cold_start)."""
    import bench_cold_start

    return bench_cold_start.cold_start(rounds, plots=True)


_IDENTIFY_CHILD = r"""
import json, sys, tempfile, time
from pathlib import Path
sys.path.insert(0, sys.argv[1])
import numpy as np
import twinrotor as tr
from test_identify import FOUR, record, synthetic_rig
rig, _ = synthetic_rig(1001)
with tempfile.TemporaryDirectory() as tmp:
    logs = [record(name, rig, Path(tmp), 1001) for name in FOUR]
    tr.identify(logs)  # compiles or loads the kernels
    walls, stages = [], []
    for _ in range(int(sys.argv[2])):
        start = time.perf_counter()
        result = tr.identify(logs)
        walls.append(time.perf_counter() - start)
        stages.append({s.experiment: s.wall for s in result.stages})
print(json.dumps({"wall_s_median": float(np.median(walls)), "walls_s": walls,
                  "stage_s": stages[int(np.argsort(walls)[len(walls) // 2])]}))
"""


def bench_identify(repeats: int = 3) -> dict:
    """``twinrotor.identify`` from the four standard logs (rotors, pitch-swing,
    pitch-thrust, yaw: 60-90 s each, a synthetic rig of ±20 % lumps, 4096-count encoders,
    tacho noise, as bench_identify.py), warm kernels, median of ``repeats``, in a child."""
    tests = str(Path(__file__).resolve().parents[1] / "tests")
    return _child(_IDENTIFY_CHILD, tests, str(repeats))


def bench_robust_study() -> dict:
    """cascade-robust's ±10 % study (1000 plants, predictive stage on) through the command
    line, in a child process: its own wall time (summary.json) and share in band."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "study"
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "twinrotor.cli", "montecarlo", "--config",
                        str(ROBUST_STUDY), "--out", str(out), "--no-plots", "--no-progress"],
                       check=True, capture_output=True)
        elapsed = time.perf_counter() - start
        summary = json.loads((out / "summary.json").read_text())
    return {"wall_s": summary["wall_time_s"], "process_s": elapsed,
            "fraction_in_band": summary["fraction_in_band"]}


def run_goals(repeats: int, study: bool = True) -> dict:
    """The speed goals table (docs/performance.md) in one run: C ratio, batch, env, cold
    start and (``study``) cascade-robust's ±10 % study."""
    import bench_c_reference as cref
    import bench_gym

    r: dict = {"command": "python benchmarks/bench_speed.py --goals",
               "date": time.strftime("%Y-%m-%d %H:%M:%S"), "uptime_before": _uptime(),
               "repeats": repeats}
    _log(f"load: {r['uptime_before']}")
    r["c_reference"] = cref.compare(400.0, repeats, record_every=1)
    _log("  " + cref.describe(r["c_reference"]))
    r["c_reference_every1000"] = cref.compare(400.0, repeats, record_every=1000)
    _log("  " + cref.describe(r["c_reference_every1000"]))
    c60 = cref.compare(60.0, repeats, record_every=1000)
    r["c_reference_60s"] = c60
    b = _child(_BATCH_CHILD, "1000", "60")  # the default: SIMD lanes (simulation.lanes)
    scalar = _child(_BATCH_CHILD, "1000", "60", "scalar")  # one run after the other
    b["c_scalar_2_cores_estimate_s"] = 1000 * c60["c_best_s"] / 2
    b["c_scalar_cpu_s_estimate"] = 1000 * min(c60["c_cpu_times_s"])
    b["scalar_loop"] = scalar
    r["batch_1000"] = b
    _log(f"  batch 1000 x 60 s, metrics only, 2 threads: {b['wall_s']:.2f} s, CPU "
         f"{b['cpu_s']:.1f} s of both threads (C scalar on 2 cores, from the best 60 s C run: "
         f"{b['c_scalar_2_cores_estimate_s']:.2f} s wall, {b['c_scalar_cpu_s_estimate']:.1f} s "
         f"CPU; twinrotor's scalar loop {scalar['wall_s']:.2f} s wall, {scalar['cpu_s']:.1f} s "
         f"CPU: lanes {scalar['cpu_s'] / b['cpu_s']:.2f}x less CPU)")
    steps = 200
    rate = bench_gym.bench_vector(256, steps, repeats, parallel=True)
    r["vector_env_256"] = {"env_steps_per_s": rate, "steps": steps, "parallel": True}
    _log(f"  vector env N=256, prange: {rate / 1e3:.0f} k env steps/s")
    import bench_cold_start

    r["cold_cli"] = bench_cold_cli()
    _log("  first twinrotor simulate (400 s, figures), empty cache: "
         + bench_cold_start.describe(r["cold_cli"]))
    r["identify"] = bench_identify()
    _log(f"  identify, four standard logs: {r['identify']['wall_s_median']:.1f} s median of "
         f"{len(r['identify']['walls_s'])} (stages: " + ", ".join(
             f"{k} {v:.1f} s" for k, v in r["identify"]["stage_s"].items()) + ")")
    values = {"scalar_loop_vs_c_reference_400s": r["c_reference"]["ratio_best"],
              "scalar_loop_vs_c_reference_400s_cpu": r["c_reference"]["ratio_cpu_best"],
              "scalar_loop_vs_c_reference_400s_every1000":
                  r["c_reference_every1000"]["ratio_best"],
              "batch_1000x60s_s": b["wall_s"],
              "vector_env_256_steps_per_s": rate,
              "cold_cli_simulate_s": r["cold_cli"]["cold_wall_s_median"],
              "identify_four_logs_s": r["identify"]["wall_s_median"]}
    if study:
        r["robust_study"] = bench_robust_study()
        _log(f"  cascade-robust's ±10 % study, 1000 plants: {r['robust_study']['wall_s']:.0f} s,"
             f" {100 * r['robust_study']['fraction_in_band']:.1f} % in band")
        values["robust_study_1000_s"] = r["robust_study"]["wall_s"]
    r["goals"] = {
        k: {"value": v, "goal": SPEED_GOALS[k],
            "met": v >= SPEED_GOALS[k] if k.startswith("vector") else v <= SPEED_GOALS[k]}
        for k, v in values.items()}
    r["uptime_after"] = _uptime()
    _log(f"load: {r['uptime_after']}")
    _log(f"  (CPU time, less disturbed by a loaded machine: ratio to C "
         f"{r['c_reference']['ratio_cpu_best']:.2f}x; batch {b['cpu_s']:.1f} s of CPU, "
         f"{b['cpu_s'] / b['c_scalar_cpu_s_estimate']:.2f}x the C scalar loop's; cold start "
         f"{r['cold_cli']['cold_cpu_s_median']:.1f} s of CPU)")
    for k, g in r["goals"].items():
        _log(f"  {k}: {g['value']:.3g} (goal {g['goal']:g}; value/goal "
             f"{g['value'] / g['goal']:.2f}) {'met' if g['met'] else 'MISSED'}")
    return r


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="20 s accuracy horizon, 3 repeats, no N=1000 batch")
    ap.add_argument("--goals", action="store_true",
                    help="only the speed goals table (C ratio, batch, vector env, "
                    "cold start); with --out, also as JSON")
    ap.add_argument("--repeats", type=int, default=None, help="repeats (default 7, quick 3)")
    ap.add_argument("--no-study", action="store_true",
                    help="--goals without cascade-robust's ±10 %% study (2 of its 4 min)")
    ap.add_argument("--out", type=Path, default=None,
                    help="also write the raw figures to this JSON file (default: print only)")
    args = ap.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 7)
    if args.goals:
        r = run_goals(args.repeats or 5, study=not args.no_study)
        if args.out is not None:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(r, indent=2) + "\n")
            print(f"wrote {args.out}")
        return 0
    out_path = args.out
    import control
    import numba
    import scipy

    r: dict = {
        "command": "python benchmarks/bench_speed.py" + (" --quick" if args.quick else ""),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpu_count": os.cpu_count(), "numba_threads": numba.get_num_threads(),
                    "numba": numba.__version__, "numpy": np.__version__,
                    "scipy": scipy.__version__, "control": control.__version__,
                    "twinrotor": twinrotor.__version__},
        "loadavg_before": os.getloadavg(),
        "repeats": repeats,
    }
    t_start = time.perf_counter()
    _log("(b) NumPy baseline vs twinrotor.dynamics")
    r["numpy_model_max_rel_diff"] = check_numpy_model()
    _log(f"  max relative difference {r['numpy_model_max_rel_diff']:.1e}")
    _log("(a) single runs")
    r["single"] = bench_single(repeats)
    _log("(b) baselines at matched accuracy")
    r["baselines"] = bench_baselines(20.0 if args.quick else 60.0, repeats, args.quick)
    _log("(c, e) batches")
    r["batch"] = bench_batch([1, 100] if args.quick else [1, 100, 1000], repeats)
    _log("(d) compile")
    r["compile"] = bench_compile()
    _log("(f) CLI")
    r["cli"] = bench_cli(1 if args.quick else 3)
    _log("profile: kernel pieces")
    r["pieces_ns"] = bench_pieces(500_000 if args.quick else 2_000_000)
    per_step = r["single"]["400s_every1000"]["us_per_step"] * 1e3
    r["profile"] = {
        "measured_ns_per_step_400s": per_step,
        "sum_of_pieces_ns": r["pieces_ns"]["rk4_step"] + r["pieces_ns"]["controller_step"]
        + r["pieces_ns"]["reference_kernel"],
        "self_peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    r["goals"] = _goals(r)
    r["loadavg_after"] = os.getloadavg()
    r["bench_wall_s"] = time.perf_counter() - t_start
    if out_path is not None:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(json.dumps(r, indent=2) + "\n")
    print()
    print_table(r)
    print(f"\nload average before {r['loadavg_before']}, after {r['loadavg_after']}"
          + (f"; wrote {out_path}" if out_path is not None else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
