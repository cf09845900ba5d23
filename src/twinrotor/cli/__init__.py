"""Command line: ``twinrotor simulate | compare | montecarlo | experiment | identify | twin |
run | app``.

Thin by design: parse, call the library, write files, print a summary.

Each subcommand is a module with ``add_parser(sub)``, which adds its subparser and sets
``handler`` (a function of the parsed arguments returning the exit code). A new command
is one module and one entry in :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Callable, Sequence

from twinrotor import __version__
from twinrotor.app import cli as app
from twinrotor.cli import compare, montecarlo, simulate
from twinrotor.cli._common import USER_ERRORS, Parser
from twinrotor.identify import cli as identify
from twinrotor.rig import cli as rig

__all__ = ["COMMANDS", "build_parser", "main"]

COMMANDS: list[Callable[[argparse._SubParsersAction], object]] = [
    simulate.add_parser,
    compare.add_parser,
    montecarlo.add_parser,
    identify.add_experiment_parser,
    identify.add_identify_parser,
    rig.add_twin_parser,
    rig.add_run_parser,
    app.add_parser,
]


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="twinrotor", description="Twin Rotor MIMO System: simulation and studies."
    )
    parser.add_argument("--version", action="version", version=f"twinrotor {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(sub)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as one line, like the errors: the message, not the source line that
    raised it (a PoorFitWarning showed ``config = load_config(config)``)."""
    print(f"twinrotor: warning: {message}", file=file or sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        return _main(args)


def _main(args: argparse.Namespace) -> int:
    try:
        code = args.handler(args)
        sys.stdout.flush()
        return code
    except BrokenPipeError:  # `twinrotor ... | head`: the reader had enough; quiet, like cat
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("twinrotor: interrupted", file=sys.stderr)
        return 130
    except USER_ERRORS as exc:
        print(f"twinrotor: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print("twinrotor: error: out of memory; nothing more was written (ask for a shorter "
              "run, fewer runs or --no-plots)", file=sys.stderr)
        return 1
    except RuntimeError as exc:  # SimulationDiverged and friends
        print(f"twinrotor: error: {exc}", file=sys.stderr)
        return 1
