"""Trajectory files written chunk by chunk: ``trajectory.parquet`` and ``trajectory.csv``.

Used by :mod:`twinrotor.output` (a run's folder) and by ``simulate(record_file=...)``;
it depends on nothing but the record's layout, so the simulation can stream into it.
"""

from __future__ import annotations

from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

from twinrotor.simulation.layout import SIGNALS

__all__ = ["TrajectoryWriter", "trajectory_columns"]


def trajectory_columns(cfg) -> tuple[str, ...]:
    """The columns of a trajectory file: every signal, but no rates when the state
    columns hold measured signals (``[output] record = "measured"``)."""
    if cfg.options.record == "measured":
        return tuple(name for name in SIGNALS if name not in ("dpsi", "dphi"))
    return SIGNALS


class TrajectoryWriter:
    """The trajectory files of a run, written chunk by chunk as its record is produced.

    ``write(first_row, block)`` takes rows first_row, first_row + 1, ... of the record, in
    order: all of them into the Parquet file (one row group per call), every
    ``csv_every``-th row of the record (counted from row 0, whatever the blocks) into the
    CSV. ``csv``/``parquet``: the file paths (None: not written). The files are complete
    when the ``with`` block (or ``close``) ends.

    ``background=True`` writes in a thread of its own, so that the caller goes on (with
    the next chunk of the run, or with the figures) while pyarrow encodes and writes,
    which it does without the GIL: ``write`` copies the block and returns, at most
    ``MAX_PENDING`` blocks wait, and an error of the thread is raised by the next
    ``write`` or by ``close``. The files are the same.
    """

    MAX_PENDING = 2  # blocks queued for the background thread (each a copy)

    def __init__(self, cfg, *, csv: Path | None = None, parquet: Path | None = None,
                 csv_every: int = 1, background: bool = False):
        if isinstance(csv_every, bool) or not isinstance(csv_every, int) or csv_every < 1:
            raise ValueError(f"csv_every must be an integer >= 1, got {csv_every!r}")
        self.names = trajectory_columns(cfg)
        self.csv_every = csv_every
        self.parquet = None if parquet is None else Path(parquet)
        self._parquet_writer = None
        self._csv = None
        self._thread = ThreadPoolExecutor(1, "twinrotor-writer") if background else None
        self._pending: deque[Future] = deque()
        if csv is not None:
            # open across write() calls, closed by close(); a plain header, then the values
            # as pyarrow writes them
            self._csv = Path(csv).open("wb")  # noqa: SIM115
            self._csv.write((",".join(self.names) + "\n").encode())

    def write(self, first_row: int, block) -> None:
        if self._thread is None:
            self._write(first_row, block)
            return
        while self._pending and (self._pending[0].done()
                                 or len(self._pending) >= self.MAX_PENDING):
            self._pending.popleft().result()  # raises what the thread raised
        self._pending.append(self._thread.submit(self._write, first_row, block.copy()))

    def _write(self, first_row: int, block) -> None:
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
        try:
            while self._pending:
                self._pending.popleft().result()
        finally:
            self._close_files()

    def _close_files(self) -> None:
        if self._thread is not None:
            for future in self._pending:  # after an error: what is still queued is dropped
                future.cancel()
            self._thread.shutdown(wait=True)
            self._thread = None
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
    """The columns of ``block`` as a pyarrow Table of float64, each a contiguous copy
    wrapped as it is (``pa.array`` would import pandas, 0.2-0.4 s of a CLI run, to
    check for pandas objects)."""
    import numpy as np
    import pyarrow as pa

    columns = []
    for name in names:
        column = np.ascontiguousarray(block[:, SIGNALS.index(name)], dtype=np.float64)
        columns.append(pa.Array.from_buffers(pa.float64(), column.size,
                                             [None, pa.py_buffer(column)]))
    return pa.Table.from_arrays(columns, names=list(names))


def _write_csv_block(block, names: tuple[str, ...], fh) -> None:
    import pyarrow.csv

    pyarrow.csv.write_csv(_table(block, names), fh,
                          pyarrow.csv.WriteOptions(include_header=False))
