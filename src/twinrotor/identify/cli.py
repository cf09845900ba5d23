"""``twinrotor experiment`` and ``twinrotor identify`` (registered in ``twinrotor.cli``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_experiment_parser", "add_identify_parser"]


def add_experiment_parser(sub) -> None:
    p = sub.add_parser("experiment", help="write an identification experiment (program + config)",
                       description="Write DIR/run.toml (and DIR/program.csv, the voltages of an "
                       "open-loop experiment); record the log with "
                       "'twinrotor simulate --config DIR/run.toml --out LOG' or on a rig.")
    p.add_argument("name", nargs="?", help="experiment name (see --list)")
    p.add_argument("--out", type=Path, help="output folder")
    p.add_argument("--list", action="store_true", help="list the experiments")
    p.add_argument("--hang", type=float, metavar="PSI",
                   help="the pitch angle (rad) where your beam hangs at rest (default: the "
                   "paper's -0.62): the experiments that start hanging start there, and "
                   "pitch-swing's release is set from it")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    p.set_defaults(handler=_experiment)


def _experiment(args: argparse.Namespace) -> int:
    from twinrotor.identify.experiments import EXPERIMENTS, start_angles, write_experiment
    from twinrotor.output import atomic_folder

    if args.list:
        for e in EXPERIMENTS.values():
            print(f"{e.name:13} lock = {e.lock!r:7} {e.duration:g} s: {e.excites}.\n"
                  f"{'':13} determines {', '.join(e.lumps)}")
        return 0
    if args.name is None or args.out is None:
        raise ValueError("give an experiment NAME and --out DIR (or --list)")
    if args.name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {args.name!r} (known: {', '.join(EXPERIMENTS)})")
    initial = start_angles(EXPERIMENTS[args.name], args.hang)  # refused before any file
    with atomic_folder(args.out, command="experiment", overwrite=args.overwrite) as stage:
        files = write_experiment(args.name, stage.tmp, args.hang)
    start = f", starting at psi = {initial['psi']:g} rad" if args.hang is not None and \
        "psi" in initial else ""
    print(f"experiment {args.name!r} written to {args.out}/ "
          f"({', '.join(f.name for f in files)}){start}")
    return 0


def _structure(args: argparse.Namespace) -> bool | list[str]:
    """``--structure``, or the candidate terms of ``--terms``."""
    from twinrotor.parameters import STRUCTURAL_TERMS

    if args.terms is None:
        return args.structure
    if not args.structure:
        raise ValueError("--terms names the candidates of --structure; give both")
    names = [t.strip() for t in args.terms.split(",") if t.strip()]
    unknown = [t for t in names if t not in STRUCTURAL_TERMS]
    if unknown or not names:
        raise ValueError(f"--terms {args.terms!r}: unknown term {unknown[0] if unknown else ''!r}"
                         f" (known: {', '.join(STRUCTURAL_TERMS)})")
    return names


def add_identify_parser(sub) -> None:
    p = sub.add_parser("identify", help="fit the model's lumped coefficients to rig logs",
                       description="Staged simulation-error fit of the lumped coefficients, "
                       "each stage scored on held-out samples and judged good, poor or "
                       "failed; writes summary.txt, tables, figures and (when every stage "
                       "is good, or with --accept-poor-fit) identified.toml. Exit codes: 0 "
                       "every stage good (or --accept-poor-fit), 2 bad input, 3 a stage "
                       "poor or failed.")
    p.add_argument("--data", nargs="+", required=True, type=Path, metavar="LOG",
                   help="trajectory files (CSV or Parquet) of the experiments")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--base", type=Path, help="TOML with [model] preset/parameters to start from")
    p.add_argument("--free", help="comma-separated lumped coefficients to fit (default: all "
                   "the logs determine)")
    p.add_argument("--validate", nargs="+", type=Path, default=[], metavar="LOG",
                   help="logs only scored, not fitted")
    p.add_argument("--experiment", help="experiment of logs without a config.toml beside them")
    p.add_argument("--accept-poor-fit", action="store_true",
                   help="write identified.toml even when a stage is poor or failed (marked "
                   "POOR FIT inside; loading it warns) and exit 0")
    p.add_argument("--structure", action="store_true",
                   help="after the staged fit, select the model's optional structural terms "
                   "(friction laws, cubic and one-sided cable, gyroscopic torque, linear "
                   "thrust, linear reaction) the logs call for, by held-out BIC; writes "
                   "structure.txt")
    p.add_argument("--terms", metavar="NAME,...",
                   help="with --structure: the candidate terms, comma-separated (default: "
                   "every term but linear_reaction, which is offered only when named)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    p.set_defaults(handler=_identify)


def _identify(args: argparse.Namespace) -> int:
    from twinrotor.config import warn_if_poor_fit
    from twinrotor.identify.core import identify
    from twinrotor.identify.report import write_report
    from twinrotor.identify.validation import EXIT_POOR_FIT
    from twinrotor.output import atomic_folder, check_out_folder
    from twinrotor.parameters import Parameters

    inputs = _inputs(args)
    check_out_folder(args.out, overwrite=args.overwrite, inputs=inputs)  # before the fit
    if args.base:
        warn_if_poor_fit(args.base)
    base = Parameters.from_toml(args.base) if args.base else None
    free = None if args.free is None else [n.strip() for n in args.free.split(",") if n.strip()]
    result = identify(args.data, base=base, free=free, validate=args.validate,
                      experiment=args.experiment, structure=_structure(args))
    model = result.good or args.accept_poor_fit
    with atomic_folder(args.out, command="identify", overwrite=args.overwrite,
                       inputs=inputs) as stage:
        write_report(result, stage.tmp, plots=not args.no_plots, model=model)
        if result.structure is not None:
            (stage.tmp / "structure.txt").write_text(result.structure.summary() + "\n")
    print(result.summary(), end="")
    if result.structure is not None:
        print(result.structure.summary())
    print(f"files written to {args.out}/")
    if model:
        print(f"next, the law on the rig with this model (from a clone; docs/on-your-rig.md, "
              f"step 6): twinrotor run --rig URL --config configs/cascade-robust-rig.toml "
              f"--config {args.out}/identified.toml --config rig.toml")
    for v in result.poor:
        print(f"twinrotor identify: {v.line()}"
              + (f"; likely missing: {v.missing[0]}" if v.missing else ""), file=sys.stderr)
    if result.good:
        return 0
    if args.accept_poor_fit:
        print(f"twinrotor identify: poor fit accepted: {args.out}/identified.toml is marked "
              "POOR FIT", file=sys.stderr)
        return 0
    print(f"twinrotor identify: identified.toml not written (a stage is not good; "
          f"--accept-poor-fit writes it, marked); exit code {EXIT_POOR_FIT}", file=sys.stderr)
    return EXIT_POOR_FIT


def _inputs(args: argparse.Namespace) -> list[Path]:
    """The files identify reads: the logs, the config.toml beside each, --base."""
    logs = [*args.data, *args.validate]
    return [*logs, *(Path(log).parent / "config.toml" for log in logs),
            *([args.base] if args.base else [])]
