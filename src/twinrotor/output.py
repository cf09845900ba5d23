"""Files a run leaves behind: trajectory (CSV and Parquet), metrics (JSON), config (TOML).

Parquet is the binary format: columnar and typed, it keeps float64 exactly, compresses
well and opens directly in pandas, polars, R (arrow), Julia and MATLAB without a schema
of our own. Both files are written by pyarrow (the CSV with the shortest decimal form
that reads back to the same float64, so it is exact too).

Folders are written atomically and never replace a user's files: see
:mod:`twinrotor.folders`.
"""

from __future__ import annotations

import json
from pathlib import Path

from twinrotor.folders import atomic_folder, check_out_folder
from twinrotor.simulation.layout import SIGNALS
from twinrotor.simulation.run import Result

__all__ = ["atomic_folder", "check_out_folder", "trajectory_columns", "write_result"]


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

    The CSV keeps every ``csv_every``-th row of the record (the Parquet file all of them).
    Both are written block by block, so writing needs little memory beyond the record.
    """
    import pyarrow.parquet

    if isinstance(csv_every, bool) or not isinstance(csv_every, int) or csv_every < 1:
        raise ValueError(f"csv_every must be an integer >= 1, got {csv_every!r}")
    folder = Path(folder)
    written = []
    record = result.record
    names = trajectory_columns(result.config)
    if "csv" in formats:
        written.append(folder / "trajectory.csv")
        with written[-1].open("wb") as fh:  # plain header, then the values as pyarrow writes them
            fh.write((",".join(names) + "\n").encode())
            step = BLOCK_ROWS * csv_every
            for lo in range(0, record.shape[0], step):
                _write_csv_block(record[lo:lo + step:csv_every], names, fh)
    if "parquet" in formats:
        written.append(folder / "trajectory.parquet")
        writer = None
        try:
            for lo in range(0, max(1, record.shape[0]), BLOCK_ROWS):
                table = _table(record[lo:lo + BLOCK_ROWS], names)
                if writer is None:
                    writer = pyarrow.parquet.ParquetWriter(written[-1], table.schema)
                writer.write_table(table)
        finally:
            if writer is not None:
                writer.close()
    written.append(folder / "metrics.json")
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
    written[-1].write_text(json.dumps(payload, indent=2, allow_nan=True) + "\n")
    written.append(folder / "config.toml")
    written[-1].write_text(cfg.to_toml())
    return written


def _table(block, names: tuple[str, ...]):
    import pyarrow as pa

    return pa.table({name: block[:, SIGNALS.index(name)] for name in names})


def _write_csv_block(block, names: tuple[str, ...], fh) -> None:
    import pyarrow.csv

    pyarrow.csv.write_csv(_table(block, names), fh,
                          pyarrow.csv.WriteOptions(include_header=False))
