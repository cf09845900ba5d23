"""Real time against the twin: the paper scenario on measured signals only.

For each rate: writes a config (paper reference, 4096-count encoders, tacho noise
0.5 rad/s, ``[estimator]``, dt = 1/rate, RK4 substeps of at most 1 ms), starts
``twinrotor twin`` (real time, loopback) and ``twinrotor run`` for DURATION s, then prints
the tracking errors after 10 s (the twin's true state against the reference), the same
config simulated with exact rates and with the estimator, and the runner's timing report
(overruns, p99 jitter, bridged periods, packets) and the twin's (periods at 0 V from its
watchdog, worst lateness). ``--load N`` runs N CPU-bound processes beside them (the
machine under ordinary load). Figures, not assertions: timing is this machine's.

    python benchmarks/bench_realtime.py                       # 100 Hz, 60 s, kalman
    python benchmarks/bench_realtime.py --rates 100 500 --load 1   # one core kept busy
    python benchmarks/bench_realtime.py --rt-priority 50   # SCHED_FIFO (privileged)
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

import twinrotor as tr

RES = 2 * math.pi / 4096


def config_text(rate: float, estimator: str, duration: float) -> str:
    dt = 1.0 / rate
    return f"""
[simulation]
duration = {duration!r}
dt = {dt!r}
substeps = {max(1, round(dt / 1e-3))}
[sensors]
resolution_psi = {RES!r}
resolution_phi = {RES!r}
noise_omega = 0.5
[estimator]
kind = "{estimator}"
"""


def rms_after(t, err, t0=10.0):
    m = t >= t0
    return float(np.sqrt(np.mean(err[m] ** 2)))


def max_after(t, err, t0=10.0):
    return float(np.max(np.abs(err[t >= t0])))


def cpu_hogs(n: int) -> list[subprocess.Popen]:
    """``n`` processes that keep a core busy each (killed by the caller)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def bench(rate: float, estimator: str, duration: float, folder: Path,
          priority: list[str]) -> dict:
    cfg_path = folder / f"rt-{rate:g}.toml"
    cfg_path.write_text(config_text(rate, estimator, duration))
    record = folder / f"twin-{rate:g}.csv"
    out = folder / f"run-{rate:g}"
    cli = [sys.executable, "-m", "twinrotor.cli"]
    twin = subprocess.Popen([*cli, "twin", "--port", "0", "--config", str(cfg_path),
                             "--record", str(record), *priority], stdout=subprocess.PIPE, text=True)
    line = twin.stdout.readline()
    url = "udp://127.0.0.1:" + line.split("udp://127.0.0.1:")[1].split()[0]
    done = subprocess.run([*cli, "run", "--rig", url, "--config", str(cfg_path),
                           "--duration", str(duration), "--out", str(out), *priority],
                          capture_output=True, text=True, timeout=duration + 300)
    twin.send_signal(signal.SIGTERM)
    twin_summary = json.loads(twin.communicate(timeout=60)[0].strip().splitlines()[-1])
    timing = json.loads((out / "timing.json").read_text())
    rows = np.genfromtxt(record, delimiter=",", names=True)
    rows = rows[rows["t"] < duration]  # the twin goes on at 0 V once the run has ended
    twin_summary["watchdog_periods_in_run"] = int(rows["watchdog"].sum())
    twin_summary["late_periods_in_run"] = int(np.sum(rows["late"] > 1.0 / rate))
    ref = tr.PaperReference().evaluate(rows["t"])
    real = {"psi": rms_after(rows["t"], rows["psi"] - ref[:, 0]),
            "phi": rms_after(rows["t"], rows["phi"] - ref[:, 1])}
    worst = {"psi": max_after(rows["t"], rows["psi"] - ref[:, 0]),
             "phi": max_after(rows["t"], rows["phi"] - ref[:, 1])}
    base = tr.config.load_config(cfg_path)
    sims = {}
    for kind in ("exact", estimator):
        cfg = tr.config.from_dict({**base.to_dict(), "estimator": {"kind": kind}})
        r = tr.simulate(cfg)
        sims[kind] = {a: r.metrics[f"e_{a}_rms_settled"] for a in ("psi", "phi")}
    return {"rate_hz": rate, "estimator": estimator, "duration_s": duration,
            "run_rc": done.returncode, "run_stderr": done.stderr.strip()[-300:],
            "rms_after_10s_real_time": real, "max_after_10s_real_time": worst,
            "rms_after_10s_simulated": sims,
            "timing": timing, "twin": twin_summary}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[100.0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--estimator", default="kalman", choices=("derivative", "kalman"))
    parser.add_argument("--json", type=Path, help="also write the results here")
    parser.add_argument("--rt-priority", type=int, help="SCHED_FIFO priority of both")
    parser.add_argument("--load", type=int, default=0,
                        help="CPU-bound processes running beside (default 0)")
    args = parser.parse_args()
    results = []
    hogs = cpu_hogs(args.load)
    try:
        _bench_all(args, results)
    finally:
        for hog in hogs:
            hog.kill()
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


def _bench_all(args, results) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for rate in args.rates:
            priority = [] if args.rt_priority is None else ["--rt-priority",
                                                            str(args.rt_priority)]
            r = bench(rate, args.estimator, args.duration, Path(tmp), priority)
            results.append(r)
            t, sim = r["timing"], r["rms_after_10s_simulated"]
            w = r["twin"]
            print(f"{rate:6g} Hz {args.estimator}, load {args.load}: run rc {r['run_rc']} "
                  f"({t['reason']}), {t['periods']} periods, overruns {t['overruns']} "
                  f"({100 * t['overrun_fraction']:.2f} %, longest {t['max_consecutive_overruns']}),"
                  f" jitter p50/p99/max {1e3 * t['jitter_p50_s']:.3f}/"
                  f"{1e3 * t['jitter_p99_s']:.3f}/{1e3 * t['jitter_max_s']:.3f} ms, "
                  f"bridged {t['bridged_periods']} (longest gap "
                  f"{1e3 * t['longest_gap_s']:.0f} ms), lost {t['measurements_lost']}, "
                  f"packets {t['packets']}; twin during the run: {w['watchdog_periods_in_run']} "
                  f"periods at 0 V (watchdog), {w['late_periods_in_run']} more than a period "
                  f"late, worst {1e3 * w['max_late_s']:.1f} ms")
            for axis in ("psi", "phi"):
                real = r["rms_after_10s_real_time"][axis]
                print(f"    max |e_{axis}| after 10 s: real time "
                      f"{r['max_after_10s_real_time'][axis]:.3e} rad")
                print(f"    RMS e_{axis} after 10 s: real time {real:.3e}"
                      f"  simulated {args.estimator} {sim[args.estimator][axis]:.3e}"
                      f"  simulated exact rates {sim['exact'][axis]:.3e} rad")
            if r["run_rc"]:
                print("    run:", r["run_stderr"])


if __name__ == "__main__":
    main()
