"""``twinrotor simulate``: one closed-loop run, its files and a summary table."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from twinrotor._progress import notice_if_slow
from twinrotor.cli._common import positive_int
from twinrotor.parameters import PRESETS

__all__ = ["add_parser"]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="run one closed-loop simulation (default: the paper's Section 4 over 400 s)",
        description="Simulate the TRMS under a controller; writes trajectory.csv, "
        "trajectory.parquet, metrics.json, config.toml and Figures 6-11.",
    )
    p.add_argument("--config", type=Path, action="append",
                   help="TOML configuration file; repeat it to lay files over each other in "
                   "order (a later file's keys win, e.g. --config configs/lqr.toml "
                   "--config id/identified.toml)")
    p.add_argument("--duration", type=float, help="simulated time in s (default 400)")
    p.add_argument("--dt", type=float, help="controller period in s (default 0.001)")
    p.add_argument("--preset", choices=sorted(PRESETS), help="plant parameter preset")
    p.add_argument("--out", type=Path, help="output folder (default twinrotor-out/simulate-TIME)")
    p.add_argument("--every", type=positive_int, default=1, metavar="N",
                   help="keep every N-th controller sample (default 1: all, in "
                        "trajectory.parquet)")
    p.add_argument("--csv-every", type=positive_int, metavar="N",
                   help="keep every N-th of those rows in trajectory.csv (default: one row "
                        "per 10 ms; 1: every row)")
    p.add_argument("--record", choices=("true", "measured"),
                   help="state columns: the true state, or what the sensors reported, with no "
                   "rate columns, as a rig logs it (default: [output] record, else true)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--pdf", action="store_true", help="also write the figures as PDF")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    p.set_defaults(handler=_simulate)


def _simulate(args: argparse.Namespace) -> int:
    from twinrotor.folders import check_out_folder, input_files
    from twinrotor.simulation.precompile import compile_in_parallel
    from twinrotor.simulation.run import resolve_config

    cfg = resolve_config(args.config, duration=args.duration, dt=args.dt, preset=args.preset)
    if args.record is not None:
        cfg = cfg.replace(record=args.record)
    if args.out is not None:  # before any work (the move checks again)
        check_out_folder(args.out, overwrite=args.overwrite,
                         inputs=input_files(args.config, cfg))
    with compile_in_parallel(cfg):  # on an empty kernel cache, a helper on the other core
        return _simulate_to_folder(args, cfg)


def _simulate_to_folder(args: argparse.Namespace, cfg) -> int:
    from twinrotor import limits
    from twinrotor.folders import input_files
    from twinrotor.output import atomic_folder, simulate_to_folder
    from twinrotor.plotting import thinning

    csv_every = args.csv_every or limits.csv_every_default(cfg.dt, args.every)
    needs = limits.check(cfg.n_steps, cfg.dt, args.every, csv_every,
                         args.out or Path("twinrotor-out"), plots=not args.no_plots,
                         streamed=True)
    with atomic_folder(args.out, command="simulate", overwrite=args.overwrite,
                       inputs=input_files(args.config, cfg)) as stage:
        compile_time = _warm_up(cfg)
        # after the kernels: the reference's own kernel is then one of them (on an empty
        # cache, compiling it first cost 0.7-1.4 s more)
        warning = limits.reference_beyond_stops(cfg)
        if warning:
            print(f"twinrotor: warning: {warning}", file=sys.stderr)
        figures = None
        if not args.no_plots:
            def figures(result) -> None:
                import matplotlib

                matplotlib.use("Agg")  # files only, no window: this process is the CLI's
                from twinrotor.plotting import save_paper_figures

                save_paper_figures(result, stage.tmp, workers=2,
                                   formats=("png", "pdf") if args.pdf else ("png",))

        # the files are streamed as the run goes, and the figures drawn while the last of
        # them are written; in memory only the rows the figures draw
        result = simulate_to_folder(cfg, stage.tmp, record_every=args.every,
                                    csv_every=csv_every, keep_every=thinning(needs.rows),
                                    while_writing=figures)
    result.jit_time = max(result.jit_time, compile_time)
    print(_summary(result))
    print(f"files written to {stage.out}/")
    return 0


PROBE_STEPS = 2000


def _warm_up(cfg) -> float:
    """Compile or load the kernels (saying so if it takes long), then time a short probe
    and announce runs longer than a few seconds; returns the compiling time."""
    import time

    from twinrotor.simulation.run import simulate

    probe = cfg.replace(duration=min(cfg.duration, PROBE_STEPS * cfg.dt))
    start = time.perf_counter()
    with notice_if_slow():
        simulate(probe)
    compiled = time.perf_counter() - start
    timed = simulate(probe)
    expected = timed.wall_time * cfg.n_steps / max(1, probe.n_steps)
    if expected > 5.0:
        print(f"twinrotor: simulating {cfg.n_steps} steps, about {expected:.0f} s "
              f"(timed on a {probe.n_steps}-step probe) ...", file=sys.stderr, flush=True)
    return compiled


def _summary(result) -> str:
    m = result.metrics
    cfg = result.config
    rows = [
        f"twinrotor simulate: {cfg.duration:g} s at dt = {cfg.dt:g} s "
        f"({cfg.n_steps} steps) in {result.wall_time:.3f} s "
        f"(+ {result.jit_time:.2f} s compiling or loading the kernels), preset {cfg.preset!r}, "
        f"controller {cfg.controller.name!r}",
        f"{'':12}{'RMS':>11}{'max':>11}{f'RMS t>={cfg.options.settle_time:g}s':>14}"
        f"{f'max t>={cfg.options.settle_time:g}s':>14}{'settle [s]':>12}",
    ]
    for axis, sym in (("psi", "e_psi [rad]"), ("phi", "e_phi [rad]")):
        rows.append(
            f"{sym:12}{m[f'e_{axis}_rms']:11.3e}{m[f'e_{axis}_max']:11.3e}"
            f"{m[f'e_{axis}_rms_settled']:14.3e}{m[f'e_{axis}_max_settled']:14.3e}"
            f"{m[f'e_{axis}_t_settle']:12.3f}"
        )
    rows.append(f"{'':12}{'peak [V]':>11}{'RMS [V]':>11}{'saturated':>14}{'∫u² [V²s]':>14}")
    for u in ("u_m", "u_t"):
        rows.append(
            f"{u:12}{m[f'{u}_peak']:11.3f}{m[f'{u}_rms']:11.3f}"
            f"{100 * m[f'{u}_sat_fraction']:13.2f}%{m[f'{u}_energy']:14.3f}"
        )
    return "\n".join(rows)
