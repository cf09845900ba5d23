"""The documented rig workflow (docs/on-your-rig.md) against a TRMS twinrotor did not write.

The rig is ``tests/foreign_rigs.py``: the Feedback 33-220 manual's model (first-order
rotor lags through static curves, a*w^2 + b*w thrust, a polynomial cable, the manual's
lead-lag cross reaction, centrifugal and gyroscopic pitch torques), served over UDP in
lock-step with 4096-count encoders and 1 rad/s tacho noise. Everything twinrotor does here
goes through its command line, as a rig user would:

1. ``twinrotor experiment NAME --hang PSI --out exp/NAME`` for the six experiments, PSI
   where this beam hangs;
2. the server started with the experiment's pin (``[model] lock``), start (``[initial]``)
   and period (``[simulation] dt``); ``twinrotor run --experiment exp/NAME --config
   rig.toml --rig udp://127.0.0.1:PORT --lockstep --out logs/NAME``;
3. ``twinrotor identify --data logs/*/trajectory.csv --out id --structure`` (exit code,
   per-stage verdicts and VAF); when it is not good, once more with ``--accept-poor-fit``
   so that a controller model exists;
4. the paper's scenario (30 s, 1 kHz, Kalman rates) with ``cascade``, ``cascade-robust``
   (with its predictive stage, and without it), ``configs/cascade-robust-rig.toml`` (the
   page's config for a rig) and ``lqr`` on the identified model (``--config CONTROLLER.toml --config
   id/identified.toml --config rig.toml --config kalman.toml``), first simulated, then run
   in lock-step against the server with both axes free; the errors after 10 s and 20 s
   from the server's true state.

    PYTHONPATH=src python benchmarks/foreign_rig.py [--variant NAME] [--work DIR]
        [--skip-closed-loop] [--no-structure] [--terms all] [--reuse-logs] [--reuse-id]
        [--fallback-error RAD ...] [--layer TOML ...]

Prints one table and writes ``benchmarks/results/foreign_rig_<variant>.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SERVER = ROOT / "tests" / "foreign_rigs.py"
sys.path.insert(0, str(SERVER.parent))
from foreign_rigs import VARIANTS  # noqa: E402
from twinrotor.parameters import STRUCTURAL_TERMS  # noqa: E402

EXPERIMENTS = ("rotors", "pitch-swing", "pitch-thrust", "yaw", "yaw-free", "coupled")
RIG_TABLE = """
[rig]
encoder_counts_psi = 4096
encoder_counts_phi = 4096
tacho_scale = 1.0
"""
KALMAN = '[estimator]\nkind = "kalman"\n'
NO_PLAN = "[controller.predictive]\nhorizon = 0.0\n"
# each controller's files before identified.toml, rig.toml and kalman.toml (the commands
# of docs/on-your-rig.md, step 6)
CONTROLLERS = {
    "cascade": (),
    "cascade-robust": (ROOT / "configs" / "cascade-robust.toml",),
    # as docs/on-your-rig.md builds it for a real-time rig: the predictive stage off
    "cascade-robust-no-plan": (ROOT / "configs" / "cascade-robust.toml", "no-plan.toml"),
    # the page's config for a rig: a yaw torque observer that tracks ramps, no predictive stage
    "cascade-robust-rig": (ROOT / "configs" / "cascade-robust-rig.toml",),
    "lqr": (ROOT / "configs" / "lqr.toml",),
}


def sh(args, *, timeout: float, cwd: Path) -> tuple[int, str, str, float]:
    """``python -m twinrotor ARGS`` with a time bound: (exit code, stdout, stderr, s)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    t0 = time.monotonic()
    try:
        r = subprocess.run([sys.executable, "-m", "twinrotor", *args], cwd=cwd, env=env,
                           capture_output=True, text=True, timeout=timeout,
                           stdin=subprocess.DEVNULL)
        return r.returncode, r.stdout, r.stderr, time.monotonic() - t0
    except subprocess.TimeoutExpired as e:
        return -9, str(e.stdout or ""), f"timed out after {timeout} s", time.monotonic() - t0


class Server:
    """The foreign rig's server as a subprocess, bounded by periods and wall time."""

    def __init__(self, *, variant: str, lock: str, psi0: float, phi0: float, dt: float,
                 periods: int, seed: int, record: Path, max_seconds: float) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(SERVER), "--variant", variant, "--lock", lock,
             "--psi0", repr(psi0), "--phi0", repr(phi0), "--dt", repr(dt),
             "--seed", str(seed), "--max-periods", str(periods),
             "--max-seconds", repr(max_seconds), "--record", str(record)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("foreign rig did not start: " + self.proc.stderr.read())
        self.port = json.loads(line)["port"]

    def close(self, timeout: float = 30.0) -> dict:
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        lines = [x for x in out.splitlines() if x.strip()]
        return json.loads(lines[-1]) if lines else {}


def record_experiments(work: Path, variant: str, hang: float) -> list[dict]:
    rows = []
    for name in EXPERIMENTS:
        exp, log = work / "exp" / name, work / "logs" / name
        code, out, err, _ = sh(["experiment", name, "--hang", repr(hang), "--out", str(exp),
                                "--overwrite"], timeout=120, cwd=work)
        if code != 0:
            rows.append({"experiment": name, "step": "experiment", "code": code,
                         "message": err.strip()[-400:]})
            continue
        cfg = tomllib.loads((exp / "run.toml").read_text())
        dt = cfg["simulation"]["dt"]
        dur = cfg["simulation"]["duration"]
        init = cfg.get("initial", {})
        periods = round(dur / dt) + 10
        server = Server(variant=variant, lock=cfg["model"].get("lock", "none"),
                        psi0=init.get("psi", 0.0), phi0=init.get("phi", 0.0), dt=dt,
                        periods=periods, seed=1, record=work / f"true-{name}.npz",
                        max_seconds=dur * 20 + 120)
        code, out, err, secs = sh(["run", "--experiment", str(exp), "--config", "rig.toml",
                                   "--rig", f"udp://127.0.0.1:{server.port}", "--lockstep",
                                   "--out", str(log), "--overwrite"],
                                  timeout=dur * 20 + 120, cwd=work)
        summary = server.close()
        last = [x for x in (out + err).splitlines() if x.strip()]
        rows.append({"experiment": name, "step": "run", "code": code,
                     "seconds": round(secs, 1), "server": summary,
                     "message": "\n".join(last[-4:])})
        print(f"  {name}: run exit {code} in {secs:.0f} s; server {summary.get('periods')} "
              f"periods", flush=True)
        if code != 0:
            print("    " + "\n    ".join(last[-6:]), flush=True)
    return rows


VERDICT = re.compile(r"stage '([^']+)' (good|poor|failed)")


def parse_verdicts(folder: Path) -> list[dict]:
    path = folder / "verdicts.csv"
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def identify(work: Path, *, accept: bool, out: str, structure: bool = True,
             terms: str | None = None) -> dict:
    logs = sorted(str(p) for p in (work / "logs").glob("*/trajectory.csv")
                  if not p.parent.name.startswith("law"))
    args = ["identify", "--data", *logs, "--out", str(work / out), "--no-plots",
            "--overwrite", *(["--structure"] if structure else []),
            *(["--terms", terms] if structure and terms else [])]
    if accept:
        args.append("--accept-poor-fit")
    code, outp, err, secs = sh(args, timeout=2400, cwd=work)
    structure = work / out / "structure.txt"
    return {"code": code, "seconds": round(secs, 1), "stdout": outp[-4000:],
            "stderr": err[-4000:], "verdicts": parse_verdicts(work / out),
            "structure": structure.read_text() if structure.exists() else None,
            "identified": (work / out / "identified.toml").exists()}


def errors(log: Path, true: Path | None) -> dict:
    """Max |angle - reference| after 10 s and 20 s of a run's or a simulation's log (the
    server's true angles when its record ``true`` exists, else the log's angles)."""
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t"]) for r in rows])
    ref = np.array([[float(r["psi_ref"]), float(r["phi_ref"])] for r in rows])
    meas = np.array([[float(r["psi"]), float(r["phi"])] for r in rows])
    out: dict = {"duration": float(t[-1]) if len(t) else 0.0}
    if true is not None and true.exists():
        rec = np.load(true)
        tt, xx = rec["t"], rec["x"]
        idx = np.clip(np.searchsorted(tt, t - 1e-9), 0, len(tt) - 1)
        ang = xx[idx, :2]
        out["source"] = "true"
    else:
        ang = meas
        out["source"] = "log" if true is None else "measured"
    e = np.abs(ang - ref)
    for after in (10.0, 20.0):
        sel = t >= after
        out[f"psi_after_{after:g}"] = float(e[sel, 0].max()) if sel.any() else None
        out[f"phi_after_{after:g}"] = float(e[sel, 1].max()) if sel.any() else None
    return out


def closed_loop(work: Path, variant: str, identified: Path, tag: str = "") -> dict:
    res = {}
    for kind, files in CONTROLLERS.items():
        kind_tag = kind + tag
        configs = [str(f) for f in (*files, identified, "rig.toml", "kalman.toml")]
        layers = [x for f in configs for x in ("--config", f)]
        # docs/on-your-rig.md step 6: the law on the identified model first
        sim_out = work / "logs" / f"law-sim-{kind_tag}"
        code, o, e, secs = sh(["simulate", *layers, "--duration", "30",
                               "--out", str(sim_out), "--no-plots", "--overwrite"],
                              timeout=600, cwd=work)
        sim = {"code": code, "seconds": round(secs, 1),
               "warnings": [x for x in e.splitlines() if "Warning" in x][:3],
               "message": "\n".join(x for x in e.splitlines()[-2:] if code != 0)}
        if (sim_out / "trajectory.csv").exists():
            sim.update(errors(sim_out / "trajectory.csv", None))
        server = Server(variant=variant, lock="none", psi0=0.0, phi0=0.0, dt=0.001,
                        periods=30_010, seed=2, record=work / f"true-law-{kind_tag}.npz",
                        max_seconds=900)
        out = work / "logs" / f"law-{kind_tag}"
        code, o, e, secs = sh(["run", "--rig", f"udp://127.0.0.1:{server.port}",
                               "--lockstep", *layers, "--duration", "30",
                               "--out", str(out), "--overwrite"], timeout=900, cwd=work)
        summary = server.close()
        last = [x for x in (o + e).splitlines() if x.strip()]
        r = {"code": code, "seconds": round(secs, 1), "server": summary,
             "message": "\n".join(last[-3:])}
        log = out / "trajectory.csv"
        if log.exists():
            r.update(errors(log, work / f"true-law-{kind_tag}.npz"))
        r["simulated_on_identified_model"] = sim
        res[kind] = r
        print(f"  {kind}: run exit {code} in {secs:.0f} s; {r.get('duration')} s logged",
              flush=True)
        if code != 0:
            print("    " + "\n    ".join(last[-3:]), flush=True)
    return res


def fmt(x) -> str:
    return "-" if x is None else f"{x:.4f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="manual", choices=tuple(VARIANTS))
    ap.add_argument("--work", default=None, help="work folder (default: a temp folder)")
    ap.add_argument("--skip-closed-loop", action="store_true")
    ap.add_argument("--no-structure", action="store_true",
                    help="identify without --structure (the staged fit's model)")
    ap.add_argument("--terms", help="identify --structure --terms NAMES (or 'all': every "
                    "structural term, those offered only when named too)")
    ap.add_argument("--fallback-error", type=float, nargs="*", default=[], metavar="RAD",
                    help="also run cascade-robust as shipped with [controller.predictive] "
                    "fallback_error = RAD (one controller per value)")
    ap.add_argument("--layer", nargs="*", default=[], metavar="TOML",
                    help="one more closed loop per file: configs/cascade-robust-rig.toml with "
                    "the file laid over it (named cascade-robust-rig+STEM)")
    ap.add_argument("--reuse-logs", action="store_true",
                    help="keep the logs already in --work (skip recording)")
    ap.add_argument("--reuse-id", action="store_true",
                    help="keep the fits already in --work and the figures of the last "
                    "results JSON (implies --reuse-logs)")
    a = ap.parse_args(argv)
    work = Path(a.work or f"/tmp/foreign-rig-{a.variant}").resolve()
    work.mkdir(parents=True, exist_ok=True)
    # docs/on-your-rig.md: the rig's description, and the two small files of step 6
    for name, text in (("rig.toml", RIG_TABLE), ("kalman.toml", KALMAN),
                       ("no-plan.toml", NO_PLAN)):
        (work / name).write_text(text)
    for value in a.fallback_error:  # the shipped stage, handing the plant back sooner
        layer = work / f"fallback-{value:g}.toml"
        layer.write_text(f"[controller.predictive]\nfallback_error = {value!r}\n")
        CONTROLLERS[f"cascade-robust-fallback-{value:g}"] = (
            ROOT / "configs" / "cascade-robust.toml", layer.name)
    for name in a.layer:  # the rig's config with one more layer (a setting tried on it)
        layer = Path(name).resolve()
        CONTROLLERS[f"cascade-robust-rig+{layer.stem}"] = (
            ROOT / "configs" / "cascade-robust-rig.toml", layer)
    hang = VARIANTS[a.variant].psi_h
    result: dict = {"variant": a.variant, "hanging_psi": hang, "work": str(work)}
    t0 = time.monotonic()
    print(f"recording the experiments ({a.variant}) in {work}", flush=True)
    if a.reuse_logs or a.reuse_id:
        result["runs"] = "reused"
    else:
        result["runs"] = record_experiments(work, a.variant, hang)
    terms = ",".join(STRUCTURAL_TERMS) if a.terms == "all" else a.terms
    tag = "-nostructure" if a.no_structure else ("-terms" if terms else "")
    id_dir = "id" + tag
    result["structure"] = not a.no_structure
    out = ROOT / "benchmarks" / "results" / f"foreign_rig_{a.variant}{tag.replace('-', '_')}.json"
    if a.reuse_id:
        before = json.loads(out.read_text())
        ident = before["identify"]
        if "identify_accepted" in before:
            result["identify_accepted"] = before["identify_accepted"]
        if isinstance(before.get("runs"), list):  # the recording these fits came from
            result["runs"] = before["runs"]
        if a.skip_closed_loop and "closed_loop" in before:  # keep what is not re-run
            result["closed_loop"] = before["closed_loop"]
    else:
        print("identify" + ("" if tag else " --structure"), flush=True)
        ident = identify(work, accept=False, out=id_dir, structure=not a.no_structure,
                         terms=terms)
        print(f"  exit {ident['code']} in {ident['seconds']} s", flush=True)
    result["identify"] = ident
    identified = work / id_dir / "identified.toml"
    if not ident["identified"] and not a.reuse_id:
        print("identify --accept-poor-fit", flush=True)
        acc = identify(work, accept=True, out=id_dir + "-accepted",
                       structure=not a.no_structure, terms=terms)
        result["identify_accepted"] = {k: acc[k] for k in ("code", "seconds", "identified")}
    if not identified.exists():
        identified = work / (id_dir + "-accepted") / "identified.toml"
    if not a.skip_closed_loop and identified.exists():
        print("closed loop (paper scenario, 30 s)", flush=True)
        result["closed_loop"] = closed_loop(work, a.variant, identified, tag)
    result["seconds"] = round(time.monotonic() - t0, 1)

    print()
    print(f"identify exit code: {ident['code']}")
    print(f"{'stage':<14} {'verdict':<8} detail")
    for v in ident["verdicts"]:
        stage = v.get("stage", "?")
        vaf = ", ".join(f"{k[:-4]} VAF {float(v[k]):.4g} % NRMSE {float(v[k[:-4] + '_nrmse']):.3g}"
                        for k in v if k.endswith("_vaf") and v[k])
        print(f"{stage:<14} {v.get('verdict', '?'):<8} {vaf}")
    if ident.get("structure"):
        print("  " + ident["structure"].splitlines()[0])
    for line in ident["stderr"].splitlines():
        if "stage" in line or "structure" in line.lower():
            print("  " + line[:300])
    if "closed_loop" in result:
        print(f"\n{'controller':<23} {'exit':>4} {'|e_psi|>10s':>12} {'|e_phi|>10s':>12} "
              f"{'|e_psi|>20s':>12} {'|e_phi|>20s':>12}  angles")
        for kind, r in result["closed_loop"].items():
            for label, x in ((kind, r), ("  on id. model", r["simulated_on_identified_model"])):
                print(f"{label:<23} {x['code']:>4} {fmt(x.get('psi_after_10')):>12} "
                      f"{fmt(x.get('phi_after_10')):>12} {fmt(x.get('psi_after_20')):>12} "
                      f"{fmt(x.get('phi_after_20')):>12}  {x.get('source', '-')}")
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"\nwritten {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
