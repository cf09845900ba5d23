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
from pathlib import Path

from twinrotor.folders import atomic_folder, check_out_folder
from twinrotor.simulation.layout import SIGNALS
from twinrotor.simulation.run import Result

__all__ = ["TrajectoryWriter", "atomic_folder", "check_out_folder", "simulate_to_folder",
           "trajectory_columns", "write_result", "write_summary"]


BLOCK_ROWS = 1 << 16  # rows per Parquet row group and per CSV block


def trajectory_columns(cfg) -> tuple[str, ...]:
    """The columns of a trajectory file: every signal, but no rates when the state
    columns hold measured signals (``[output] record = "measured"``)."""
    if cfg.options.record == "measured":
        return tuple(name for name in SIGNALS if name not in ("dpsi", "dphi"))
    return SIGNALS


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
                       keep_every: int = 1, chunk_rows: int | None = None) -> Result:
    """Run ``cfg`` in chunks (``simulation.stream``), streaming its trajectory into
    ``folder`` as it goes: the files of :func:`write_result`, equal to those of the run
    made in one call, in bounded memory whatever the duration. Returns the Result with
    every ``keep_every``-th row of the record (for the figures)."""
    from twinrotor.simulation.stream import simulate_streamed

    folder = Path(folder)
    with TrajectoryWriter(cfg, csv=folder / "trajectory.csv",
                          parquet=folder / "trajectory.parquet", csv_every=csv_every) as writer:
        result = simulate_streamed(cfg, record_every=record_every, keep_every=keep_every,
                                   sinks=(writer.write,), chunk_rows=chunk_rows)
    write_summary(result, folder)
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


class TrajectoryWriter:
    """The trajectory files of a run, written chunk by chunk as its record is produced.

    ``write(first_row, block)`` takes rows first_row, first_row + 1, ... of the record, in
    order: all of them into the Parquet file (one row group per call), every
    ``csv_every``-th row of the record (counted from row 0, whatever the blocks) into the
    CSV. ``csv``/``parquet``: the file paths (None: not written). The files are complete
    when the ``with`` block (or ``close``) ends.
    """

    def __init__(self, cfg, *, csv: Path | None = None, parquet: Path | None = None,
                 csv_every: int = 1):
        if isinstance(csv_every, bool) or not isinstance(csv_every, int) or csv_every < 1:
            raise ValueError(f"csv_every must be an integer >= 1, got {csv_every!r}")
        self.names = trajectory_columns(cfg)
        self.csv_every = csv_every
        self.parquet = None if parquet is None else Path(parquet)
        self._parquet_writer = None
        self._csv = None
        if csv is not None:
            # open across write() calls, closed by close(); a plain header, then the values
            # as pyarrow writes them
            self._csv = Path(csv).open("wb")  # noqa: SIM115
            self._csv.write((",".join(self.names) + "\n").encode())

    def write(self, first_row: int, block) -> None:
        if self._csv is not None:
            rows = block[(-first_row) % self.csv_every::self.csv_every]
            if rows.shape[0]:
                _write_csv_block(rows, self.names, self._csv)
        if self.parquet is not None:
            self._write_parquet(_table(block, self.names))

    def _write_parquet(self, table) -> None:
        import pyarrow.parquet

        if self._parquet_writer is None:
            self._parquet_writer = pyarrow.parquet.ParquetWriter(self.parquet, table.schema)
        self._parquet_writer.write_table(table)

    def close(self) -> None:
        if self._csv is not None:
            self._csv.close()
            self._csv = None
        if self.parquet is not None:
            if self._parquet_writer is None:  # no rows: the file still has the columns
                import numpy as np

                self._write_parquet(_table(np.empty((0, len(SIGNALS))), self.names))
            self._parquet_writer.close()
            self.parquet = None

    def __enter__(self) -> TrajectoryWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _table(block, names: tuple[str, ...]):
    import pyarrow as pa

    return pa.table({name: block[:, SIGNALS.index(name)] for name in names})


def _write_csv_block(block, names: tuple[str, ...], fh) -> None:
    import pyarrow.csv

    pyarrow.csv.write_csv(_table(block, names), fh,
                          pyarrow.csv.WriteOptions(include_header=False))
