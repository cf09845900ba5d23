"""cascade-robust with its predictive stage, in real time against the twin.

A plant of the ±10 % study (``configs/montecarlo-cascade-robust.toml``, seed 0) on which the
supervisor hands over to the receding horizon (run 439 by default), the study's
cascade-robust with ``plan_latency`` set, 4096-count encoders, Kalman rates, at ``--rate``
Hz: once in real time (``twinrotor twin`` and ``twinrotor run`` as separate processes on
loopback, with ``--load`` CPU-bound processes beside them) and once in lock-step (the
same config, which equals its simulation). Prints the runner's timing (overruns, jitter,
bridged periods), the plans computed beside the loop (count, time, late ones) and the
settled errors of the twin's true state in both modes, and their ratio.

    python benchmarks/bench_realtime_predictive.py --rate 500 --load 1 --latency 0.045
    python benchmarks/bench_realtime_predictive.py --rate 500 --load 1 --horizon 0
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import tomli_w

import twinrotor as tr
from twinrotor.montecarlo.engine import draw
from twinrotor.montecarlo.settings import load_study, resolve_settings
from twinrotor.parameters import Parameters

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_realtime import cpu_hogs

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "configs" / "montecarlo-cascade-robust.toml"
CLI = [sys.executable, "-m", "twinrotor.cli"]
RES = 2 * math.pi / 4096


def plant_config(run: int, rate: float, duration: float, latency: float,
                 horizon: float | None = None) -> dict:
    """The study's run ``run`` as a single config: its plant, start and controller."""
    cfg, raw = load_study(STUDY)
    settings = resolve_settings(raw, runs=max(1000, run + 1))
    draws = draw(cfg, settings)
    out = cfg.to_dict()
    out.pop("montecarlo", None)
    dt = 1.0 / rate
    out["simulation"] = {**out.get("simulation", {}), "duration": duration, "dt": dt,
                         "substeps": max(1, round(dt / 1e-3))}
    out["model"] = {"parameters": Parameters.from_vector(draws.params[run]).to_dict()}
    out["initial"] = dict(zip(("psi", "phi", "dpsi", "dphi", "omega_m", "omega_t"),
                              map(float, draws.initial_states[run]), strict=True))
    out["sensors"] = {"resolution_psi": RES, "resolution_phi": RES}
    out["estimator"] = {"kind": "kalman"}
    out["controller"].setdefault("predictive", {})["plan_latency"] = latency
    if horizon is not None:
        out["controller"]["predictive"]["horizon"] = horizon
    return out


def settled(record: Path, duration: float, after: float) -> dict:
    rows = np.genfromtxt(record, delimiter=",", names=True)
    rows = rows[rows["t"] < duration]
    ref = tr.PaperReference().evaluate(rows["t"])
    late = rows["t"] >= after
    return {a: float(np.max(np.abs(rows[a][late] - ref[late, i])))
            for i, a in enumerate(("psi", "phi"))}


def play(cfg_path: Path, folder: Path, name: str, lockstep: bool, duration: float,
         after: float) -> dict:
    record, out = folder / f"twin-{name}.csv", folder / f"run-{name}"
    mode = ["--lockstep"] if lockstep else []
    twin = subprocess.Popen([*CLI, "twin", "--port", "0", "--config", str(cfg_path),
                             "--record", str(record), *mode], stdout=subprocess.PIPE, text=True)
    line = twin.stdout.readline()
    url = "udp://127.0.0.1:" + line.split("udp://127.0.0.1:")[1].split()[0]
    done = subprocess.run([*CLI, "run", "--rig", url, "--config", str(cfg_path),
                           "--duration", str(duration), "--out", str(out), *mode],
                          capture_output=True, text=True, timeout=duration + 600)
    twin.send_signal(signal.SIGTERM)
    twin.communicate(timeout=60)
    timing = json.loads((out / "timing.json").read_text())
    return {"rc": done.returncode, "stderr": done.stderr.strip()[-300:], "timing": timing,
            "settled": settled(record, duration, after)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=int, default=439, help="the study's run (plant)")
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--after", type=float, default=20.0)
    ap.add_argument("--latency", type=float, default=0.04, help="plan_latency, s")
    ap.add_argument("--load", type=int, default=1)
    ap.add_argument("--horizon", type=float, default=None,
                    help="the stage's horizon, s (default the study's 3 s; 0: the law alone, "
                    "for the overruns the machine causes without planning)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        cfg_path = Path(tmp) / "plant.toml"
        cfg_path.write_bytes(tomli_w.dumps(
            plant_config(args.run, args.rate, args.duration, args.latency,
                         args.horizon)).encode())
        results["lock-step"] = play(cfg_path, Path(tmp), "lockstep", True, args.duration,
                                    args.after)
        hogs = cpu_hogs(args.load)
        try:
            results["real time"] = play(cfg_path, Path(tmp), "rt", False, args.duration,
                                        args.after)
        finally:
            for hog in hogs:
                hog.kill()
    print(f"run {args.run} of the study, {args.rate:g} Hz, plan_latency {args.latency:g} s, "
          f"load {args.load}, max |e| after {args.after:g} s (twin's true state):")
    for mode, r in results.items():
        t, e = r["timing"], r["settled"]
        line = f"  {mode:9s} rc {r['rc']} ({t['reason']}): psi {e['psi']:.3e}, phi {e['phi']:.3e}"
        if t.get("mode") == "real-time":
            line += (f"; overruns {t['overruns']} ({100 * t['overrun_fraction']:.2f} %), jitter "
                     f"p99 {1e3 * t['jitter_p99_s']:.2f} ms, bridged {t['bridged_periods']}")
        if "predictive" in t:
            pr = t["predictive"]
            line += (f"; plans {pr['plans']} beside the loop, p50 {1e3 * pr['plan_time_p50_s']:.1f}"
                     f" ms, max {1e3 * pr['plan_time_max_s']:.1f} ms, late {pr['plans_late']}")
        print(line)
        if r["rc"]:
            print("   ", r["stderr"])
    a, b = results["real time"]["settled"], results["lock-step"]["settled"]
    print("  real time / lock-step: " + ", ".join(f"{k} {a[k] / b[k]:.2f}" for k in a))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
