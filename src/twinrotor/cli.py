"""Command line: ``twinrotor simulate`` (and the studies built on it). Thin by design:
parse, call the library, write files, print a summary."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from twinrotor.config import ConfigError
from twinrotor.control.base import ControllerError
from twinrotor.parameters import PRESETS, ParameterError

__all__ = ["main"]

USER_ERRORS: tuple[type[BaseException], ...] = (
    ConfigError, ParameterError, ControllerError, ValueError, FileExistsError, OSError,
)  # fmt: skip


def default_out(command: str) -> Path:
    return Path("twinrotor-out") / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"


def _add_simulate(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="run one closed-loop simulation (default: the paper's Section 4 over 400 s)",
        description="Simulate the TRMS under a controller; writes trajectory.csv, "
        "trajectory.parquet, metrics.json, config.toml and Figures 6-11.",
    )
    p.add_argument("--config", type=Path, help="TOML configuration file")
    p.add_argument("--duration", type=float, help="simulated time in s (default 400)")
    p.add_argument("--dt", type=float, help="controller period in s (default 0.001)")
    p.add_argument("--preset", choices=sorted(PRESETS), help="plant parameter preset")
    p.add_argument("--out", type=Path, help="output folder (default twinrotor-out/simulate-TIME)")
    p.add_argument("--every", type=int, default=1, metavar="N",
                   help="keep every N-th controller sample in the files (default 1: all)")
    p.add_argument("--record", choices=("true", "measured"),
                   help="state columns: the true state, or what the sensors reported, with no "
                   "rate columns, as a rig logs it (default: [output] record, else true)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--pdf", action="store_true", help="also write the figures as PDF")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    p.set_defaults(handler=_simulate)


def _simulate(args: argparse.Namespace) -> int:
    from twinrotor.output import atomic_folder, check_out_folder, write_result
    from twinrotor.simulation.run import resolve_config, simulate

    cfg = resolve_config(args.config, duration=args.duration, dt=args.dt, preset=args.preset)
    if args.record is not None:
        cfg = dataclasses.replace(cfg, options=dataclasses.replace(cfg.options, record=args.record))
    out = args.out or default_out("simulate")
    check_out_folder(out, overwrite=args.overwrite)
    result = simulate(cfg, record_every=args.every)
    with atomic_folder(out, overwrite=True) as tmp:
        write_result(result, tmp)
        if not args.no_plots:
            from twinrotor.plotting import save_paper_figures

            save_paper_figures(result, tmp, formats=("png", "pdf") if args.pdf else ("png",))
    print(_summary(result))
    print(f"files written to {out}/")
    return 0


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


def _commands() -> list[Callable]:
    from twinrotor import cli_compare, cli_montecarlo
    from twinrotor.identify import cli as identify_cli

    return [_add_simulate, cli_compare.add_parser, cli_montecarlo.add_parser,
            identify_cli.add_experiment_parser, identify_cli.add_identify_parser]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="twinrotor", description="Twin Rotor MIMO System: simulation and studies."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for add in _commands():
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except KeyboardInterrupt:
        print("twinrotor: interrupted", file=sys.stderr)
        return 130
    except USER_ERRORS as exc:
        print(f"twinrotor: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # SimulationDiverged and friends
        print(f"twinrotor: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
