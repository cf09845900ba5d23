"""Files a run leaves behind: trajectory (CSV and Parquet), metrics (JSON), config (TOML).

Parquet is the binary format: columnar and typed, it keeps float64 exactly, compresses
well and opens directly in pandas, polars, R (arrow), Julia and MATLAB without a schema
of our own; it needs only pyarrow, which pandas already uses.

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

from twinrotor.simulation.run import Result

__all__ = ["atomic_folder", "write_result"]


@contextmanager
def atomic_folder(out: Path, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder that becomes ``out`` if the block finishes without error."""
    out = Path(out)
    if out.exists() and not overwrite and any(out.iterdir()):
        raise FileExistsError(f"output folder {str(out)!r} exists and is not empty")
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


def write_result(result: Result, folder: Path, *, formats: tuple[str, ...] = ("csv", "parquet")
                 ) -> list[Path]:
    """Write trajectory, metrics and resolved config of ``result`` into ``folder``."""
    folder = Path(folder)
    written = []
    frame = result.to_dataframe()
    if "csv" in formats:
        written.append(folder / "trajectory.csv")
        frame.to_csv(written[-1], index=False, float_format="%.10g")
    if "parquet" in formats:
        written.append(folder / "trajectory.parquet")
        frame.to_parquet(written[-1], index=False)
    written.append(folder / "metrics.json")
    cfg = result.config
    payload = {
        "metrics": result.metrics,
        "run": {
            "duration_s": cfg.duration, "dt_s": cfg.dt, "substeps": cfg.substeps,
            "steps": cfg.n_steps, "wall_time_s": result.wall_time,
            "jit_time_s": result.jit_time,
            "final_state": dict(zip(frame.columns[1:7], result.final_state.tolist(), strict=True)),
        },
    }  # fmt: skip
    written[-1].write_text(json.dumps(payload, indent=2, allow_nan=True) + "\n")
    written.append(folder / "config.toml")
    written[-1].write_text(cfg.to_toml())
    return written
