"""Files a run leaves behind: trajectory (CSV and Parquet), metrics (JSON), config (TOML).

Parquet is the binary format: columnar and typed, it keeps float64 exactly, compresses
well and opens directly in pandas, polars, R (arrow), Julia and MATLAB without a schema
of our own. Both files are written by pyarrow (the CSV with the shortest decimal form
that reads back to the same float64, so it is exact too).

A long run streams its files chunk by chunk as it goes (:func:`simulate_to_folder`, what
``twinrotor simulate`` does): the same files, equal to those of the run made in one call
and written by :func:`write_result`, in bounded memory whatever the duration.

Folders are written atomically and never replace a user's files: see
:mod:`twinrotor.folders`.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from twinrotor.folders import atomic_folder, check_out_folder
from twinrotor.simulation.layout import SIGNALS
from twinrotor.simulation.run import Result
from twinrotor.trajectory import TrajectoryWriter, trajectory_columns

__all__ = ["TrajectoryWriter", "atomic_folder", "check_out_folder", "simulate_to_folder",
           "trajectory_columns", "write_result", "write_summary"]


BLOCK_ROWS = 1 << 16  # rows per Parquet row group and per CSV block


def write_result(result: Result, folder: Path, *, formats: tuple[str, ...] = ("csv", "parquet"),
                 csv_every: int = 1) -> list[Path]:
    """Write trajectory, metrics and resolved config of ``result`` into ``folder``.

    The CSV keeps every ``csv_every``-th row of ``result.record`` (the Parquet file all of
    them). Both are written block by block (:class:`TrajectoryWriter`), so writing needs
    little memory beyond the record.
    """
    folder = Path(folder)
    paths = {fmt: folder / f"trajectory.{fmt}" for fmt in ("csv", "parquet") if fmt in formats}
    record = result.record
    with TrajectoryWriter(result.config, csv=paths.get("csv"), parquet=paths.get("parquet"),
                          csv_every=csv_every) as writer:
        for lo in range(0, record.shape[0], BLOCK_ROWS):
            writer.write(lo, record[lo:lo + BLOCK_ROWS])
    return [*paths.values(), *write_summary(result, folder)]


def simulate_to_folder(cfg, folder: Path, *, record_every: int = 1, csv_every: int = 1,
                       keep_every: int = 1, chunk_rows: int | None = None,
                       while_writing: Callable[[Result], object] | None = None) -> Result:
    """Run ``cfg`` in chunks (``simulation.run.simulate_streamed``), streaming its trajectory into
    ``folder`` as it goes: the files of :func:`write_result`, equal to those of the run
    made in one call, in bounded memory whatever the duration. Returns the Result with
    every ``keep_every``-th row of the record (for the figures).

    The files are written by a thread of their own (``TrajectoryWriter(background=True)``)
    while the run goes on; ``while_writing(result)``, if given, is called as soon as the
    run has ended, while that thread finishes (``twinrotor simulate`` draws its figures
    there). The function returns when both are done.
    """
    from twinrotor.simulation.run import simulate_streamed

    folder = Path(folder)
    with TrajectoryWriter(cfg, csv=folder / "trajectory.csv",
                          parquet=folder / "trajectory.parquet", csv_every=csv_every,
                          background=True) as writer:
        result = simulate_streamed(cfg, record_every=record_every, keep_every=keep_every,
                                   sinks=(writer.write,), chunk_rows=chunk_rows)
        write_summary(result, folder)
        if while_writing is not None:
            while_writing(result)
    return result


def write_summary(result: Result, folder: Path) -> list[Path]:
    """metrics.json (the metrics and the run's figures) and config.toml of ``result``."""
    folder = Path(folder)
    cfg = result.config
    payload = {
        "metrics": result.metrics,
        "run": {
            "duration_s": cfg.duration, "dt_s": cfg.dt, "substeps": cfg.substeps,
            "steps": cfg.n_steps, "wall_time_s": result.wall_time,
            "jit_time_s": result.jit_time,
            "final_state": dict(zip(SIGNALS[1:7], result.final_state.tolist(), strict=True)),
        },
    }  # fmt: skip
    written = [folder / "metrics.json", folder / "config.toml"]
    written[0].write_text(json.dumps(payload, indent=2, allow_nan=True) + "\n")
    written[1].write_text(cfg.to_toml())
    return written
