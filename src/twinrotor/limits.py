"""What a ``twinrotor simulate`` run will need, estimated before it starts.

A run made in one call keeps its whole record in memory (one float64 row of the 17
signals per kept sample: 136 bytes), so its memory grows with duration / (dt * every).
``twinrotor simulate`` streams its files chunk by chunk (``streamed=True``): it holds one
chunk of the record, the pyarrow buffers of writing it and the rows the figures draw,
whatever the duration (benchmarks/bench_memory.py measures it). Disk grows with the
duration either way. Bytes per row on disk, measured (400,001 rows: Parquet 166, CSV 327;
2e7 rows: Parquet 166, CSV 328 at one CSV row in 10); we count 175 and 340.
:func:`check` refuses a run that needs more memory than is available or more disk than
is free, with one line naming the option that reduces it. :func:`check_study` does the
same for a Monte Carlo study (its draws, per-run table and error envelopes grow with the
number of runs) and :func:`check_run` for a rig log. The bounds every config shares (the
most periods a run or an input delay may take) are in ``twinrotor._checks``.
"""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from twinrotor._checks import MAX_STEPS, whole_number
from twinrotor.simulation.layout import N_SIGNALS

__all__ = ["Needs", "available_memory", "check", "check_run", "check_study",
           "csv_every_default", "estimate", "format_size", "format_time", "streamed_memory",
           "study_needs"]

ROW_BYTES = 8 * N_SIGNALS
PARQUET_ROW_BYTES = 175
CSV_ROW_BYTES = 340
BASE_MEMORY = 400 * 2**20  # interpreter, numba, pyarrow, matplotlib
FIGURES_BYTES = 2 * 2**20


@dataclass(frozen=True)
class Needs:
    rows: int
    csv_rows: int
    memory: int
    disk: int


def csv_every_default(dt: float, every: int) -> int:
    """Rows of the Parquet file per CSV row: one CSV row per 10 ms (at least every row)."""
    return max(1, round(0.01 / (dt * every)))


def streamed_memory() -> int:
    """Memory (bytes) of a run streamed to its files: the base, a chunk of the record and
    twice that for pyarrow's buffers of writing it, the rows the figures draw."""
    from twinrotor.plotting import MAX_POINTS
    from twinrotor.simulation.run import CHUNK_ROWS

    return BASE_MEMORY + (3 * CHUNK_ROWS + MAX_POINTS) * ROW_BYTES


def estimate(n_steps: int, every: int, csv_every: int, *, plots: bool = True,
             streamed: bool = False) -> Needs:
    """Memory and disk (bytes) of a run of ``n_steps`` keeping every ``every``-th sample,
    made in one call, or ``streamed`` to its files in chunks."""
    rows = n_steps // every + 1
    csv_rows = (rows - 1) // csv_every + 1
    memory = streamed_memory() if streamed else BASE_MEMORY + rows * ROW_BYTES
    disk = rows * PARQUET_ROW_BYTES + csv_rows * CSV_ROW_BYTES + plots * FIGURES_BYTES
    return Needs(rows, csv_rows, memory, disk)


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo (bytes), else free physical pages; None if unknown."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _free_disk(out: Path) -> int | None:
    for folder in (Path(out), *Path(out).absolute().parents):
        if folder.exists():
            try:
                return shutil.disk_usage(folder).free
            except OSError:
                return None
    return None


def _size(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.3g} {unit}"
        n /= 1000
    raise AssertionError


def check(n_steps: int, dt: float, every: int, csv_every: int, out: Path, *,
          plots: bool = True, memory: int | None = None, disk: int | None = None,
          streamed: bool = False) -> Needs:
    """Raise ValueError (one line) if the run would not fit; ``memory``/``disk``: what is
    available (default: measured); ``streamed``: see :func:`estimate`."""
    whole_number(every, "--every", 1, MAX_STEPS)
    whole_number(csv_every, "--csv-every", 1, MAX_STEPS)
    needs = estimate(n_steps, every, csv_every, plots=plots, streamed=streamed)
    memory = available_memory() if memory is None else memory
    disk = _free_disk(out) if disk is None else disk
    kept = "every sample" if every == 1 else f"1 sample in {every}"
    what = f"{n_steps * dt:g} s at dt = {dt:g} s keeping {kept} ({needs.rows} rows)"
    if memory is not None and needs.memory > memory and streamed:
        raise ValueError(f"{what} needs about {_size(needs.memory)} of memory whatever the "
                         f"duration (it is written in chunks), {_size(memory)} available: "
                         "free some memory")
    if memory is not None and needs.memory > memory:
        room = max(1, memory // 2 - BASE_MEMORY)  # leave half of it to everything else
        fit = math.ceil(every * (needs.memory - BASE_MEMORY) / room)
        raise ValueError(f"{what} needs about {_size(needs.memory)} of memory, "
                         f"{_size(memory)} available: keep fewer samples with --every N "
                         f"(--every {fit} fits) or shorten --duration")
    if disk is not None and needs.disk > disk:
        ratio = needs.disk / max(1, disk - FIGURES_BYTES)
        raise ValueError(f"{what} needs about {_size(needs.disk)} on disk, {_size(disk)} "
                         f"free for {out}: keep fewer samples with --every N "
                         f"(--every {math.ceil(every * ratio)} fits) or a sparser CSV "
                         "with --csv-every N")
    return needs


# -- a Monte Carlo study ----------------------------------------------------------------
#: bytes a study holds per run whatever its length: the draws (packed parameters,
#: initial state, options, seed: 97 float64), the per-run table's 85 columns twice
#: (the chunks' frames and their concatenation) and the batch's per-run outputs
STUDY_RUN_BYTES = 8 * (97 + 2 * 85 + 32)
#: bytes per run and envelope sample: the float32 errors (2 axes) and, while the
#: envelope is computed, a float64 copy of one axis and NumPy's sorted copy of it
STUDY_SAMPLE_BYTES = 2 * 4 + 8 + 8
#: on disk per run: a chunk's row of the table and its errors, then runs.parquet
STUDY_DISK_RUN_BYTES = 2 * 85 * 8


def study_needs(runs: int, rows: int, chunk: int, *, plots: bool = True) -> Needs:
    """Memory and disk (bytes) of a Monte Carlo study of ``runs`` runs keeping ``rows``
    envelope samples each, in chunks of ``chunk`` runs (a chunk's batch holds its
    decimated records, float64 rows of every signal, until its errors are taken)."""
    memory = (BASE_MEMORY + runs * (STUDY_RUN_BYTES + rows * STUDY_SAMPLE_BYTES)
              + chunk * rows * ROW_BYTES)
    disk = runs * (STUDY_DISK_RUN_BYTES + rows * 2 * 4) + plots * FIGURES_BYTES
    return Needs(runs * rows, 0, memory, disk)


def check_study(runs: int, rows: int, chunk: int, duration: float, out: Path | None, *,
                plots: bool = True, memory: int | None = None,
                disk: int | None = None) -> Needs:
    """Raise ValueError (one line, with the estimate) if the study would not fit in the
    memory available or on the disk of ``out`` (None: nothing written); before anything
    of its size is allocated."""
    needs = study_needs(runs, rows, chunk, plots=plots)
    memory = available_memory() if memory is None else memory
    disk = (_free_disk(out) if out is not None else None) if disk is None else disk
    what = f"{runs} runs of {duration:g} s keeping {rows} envelope samples each"
    per_run = STUDY_RUN_BYTES + rows * STUDY_SAMPLE_BYTES
    if memory is not None and needs.memory > memory:
        # fewer runs come in chunks as much smaller: the same share of the runs per chunk
        per_run_chunked = per_run + chunk / runs * rows * ROW_BYTES
        fit = int(max(0, memory // 2 - BASE_MEMORY) // per_run_chunked)
        advice = (f"about {fit} runs fit (--runs), or keep fewer samples" if fit >= 1 else
                  "not one run fits: keep fewer samples")
        raise ValueError(f"{what} need about {_size(needs.memory)} of memory, "
                         f"{_size(memory)} available: {advice} ([montecarlo] "
                         "envelope_points)")
    if out is not None and disk is not None and needs.disk > disk:
        raise ValueError(f"{what} need about {_size(needs.disk)} on disk, {_size(disk)} free "
                         f"for {out}: fewer runs (--runs) or fewer envelope samples "
                         "([montecarlo] envelope_points)")
    return needs


def format_size(n: float) -> str:
    """``n`` bytes in B, KB, MB, GB or TB (powers of 1000), 3 digits."""
    return _size(n)


def format_time(seconds: float) -> str:
    """``seconds`` as a few seconds, minutes, hours or days."""
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.2g} s"


# -- a run against a rig ------------------------------------------------------------------
#: bytes per period of a rig log's trajectory.csv (22 columns as text; measured 250-330)
RUN_CSV_ROW_BYTES = 340


def check_run(n_periods: int, dt: float, out: Path, *, disk: int | None = None) -> int:
    """Raise ValueError (one line, with the estimate) if the log of a ``twinrotor run``
    of ``n_periods`` would not fit on the disk of ``out``; the log is written as the run
    goes, so its memory does not grow with the duration. Returns the bytes needed."""
    need = (n_periods + 1) * RUN_CSV_ROW_BYTES
    disk = _free_disk(out) if disk is None else disk
    if disk is not None and need > disk:
        raise ValueError(f"a run of {n_periods * dt:g} s at dt = {dt:g} s logs {n_periods + 1} "
                         f"periods, about {_size(need)} of trajectory.csv, {_size(disk)} "
                         f"free for {out}: shorten --duration")
    return need


def reference_beyond_stops(cfg, points: int = 2001) -> str | None:
    """A warning if the reference q*(t) leaves the mechanical stops (checked on ``points``
    times over the run), else None: the plant cannot follow it there."""
    import numpy as np

    t = np.linspace(0.0, cfg.duration, points)
    q = cfg.reference.evaluate(t)
    p = cfg.params
    for i, (axis, low, high) in enumerate((("psi", p.psi_min, p.psi_max),
                                           ("phi", p.phi_min, p.phi_max))):
        outside = (q[:, i] < low) | (q[:, i] > high)
        if outside.any():
            k = int(np.flatnonzero(outside)[0])
            return (f"the reference {axis}* = {q[k, i]:.4g} rad at t = {t[k]:.4g} s is beyond "
                    f"the stops ({low:g} .. {high:g} rad): the plant cannot follow it there")
    return None
