"""``twinrotor run``'s log, on disk as the run goes, in bounded memory.

The loop hands each period's row to :class:`RunLog`; about every second (the first row at
once) the rows so far go to a writer thread (:class:`LogWriter`), which appends them to
``trajectory.csv`` with one ``write`` and an ``fsync``, and accumulates the timing report
(:class:`TimingStats`). The first block on disk is the run's first result: only then is
the folder moved into place (:class:`twinrotor.folders.LiveFolder`), so a run that never
heard from its rig leaves an earlier run's files as they were. A kill leaves the periods
written so far, a CSV that pandas and ``twinrotor identify`` read (with ``config.toml``,
written with the first block, beside it); memory holds a few blocks whatever the duration.

The CSV is the one the whole log written at once gives (pyarrow's shortest decimals),
byte for byte: each row is formatted on its own.
"""

from __future__ import annotations

import io
import math
import os
import queue
import sys
import threading
import time
from collections.abc import Sequence

import numpy as np

from twinrotor.folders import LiveFolder

__all__ = ["BLOCK_S", "LogWriter", "RunLog", "TimingStats", "csv_block"]

BLOCK_S = 1.0  # s of run handed to the writer at a time (and the most a kill loses)
MAX_BLOCK_ROWS = 1 << 16
MAX_QUEUED = 64  # blocks waiting for the disk before the run is stopped
SWITCH_S = 1e-4  # s, the interpreter's switch interval while the writer thread runs
TRAJECTORY = "trajectory.csv"
FILES = [TRAJECTORY, "config.toml"]


def csv_block(rows: np.ndarray, columns: Sequence[str]) -> bytes:
    """``rows`` as CSV lines (no header), as pyarrow writes a float64 table."""
    import pyarrow as pa
    import pyarrow.csv

    table = pa.table({name: rows[:, i] for i, name in enumerate(columns)})
    buf = io.BytesIO()
    pyarrow.csv.write_csv(table, buf, pyarrow.csv.WriteOptions(include_header=False))
    return buf.getvalue()


class Histogram:
    """Counts of non-negative values in bins of relative width :data:`RATIO` - 1 from
    :data:`LOW` s up (below it: one bin, reported as 0): percentiles to 0.05 % in fixed
    memory."""

    LOW = 1e-9
    RATIO = 1.001
    BINS = 2 + int(math.log(1e4 / LOW) / math.log(RATIO))

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS, np.int64)
        self.n = 0
        self.max = 0.0

    def add(self, values: np.ndarray) -> None:
        values = np.abs(np.asarray(values, float))
        values = values[np.isfinite(values)]
        if not len(values):
            return
        with np.errstate(divide="ignore"):
            idx = np.floor(np.log(values / self.LOW) / math.log(self.RATIO)) + 1
        idx = np.clip(np.nan_to_num(idx, neginf=0), 0, self.BINS - 1).astype(np.int64)
        np.add.at(self.counts, idx, 1)
        self.n += len(values)
        self.max = max(self.max, float(values.max()))

    def _value(self, rank: int) -> float:
        """The ``rank``-th smallest value (0-based), to the bin's resolution."""
        i = int(np.searchsorted(np.cumsum(self.counts), rank + 1))
        if i == 0:
            return 0.0
        return min(self.LOW * self.RATIO ** (i - 0.5), self.max)

    def percentile(self, q: float) -> float:
        """As ``numpy.percentile`` (linear between order statistics); 0 if empty."""
        if self.n == 0:
            return 0.0
        rank = q / 100 * (self.n - 1)
        lo, hi = math.floor(rank), math.ceil(rank)
        a, b = self._value(lo), self._value(hi)
        return a + (b - a) * (rank - lo)


class TimingStats:
    """The timing report of a run, accumulated block by block."""

    def __init__(self, columns: Sequence[str]) -> None:
        self.col = {name: i for i, name in enumerate(columns)}
        self.n = 0
        self.missed = _Runs()  # overruns
        self.jitter = Histogram()
        self.latency = Histogram()
        self.first_seq = self.last_seq = math.nan
        self.distinct = 0
        self.bridged = _Runs()

    def add(self, rows: np.ndarray, jitter: np.ndarray) -> None:
        if not len(rows):
            return
        self.n += len(rows)
        self.missed.add(rows[:, self.col["missed"]] > 0)
        if "bridged" in self.col:
            self.bridged.add(rows[:, self.col["bridged"]] > 0)
        self.jitter.add(jitter)
        self.latency.add(rows[:, self.col["latency"]])
        seq = rows[:, self.col["meas_seq"]]
        if math.isnan(self.first_seq):
            self.first_seq = float(seq[0])
            self.distinct = 1
        previous = np.concatenate(([self.last_seq if self.n > len(rows) else seq[0]], seq[:-1]))
        self.distinct += int(np.count_nonzero(seq != previous))
        self.last_seq = float(seq[-1])

    def report(self, reason: str, dt: float, packets: dict, *, lockstep: bool = False) -> dict:
        """The report; in lock-step (the rig paces the loop) without the real-time
        figures, which mean nothing there."""
        expected = int(self.last_seq - self.first_seq + 1) if self.n else 0
        if lockstep:
            return {"reason": reason, "mode": "lock-step", "periods": int(self.n), "dt_s": dt,
                    "latency_p99_s": self.latency.percentile(99),
                    "measurements_lost": max(expected - self.distinct, 0), "packets": packets}
        return {
            "reason": reason, "mode": "real-time", "periods": int(self.n), "dt_s": dt,
            "jitter_p50_s": self.jitter.percentile(50),
            "jitter_p99_s": self.jitter.percentile(99),
            "jitter_max_s": self.jitter.max,
            "overruns": self.missed.total,
            "overrun_fraction": self.missed.total / self.n if self.n else 0.0,
            "max_consecutive_overruns": self.missed.longest,
            "latency_p99_s": self.latency.percentile(99),
            "bridged_periods": self.bridged.total,
            "max_consecutive_bridged": self.bridged.longest,
            "longest_gap_s": (self.bridged.longest + 1) * dt if self.bridged.total else dt,
            "measurements_lost": max(expected - self.distinct, 0),
            "packets": packets,
        }  # fmt: skip


class _Runs:
    """Count and longest run of True in a boolean series given block by block."""

    def __init__(self) -> None:
        self.total = self.longest = self.current = 0

    def add(self, flags: np.ndarray) -> None:
        self.total += int(flags.sum())
        edges = np.diff(np.concatenate(([0], flags.view(np.int8), [0])))
        lengths = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
        if len(lengths) and flags[0]:
            lengths[0] += self.current  # the run the previous block ended with goes on
        if len(lengths):
            self.longest = max(self.longest, int(lengths.max()))
        self.current = int(lengths[-1]) if flags[-1] else 0


class LogWriter:
    """The thread that appends blocks of rows to ``trajectory.csv`` in ``folder``
    (publishing the folder after the first) and accumulates their :class:`TimingStats`."""

    def __init__(self, folder: LiveFolder, columns: Sequence[str], config_toml: str) -> None:
        self.folder = folder
        self.columns = tuple(columns)
        self.stats = TimingStats(columns)
        self.error: BaseException | None = None
        self.rows_written = 0
        csv_block(np.zeros((1, len(self.columns))), self.columns)  # import pyarrow now,
        # not in the thread while the loop runs (an import holds the interpreter lock)
        (folder.dir / "config.toml").write_text(config_toml)
        self.fd = os.open(folder.dir / TRAJECTORY, os.O_WRONLY | os.O_CREAT | os.O_TRUNC,
                          0o666)
        self._write((",".join(self.columns) + "\n").encode())
        self.queue: queue.Queue = queue.Queue(MAX_QUEUED)
        # the loop gets the interpreter back from this thread within SWITCH_S (Python's
        # default of 5 ms would be 5 periods at 1 kHz)
        self.switch = sys.getswitchinterval()
        sys.setswitchinterval(min(self.switch, SWITCH_S))
        self.thread = threading.Thread(target=self._work, name="twinrotor-log", daemon=True)
        self.thread.start()

    def put(self, rows: np.ndarray, jitter: np.ndarray) -> None:
        """Hand a block over (from the loop); raises what stopped the writer."""
        if self.error is not None:
            raise RuntimeError(f"the log cannot be written: {self.error}")
        try:
            self.queue.put_nowait((rows, jitter))
        except queue.Full:
            raise RuntimeError("the log cannot be written as fast as the run goes (disk "
                               "too slow)") from None

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self.fd, view):]

    def _work(self) -> None:
        while True:
            item = self.queue.get()
            if item is None:
                return
            if self.error is not None:
                continue
            rows, jitter = item
            try:
                self._write(csv_block(rows, self.columns))
                os.fsync(self.fd)
                self.rows_written += len(rows)
                self.stats.add(rows, jitter)
                if not self.folder.published:
                    self.folder.publish(FILES)
            except BaseException as exc:  # reported to the loop by put()
                self.error = exc

    def close(self) -> None:
        """Write what is queued, stop the thread, close the file; raise its error."""
        self.queue.put(None)
        self.thread.join()
        sys.setswitchinterval(self.switch)
        os.close(self.fd)
        if self.error is not None:
            raise self.error


class RunLog:
    """The rows of a run as the loop produces them (``add``, ``jitter.append``), handed
    to the :class:`LogWriter` about every :data:`BLOCK_S` s of the run, the first at once."""

    def __init__(self, writer: LogWriter | None, dt: float, n_columns: int) -> None:
        self.planner: dict = {}  # the predictive stage's re-plans (rig.planner)
        self.writer = writer
        self.block_rows = int(min(max(1, math.ceil(BLOCK_S / dt)), MAX_BLOCK_ROWS))
        self.n_columns = n_columns
        self.rows = np.full((1, n_columns), np.nan)  # the first row: the first result
        self.fill = 0
        self.n = 0
        self.reason = "completed"
        self.jitter = _Samples(self.block_rows)
        self.handed = time.monotonic()

    def add(self, row: np.ndarray) -> None:
        if self.fill == len(self.rows) or (
                self.fill and time.monotonic() - self.handed >= BLOCK_S):
            self.hand_over()
        self.rows[self.fill] = row
        self.fill += 1
        self.n += 1

    def hand_over(self) -> None:
        """Give the rows so far to the writer (raises what stopped it)."""
        if self.fill == 0:
            return
        rows, jitter = self.rows[:self.fill], self.jitter.take()
        self.rows = np.full((self.block_rows, self.n_columns), np.nan)
        self.fill = 0
        self.handed = time.monotonic()
        if self.writer is not None:
            self.writer.put(rows, jitter)

    def close(self) -> None:
        """Hand over the last rows and wait until all of them are on disk."""
        try:
            self.hand_over()
        finally:
            if self.writer is not None:
                self.writer.close()


class _Samples:
    """Jitter values of the current block (``append`` from the loop, ``take`` them)."""

    def __init__(self, size: int) -> None:
        self.values = np.empty(size + 1)
        self.n = 0

    def append(self, value: float) -> None:
        if self.n == len(self.values):
            self.values = np.concatenate((self.values, np.empty(len(self.values))))
        self.values[self.n] = value
        self.n += 1

    def take(self) -> np.ndarray:
        out = self.values[:self.n].copy()
        self.n = 0
        return out

    def __len__(self) -> int:
        return self.n
