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

__all__ = ["atomic_folder", "check_out_folder", "write_result"]


def write_result(result: Result, folder: Path, *, formats: tuple[str, ...] = ("csv", "parquet")
                 ) -> list[Path]:
    """Write trajectory, metrics and resolved config of ``result`` into ``folder``."""
    import pyarrow as pa
    import pyarrow.csv
    import pyarrow.parquet

    folder = Path(folder)
    written = []
    table = pa.table({name: result.record[:, i] for i, name in enumerate(SIGNALS)})
    if "csv" in formats:
        written.append(folder / "trajectory.csv")
        with written[-1].open("wb") as fh:  # plain header, then the values as pyarrow writes them
            fh.write((",".join(SIGNALS) + "\n").encode())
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
