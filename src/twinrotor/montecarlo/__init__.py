"""Robustness studies: Monte Carlo over parameter error, initial state, noise and sampling.

:func:`run_montecarlo` draws N plant parameter sets (every physical parameter of Tables
1-5 scaled by 1 + s xi, see :mod:`twinrotor.sampling`) and N initial states once, up
front, from ``numpy.random.default_rng(seed)``; gives each run a noise seed spawned from
the same seed; runs them chunk by chunk through the compiled batch
(:func:`twinrotor.simulation.batch.simulate_batch`) on this machine, or on a Dask
cluster with ``scheduler=``; and answers with a per-run table, a summary (fraction of
runs whose errors enter and stay within ``band`` from ``after`` on, quantiles, worst
case) and the envelope of e_psi and e_phi over time. The controller always keeps the
config's nominal model: only the simulated plant is perturbed.

Measurement noise, encoder quantization, a controller period longer than the plant step
(``[simulation] dt`` and ``substeps``), an input delay and disturbance torques come from
the base config's ``[sensors]``, ``[actuators]``, ``[disturbance]`` and ``[simulation]``
tables; the study's own settings from its ``[montecarlo]`` table (see
:mod:`twinrotor.montecarlo.settings`).

With ``out_dir``, the study is written in place (one run at a time holds the folder's
lock; see :mod:`twinrotor.folders`): ``config.toml`` first, then each finished chunk's
rows and errors at once to ``out_dir/chunks/part-XXXX.parquet`` and ``errors-XXXX.npy``;
Ctrl-C raises :class:`MonteCarloInterrupted` (a KeyboardInterrupt) naming them, and
``resume=True`` (``--resume``) later runs only the missing chunks of the same study (its
config must be identical), with a result equal bit for bit to an uninterrupted one.
A finished study leaves ``runs.parquet`` (and
``runs.csv`` with ``csv=True``), ``summary.json``, ``summary.txt``, ``envelope.parquet``,
``config.toml`` (base config plus ``[montecarlo]``: reruns the study),
``mc_envelope.png`` and ``mc_histograms.png``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twinrotor._checks import thread_count
from twinrotor.config import ConfigError, SimulationConfig
from twinrotor.folders import (
    FolderError,
    FolderLock,
    SetAside,
    check_out_folder,
    input_files,
    read_manifest,
    write_manifest,
)
from twinrotor.simulation.blas import plans_ahead
from twinrotor.simulation.run import resolve_config

from . import engine
from .engine import SchedulerError
from .report import (
    chunk_table,
    envelope,
    format_summary,
    plot_envelope,
    plot_histograms,
    summarize,
)
from .report import describe as describe_settings
from .settings import MonteCarloSettings, load_study, resolve_settings

__all__ = [
    "MonteCarloInterrupted",
    "MonteCarloResult",
    "MonteCarloSettings",
    "SchedulerError",
    "load_study",
    "run_montecarlo",
]


class MonteCarloInterrupted(KeyboardInterrupt):
    """Ctrl-C during a study; ``parts`` are the chunk files already on disk."""

    def __init__(self, done: int, runs: int, parts: list[Path], chunk_dir: Path | None):
        self.done, self.runs, self.parts, self.chunk_dir = done, runs, parts, chunk_dir
        if chunk_dir is None:
            where = "nothing was written (no output folder given)"
        elif parts:
            where = (f"their rows are on disk in {len(parts)} chunk file(s) "
                     f"{chunk_dir}/part-*.parquet")
        else:
            where = f"no chunk had finished; {chunk_dir}/ holds no results"
        super().__init__(f"Monte Carlo interrupted after {done} of {runs} runs; {where}")


@dataclass
class MonteCarloResult:
    """A finished study.

    ``table`` has one row per run (drawn parameters, initial state, metrics; see
    :func:`twinrotor.montecarlo.report.chunk_table`), ``summary`` the answer,
    ``t`` (rows,) the envelope's sample times, ``errors`` (N, rows, 2) float32 the
    decimated e_psi, e_phi = q - q* of every run (NaN after a failure) and
    ``envelope`` its quantiles by name.
    """

    config: SimulationConfig
    settings: MonteCarloSettings
    table: Any  # pandas.DataFrame
    summary: dict[str, Any]
    t: np.ndarray
    errors: np.ndarray
    envelope: dict[str, np.ndarray]
    wall_time: float
    backend: str
    out_dir: Path | None = None
    resumed_chunks: int = 0  # chunks read back from disk by resume=True

    def envelope_frame(self):  # -> pandas.DataFrame
        """The envelope as a table: ``t`` then the quantile columns."""
        import pandas as pd

        return pd.DataFrame({"t": self.t, **self.envelope})

    def __str__(self) -> str:
        return format_summary(self.summary)


def _study(config: Any) -> tuple[SimulationConfig | dict | None, dict[str, Any]]:
    """(base config, raw [montecarlo] table) from whatever ``config`` is."""
    if isinstance(config, str | Path):
        return load_study(config)
    if isinstance(config, Mapping):
        data = dict(config)
        table = data.pop("montecarlo", {})
        if not isinstance(table, Mapping):
            raise ConfigError(f"[montecarlo] must be a table, got {table!r}")
        return data, dict(table)
    return config, {}


def _study_toml(cfg: SimulationConfig, settings: MonteCarloSettings) -> str:
    import tomli_w

    return tomli_w.dumps(cfg.to_dict() | {"montecarlo": settings.to_table()})


def _same_study(a: str, b: str) -> bool:
    """Equal studies (chunk size and scheduler aside: they change no number)."""
    import tomllib

    da, db = tomllib.loads(a), tomllib.loads(b)
    for d in (da, db):
        for key in ("chunk_size", "scheduler"):
            d.get("montecarlo", {}).pop(key, None)
    return da == db


def _prepare_out(out_dir: Path, overwrite: bool, resume: bool, study: str
                 ) -> tuple[dict | None, SetAside | None]:
    """Check ``out_dir``: the manifest resumed (or None) and, for --overwrite, the earlier
    study's files set aside until the first chunk is on disk (or None)."""
    out_dir = Path(out_dir)
    manifest = check_out_folder(out_dir, overwrite=overwrite, resume=resume)
    if resume:
        if manifest is None or manifest.get("command") != "montecarlo":
            raise FolderError(f"--resume: {str(out_dir)!r} holds no Monte Carlo study")
        if manifest.get("complete"):
            raise FolderError(f"--resume: the study in {str(out_dir)!r} is complete")
        try:
            stored = (out_dir / "config.toml").read_text()
        except OSError:
            stored = ""
        if not _same_study(stored, study):
            raise FolderError(f"--resume: the study config differs from the one in "
                              f"{str(out_dir / 'config.toml')!r}; resume with that file "
                              "(--config) or start a new study")
        return manifest, None
    return None, SetAside(out_dir, manifest) if manifest is not None else None


def _write_atomic(frame, path: Path) -> None:
    tmp = path.with_name(f".tmp-{path.name}")
    try:
        frame.to_parquet(tmp, index=False)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def run_montecarlo(
    config: SimulationConfig | str | Path | dict[str, Any] | None = None,
    *,
    runs: int | None = None,
    seed: int | None = None,
    uncertainty: float | None = None,
    distribution: str | None = None,
    per_parameter: Mapping[str, float] | None = None,
    initial_spread: float | Mapping[str, float] | None = None,
    band: float | None = None,
    after: float | None = None,
    duration: float | None = None,
    scheduler: Any = None,
    chunk_size: int | None = None,
    threads: int | None = None,
    envelope_points: int | None = None,
    progress: bool | Callable[[int], None] = True,
    out_dir: str | Path | None = None,
    csv: bool = False,
    plots: bool = True,
    overwrite: bool = False,
    resume: bool = False,
    announce: Callable[[str], None] | None = None,
) -> MonteCarloResult:
    """Run a Monte Carlo robustness study of ``config``'s closed loop.

    Parameters
    ----------
    config
        The base run: a SimulationConfig, a study TOML file (a simulation config with an
        optional ``[montecarlo]`` table), a dict of tables, or None (the paper's scenario).
    runs, seed, uncertainty, distribution, per_parameter, initial_spread, band, after
        Study settings; None takes the ``[montecarlo]`` entry, else the default: seed 0,
        uncertainty 0.1 (relative spread of every physical parameter), distribution
        ``"uniform"`` (or ``"normal"``, uncertainty = relative std), per_parameter
        ``{name: spread}`` overriding it by name, initial_spread 0 (a number: uniform
        +- rad on psi and phi, or ``{state: spread}``), band 0.01 rad, after 20 s.
    duration
        Simulated seconds per run (default: the config's).
    scheduler
        A Dask scheduler address (``"tcp://host:8786"``), a ``Client`` or a cluster
        object; None (and no ``[montecarlo] scheduler``) runs on this machine.
    chunk_size, threads, envelope_points
        Runs per chunk (default about 40 chunks), numba threads on this machine, and
        samples per run kept for the envelope (default 600).
    progress
        True: a tqdm bar on stderr; a callable: called with the number of finished runs
        after each chunk; False: silent.
    out_dir, csv, plots, overwrite, resume
        Where to write the results (see the module docstring); also CSV; figures;
        replace a folder of twinrotor's files; finish an interrupted study in ``out_dir``.
    announce
        Called once, before the first chunk runs, with a line estimating the study: runs,
        periods, memory, disk and (on this machine, from a short timed probe) time.

    A study that would need more memory than is available, or more disk than ``out_dir``
    has free, is refused before anything is drawn or written (``twinrotor.limits``).
    Ctrl-C is seen within a fraction of a second, even inside a long compiled chunk
    (``simulation.batch``: the chunk runs in a thread of its own, which it finishes in the
    background, its output dropped).

    Raises
    ------
    ValueError
        Bad settings (runs < 1, a negative spread, ...), naming the offender.
    SchedulerError
        The scheduler cannot be reached within 3 s, or Dask is not installed.
    MonteCarloInterrupted
        Ctrl-C; the finished chunks are in ``out_dir/chunks``.
    """
    thread_count(threads)
    base, table = _study(config)
    cfg = resolve_config(base, duration=duration)
    inputs = input_files(config if isinstance(config, str | Path) else None, cfg)
    settings = resolve_settings(
        table, runs=runs, seed=seed, uncertainty=uncertainty, distribution=distribution,
        uncertainty_per_parameter=per_parameter, initial_spread=initial_spread, band=band,
        after=after, chunk_size=chunk_size, envelope_points=envelope_points,
        scheduler=scheduler if isinstance(scheduler, str) else None,
    )  # fmt: skip
    if settings.after >= cfg.duration:
        raise ValueError(f"after = {settings.after:g} s must be shorter than the duration "
                         f"({cfg.duration:g} s)")
    _check_size(cfg, settings, threads, out_dir, plots)
    client, owned = None, False
    target = scheduler if scheduler is not None and not isinstance(scheduler, str) else (
        settings.scheduler)
    if target is not None:  # connect before anything is written or drawn
        client, owned = engine.connect(target)
    try:
        return _run(cfg, settings, client, threads, progress, out_dir, csv, plots, overwrite,
                    resume, announce, inputs)
    finally:
        if owned:
            client.close()


def _check_size(cfg: SimulationConfig, settings: MonteCarloSettings, threads: int | None,
                out_dir: str | Path | None, plots: bool) -> None:
    """Refuse a study too big for this machine's memory or the disk of ``out_dir``,
    before anything is connected, drawn or written (``limits.check_study``)."""
    import numba

    from twinrotor import limits

    n = settings.runs
    rows = cfg.n_steps // engine.record_every(cfg, settings.envelope_points) + 1
    workers = threads or numba.get_num_threads()
    chunk = settings.chunk_size or engine.default_chunk(n, workers, local=True)
    if engine.side_by_side(math.ceil(n / chunk), workers):  # that many chunks in memory
        chunk *= workers
    limits.check_study(n, rows, min(n, chunk), cfg.duration,
                       None if out_dir is None else Path(out_dir), plots=plots)


PROBE_RUN_STEPS = 200_000  # runs x periods of the timed probe of ``_announce``


def _announce(cfg, draws, every, threads, bounds, todo, local: bool, plots: bool,
              announce: Callable[[str], None], side_by_side: int = 1) -> None:
    """The study's estimate, one line: runs, periods, memory, disk, and on this machine
    the time of the chunks to run, from a short probe of the first one's runs (same loop:
    SIMD lanes or scalar, on ``threads``), ``side_by_side`` chunks at a time."""
    from twinrotor import limits

    runs = sum(bounds[i][1] - bounds[i][0] for i in todo)
    chunk = max(hi - lo for lo, hi in bounds)
    rows = cfg.n_steps // every + 1
    needs = limits.study_needs(draws.params.shape[0], rows, chunk, plots=plots)
    line = (f"{runs} runs of {cfg.duration:g} s ({cfg.n_steps:,} periods of "
            f"{cfg.dt:g} s each) in {len(todo)} chunk(s): about "
            f"{limits.format_size(needs.memory)} of memory, "
            f"{limits.format_size(needs.disk)} on disk")
    lo, hi = bounds[todo[0]] if todo else (0, 0)
    size = min(hi - lo, engine.LANES * (threads or _threads()))
    if local and size >= 2:  # (a one-run batch is a kernel of its own, not worth a compile)
        steps = max(1, min(cfg.n_steps, PROBE_RUN_STEPS // size))
        wall = engine.probe(cfg, draws, slice(lo, lo + size), steps, threads)
        seconds = wall / (size * steps) * runs * cfg.n_steps / side_by_side
        line += f", {limits.format_time(seconds)} on this machine"
        if plans_ahead(cfg.controller):  # the probe's first periods are the law's alone
            line += (" for the law, plus the predictive stage's re-plans on the plants it "
                     "takes over (from supervise_after on: not in the probe)")
    announce(line)


def _threads() -> int:
    import numba

    return numba.get_num_threads()


def _warm_up(cfg: SimulationConfig, draws, every: int, threads: int | None, chunk: int
             ) -> None:
    """Compile or load the batch kernel before the progress bar starts (saying so): one
    period of the first chunk's runs, so that the same loop (SIMD lanes or scalar) is
    chosen as for the chunks."""
    if draws.params.shape[0] < 2:
        return
    from twinrotor._progress import notice_if_slow

    with notice_if_slow():
        engine.probe(cfg, draws, slice(0, max(2, chunk)), 1, threads)


def _run(cfg, settings, client, threads, progress, out_dir, csv, plots, overwrite, resume,
         announce=None, inputs=()) -> MonteCarloResult:
    study = _study_toml(cfg, settings)
    if out_dir is None:
        if resume:
            raise ValueError("resume needs the output folder of the interrupted study")
        return _execute(cfg, settings, client, threads, progress, None, None, csv, plots,
                        announce=announce)
    out_dir = Path(out_dir)
    check_out_folder(out_dir, overwrite=overwrite, resume=resume,  # before creating anything
                     inputs=inputs)
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        with FolderLock(out_dir):  # then again, holding the folder
            manifest, aside = _prepare_out(out_dir, overwrite, resume, study)
            return _execute(cfg, settings, client, threads, progress, out_dir, manifest, csv,
                            plots, study, announce, aside)
    except BaseException:
        if created and not any(out_dir.iterdir()):
            out_dir.rmdir()
        raise


class _Folder:
    """The in-place study folder: what this study wrote, listed in the manifest."""

    def __init__(self, out_dir: Path, manifest: dict | None, chunk: int):
        self.out_dir = out_dir
        self.run_id = manifest["run_id"] if manifest else None
        self.chunk = int(manifest.get("chunk_size", chunk)) if manifest else chunk
        self.files = list(manifest["files"]) if manifest else []

    def add(self, *rel: str, complete: bool = False) -> None:
        self.files += [r for r in rel if r not in self.files]
        data = write_manifest(self.out_dir, "montecarlo", complete=complete,
                              run_id=self.run_id, files=self.files,
                              extra={"chunk_size": self.chunk})
        self.run_id = data["run_id"]

    def drop_chunks(self) -> None:
        for rel in [f for f in self.files if f.startswith("chunks/") and f != "chunks/"]:
            (self.out_dir / rel).unlink(missing_ok=True)
        self.files = [f for f in self.files if not f.startswith("chunks/")]
        with contextlib.suppress(OSError):
            (self.out_dir / "chunks").rmdir()


def _load_chunk(chunk_dir: Path, i: int):
    import pandas as pd

    part, err = chunk_dir / f"part-{i:04d}.parquet", chunk_dir / f"errors-{i:04d}.npy"
    if not (part.exists() and err.exists()):
        return None
    return pd.read_parquet(part), np.load(err)


def _execute(cfg, settings, client, threads, progress, out_dir, manifest, csv, plots,
             study: str = "", announce=None, aside: SetAside | None = None
             ) -> MonteCarloResult:
    try:
        result = _run_chunks(cfg, settings, client, threads, progress, out_dir, manifest, csv,
                        plots, study, announce, aside)
    except BaseException as exc:
        if aside is None or not aside.tmp.exists():
            raise
        written = read_manifest(out_dir)  # no chunk on disk: the earlier study goes back
        aside.restore(written["files"] if written else ())
        if isinstance(exc, MonteCarloInterrupted):
            exc.args = (f"{exc.args[0]}; the earlier study in {out_dir}/ was put back",)
        raise
    return result


def _run_chunks(cfg, settings, client, threads, progress, out_dir, manifest, csv, plots,
                study: str, announce, aside: SetAside | None) -> MonteCarloResult:
    import numba
    import pandas as pd
    from tqdm import tqdm

    n = settings.runs
    draws = engine.draw(cfg, settings)
    every = engine.record_every(cfg, settings.envelope_points)
    if client is None:
        workers = threads or numba.get_num_threads()
        backend = f"local, {workers} thread{'s' * (workers > 1)}"
    else:
        workers = engine.n_worker_threads(client)
        backend = f"dask {client.scheduler.address}, {workers} worker threads"
    chunk = settings.chunk_size or engine.default_chunk(n, workers, local=client is None)
    folder = _Folder(out_dir, manifest, chunk) if out_dir is not None else None
    if folder is not None:
        chunk = folder.chunk
    bounds = engine.chunk_bounds(n, chunk)
    rows = cfg.n_steps // every + 1
    errors = np.full((n, rows, 2), np.nan, np.float32)
    frames: dict[int, Any] = {}
    parts: list[Path] = []
    chunk_dir = None if out_dir is None else out_dir / "chunks"
    if folder is not None:
        if manifest is None:
            (out_dir / "config.toml").write_text(study)
            chunk_dir.mkdir(exist_ok=True)
            folder.add("config.toml", "chunks/")
        for i, (lo, hi) in enumerate(bounds):
            loaded = _load_chunk(chunk_dir, i) if manifest is not None else None
            if loaded is not None:
                frames[i], errors[lo:hi] = loaded
                parts.append(chunk_dir / f"part-{i:04d}.parquet")
    todo = [i for i in range(len(bounds)) if i not in frames]
    done = n - sum(bounds[i][1] - bounds[i][0] for i in todo)
    # side by side, each chunk runs on one thread: warm up and time that loop
    alone = client is None and engine.side_by_side(len(todo), workers)
    if client is None and todo and (progress is True or announce is not None):
        _warm_up(cfg, draws, every, 1 if alone else threads, bounds[0][1] - bounds[0][0])
    if announce is not None:
        _announce(cfg, draws, every, 1 if alone else threads, bounds, todo, client is None,
                  plots, announce, workers if alone else 1)
    bar = tqdm(total=n, initial=done, unit="run", desc="montecarlo", file=sys.stderr,
               disable=progress is not True, dynamic_ncols=True)
    start = time.perf_counter()
    chunks = (engine.iter_local(cfg, draws, bounds, every, threads, only=todo)
              if client is None else engine.iter_dask(client, cfg, draws, bounds, every,
                                                      only=todo))
    try:
        for i, out in chunks:
            lo, hi = bounds[i]
            frames[i] = chunk_table(cfg, settings, draws, lo, out)
            errors[lo:hi] = out.errors
            if folder is not None:
                # listed first: a kill between the two leaves a listed chunk missing (run
                # again on --resume), never an unlisted one (a foreign file to --resume).
                # The part file is written last: once it exists, the chunk is complete
                folder.add(f"chunks/part-{i:04d}.parquet", f"chunks/errors-{i:04d}.npy")
                _save_atomic(out.errors, chunk_dir / f"errors-{i:04d}.npy")
                _write_atomic(frames[i], chunk_dir / f"part-{i:04d}.parquet")
                parts.append(chunk_dir / f"part-{i:04d}.parquet")
                if aside is not None:  # a result on disk: the earlier study can go
                    aside.drop()
                    aside = None
            done += hi - lo
            bar.update(hi - lo)
            if callable(progress):
                progress(done)
    except KeyboardInterrupt:
        raise MonteCarloInterrupted(done, n, sorted(parts), chunk_dir) from None
    finally:
        chunks.close()
        bar.close()
    wall = time.perf_counter() - start
    table = pd.concat([frames[i] for i in range(len(bounds))], ignore_index=True)
    summary = summarize(table, cfg, settings, {
        "wall_time_s": wall, "backend": backend, "chunk_size": chunk, "chunks": len(bounds),
        "envelope_dt_s": every * cfg.dt,
    })  # fmt: skip
    t = np.arange(rows) * every * cfg.dt
    result = MonteCarloResult(cfg, settings, table, summary, t, errors, envelope(errors),
                              wall, backend, out_dir, len(bounds) - len(todo))
    if folder is not None:
        written = write_outputs(result, out_dir, csv=csv, plots=plots)
        folder.drop_chunks()
        folder.add(*(p.relative_to(out_dir).as_posix() for p in written), complete=True)
    return result


def _save_atomic(array: np.ndarray, path: Path) -> None:
    tmp = path.with_name(f".tmp-{path.name}")
    try:
        with tmp.open("wb") as fh:
            np.save(fh, array)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_outputs(result: MonteCarloResult, folder: Path, *, csv: bool = False,
                  plots: bool = True) -> list[Path]:
    """Write the table, summary, envelope and figures of ``result`` into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = [folder / "runs.parquet"]
    _write_atomic(result.table, written[-1])
    if csv:
        written.append(folder / "runs.csv")
        result.table.to_csv(written[-1], index=False, float_format="%.10g")
    written.append(folder / "summary.json")
    written[-1].write_text(json.dumps(result.summary, indent=2) + "\n")
    written.append(folder / "summary.txt")
    written[-1].write_text(format_summary(result.summary) + "\n")
    written.append(folder / "envelope.parquet")
    _write_atomic(result.envelope_frame(), written[-1])
    if plots:
        title = (f"{result.settings.runs} runs, parameter error "
                 f"{describe_settings(result.settings)}")
        written.append(plot_envelope(result.t, result.envelope, result.settings,
                                     folder / "mc_envelope.png", title))
        written.append(plot_histograms(result.table, result.settings,
                                       folder / "mc_histograms.png", title))
    return written
