"""Files a run leaves behind: trajectory (CSV and Parquet), metrics (JSON), config (TOML).

Parquet is the binary format: columnar and typed, it keeps float64 exactly, compresses
well and opens directly in pandas, polars, R (arrow), Julia and MATLAB without a schema
of our own. Both files are written by pyarrow (the CSV with the shortest decimal form
that reads back to the same float64, so it is exact too).

Folders are written atomically: everything goes into a hidden sibling folder that is
renamed into place at the end, so an error never leaves a half-written output folder.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from twinrotor.simulation.layout import SIGNALS
from twinrotor.simulation.run import Result

__all__ = ["atomic_folder", "check_out_folder", "trajectory_columns", "write_result"]


def check_out_folder(out: Path, *, overwrite: bool = False) -> None:
    """Refuse an existing, non-empty output folder unless ``overwrite`` (before any work)."""
    out = Path(out)
    if out.exists() and not overwrite and any(out.iterdir()):
        raise FileExistsError(f"output folder {str(out)!r} exists and is not empty "
                              "(use --overwrite to replace it)")


@contextmanager
def atomic_folder(out: Path, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder that becomes ``out`` if the block finishes without error."""
    out = Path(out)
    check_out_folder(out, overwrite=overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        shutil.rmtree(out)
    os.replace(tmp, out)


def trajectory_columns(cfg) -> tuple[str, ...]:
    """The columns of a trajectory file: every signal, but no rates when the state
    columns hold measured signals (``[output] record = "measured"``)."""
    if cfg.options.record == "measured":
        return tuple(name for name in SIGNALS if name not in ("dpsi", "dphi"))
    return SIGNALS


def write_result(result: Result, folder: Path, *, formats: tuple[str, ...] = ("csv", "parquet")
                 ) -> list[Path]:
    """Write trajectory, metrics and resolved config of ``result`` into ``folder``."""
    import pyarrow as pa
    import pyarrow.csv
    import pyarrow.parquet

    folder = Path(folder)
    written = []
    names = trajectory_columns(result.config)
    table = pa.table({name: result.record[:, SIGNALS.index(name)] for name in names})
    if "csv" in formats:
        written.append(folder / "trajectory.csv")
        with written[-1].open("wb") as fh:  # plain header, then the values as pyarrow writes them
            fh.write((",".join(names) + "\n").encode())
            pyarrow.csv.write_csv(table, fh, pyarrow.csv.WriteOptions(include_header=False))
    if "parquet" in formats:
        written.append(folder / "trajectory.parquet")
        pyarrow.parquet.write_table(table, written[-1])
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
