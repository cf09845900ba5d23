"""Monte Carlo studies: determinism across backends, the zero-spread limit, Ctrl-C, errors."""

from __future__ import annotations

import json
import os
import queue
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import twinrotor
from processes import start
from twinrotor import cli
from twinrotor.cli.montecarlo import INTERRUPTED, add_parser
from twinrotor.config import ConfigError, from_dict
from twinrotor.montecarlo import (
    MonteCarloInterrupted,
    SchedulerError,
    engine,
    load_study,
    run_montecarlo,
)
from twinrotor.montecarlo.settings import resolve_settings
from twinrotor.sampling import PERTURBED_NAMES
from twinrotor.simulation.layout import METRICS

DURATION = 5.0
AFTER = 3.0
NOISY = {
    "simulation": {"duration": DURATION},
    "sensors": {"noise_psi": 1e-3, "noise_phi": 1e-3, "noise_omega": 1.0,
                "resolution_psi": 2 * np.pi / 4096, "resolution_phi": 2 * np.pi / 4096},
}  # fmt: skip
STUDY = """\
[simulation]
duration = 5.0
[sensors]
noise_psi = 1e-3
[montecarlo]
runs = 4
seed = 3
uncertainty = 0.05
after = 3.0
initial_spread = { psi = 0.1, phi = 0.2 }
[montecarlo.uncertainty_per_parameter]
k_um = 0.2
"""


def _run(**kwargs):
    kwargs = {"runs": 6, "seed": 11, "uncertainty": 0.1, "initial_spread": 0.2,
              "after": AFTER, "progress": False} | kwargs  # fmt: skip
    return run_montecarlo(kwargs.pop("config", NOISY), **kwargs)


def _main(argv, monkeypatch) -> int:
    """``twinrotor ARGV`` with the montecarlo subcommand wired in (if it is not yet)."""
    if hasattr(cli, "_commands"):
        base = cli._commands()
        if add_parser not in base:
            monkeypatch.setattr(cli, "_commands", lambda: [*base, add_parser])
    elif add_parser not in cli.COMMANDS:
        monkeypatch.setattr(cli, "COMMANDS", [*cli.COMMANDS, add_parser])
    return cli.main(argv)


def test_same_seed_same_table_local_and_dask():
    distributed = pytest.importorskip("dask.distributed")
    local = _run(chunk_size=4)
    # per-run noise seeds are distinct, parameters are drawn, the table holds both
    assert local.table["noise_seed"].nunique() == 6
    assert (local.table["k_um"] != twinrotor.Parameters().k_um).all()
    assert list(local.table.columns[2:2 + len(PERTURBED_NAMES)]) == list(PERTURBED_NAMES)
    every = engine.record_every(local.config, 600)
    assert local.errors.shape == (6, local.config.n_steps // every + 1, 2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster:
        remote = _run(scheduler=cluster, chunk_size=2)
    assert remote.backend.startswith("dask")
    pd.testing.assert_frame_equal(local.table, remote.table, check_exact=True)
    np.testing.assert_array_equal(local.errors, remote.errors)
    # and the chunking changes nothing locally either
    pd.testing.assert_frame_equal(local.table, _run(chunk_size=5).table, check_exact=True)


def test_zero_spread_runs_equal_the_nominal_simulation():
    cfg = from_dict({"simulation": {"duration": DURATION, "settle_time": AFTER, "band": 0.02}})
    mc = run_montecarlo(cfg, runs=3, uncertainty=0.0, initial_spread=0.0, after=AFTER,
                        band=0.02, progress=False)
    nominal = twinrotor.simulate(cfg)
    for _, row in mc.table.iterrows():
        assert row["status"] == 0
        for name in METRICS:
            a, b = row[name], nominal.metrics[name]
            assert a == b or (np.isnan(a) and np.isnan(b)), name
    assert mc.table["in_band"].nunique() == 1
    e_psi = nominal["psi"] - nominal["psi_ref"]
    every = engine.record_every(cfg, 600)
    np.testing.assert_array_equal(mc.errors[1, :, 0], e_psi[::every].astype(np.float32))
    assert mc.summary["fraction_in_band"] in (0.0, 1.0)


def test_interrupt_leaves_finished_chunks(tmp_path):
    out = tmp_path / "mc"

    def stop(done: int) -> None:
        raise KeyboardInterrupt

    with pytest.raises(MonteCarloInterrupted) as info:
        _run(runs=4, chunk_size=2, out_dir=out, progress=stop)
    assert isinstance(info.value, KeyboardInterrupt)
    assert "after 2 of 4 runs" in str(info.value) and "part-*.parquet" in str(info.value)
    part = pd.read_parquet(out / "chunks" / "part-0000.parquet")
    assert list(part["run"]) == [0, 1]
    assert not (out / "chunks" / "part-0001.parquet").exists()
    assert (out / "config.toml").exists() and not (out / "runs.parquet").exists()


def test_cli_interrupt_during_a_chunk(tmp_path, monkeypatch, capsys):
    calls = []
    real = engine.run_chunk

    def run_chunk(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # Ctrl-C while the second chunk runs
        return real(*args, **kwargs)

    monkeypatch.setattr(engine, "run_chunk", run_chunk)
    out = tmp_path / "mc"
    code = _main(["montecarlo", "--runs", "4", "--chunk-size", "2", "--duration", "5",
                  "--after", "3", "--out", str(out), "--no-progress"], monkeypatch)
    assert code == INTERRUPTED
    err = capsys.readouterr().err
    assert "interrupted after 2 of 4 runs" in err and str(out / "chunks") in err
    assert len(pd.read_parquet(out / "chunks" / "part-0000.parquet")) == 2


def test_cli_study_file_and_outputs(tmp_path, monkeypatch, capsys):
    study = tmp_path / "study.toml"
    study.write_text(STUDY)
    out = tmp_path / "out"
    code = _main(["montecarlo", "--config", str(study), "--out", str(out), "--csv",
                  "--no-progress"], monkeypatch)
    assert code == 0
    printed = capsys.readouterr().out
    assert "4 runs of 5 s" in printed and "±5 % uniform" in printed
    for name in ("runs.parquet", "runs.csv", "summary.json", "summary.txt", "envelope.parquet",
                 "config.toml", "mc_envelope.png", "mc_histograms.png"):
        assert (out / name).exists(), name
    assert not (out / "chunks").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 4 and summary["settings"]["seed"] == 3
    assert set(summary["quantiles"]["e_max_after"]) == {"q05", "median", "q95", "max"}
    table = pd.read_parquet(out / "runs.parquet")
    k = table["k_um"] / twinrotor.Parameters().k_um - 1
    assert (k.abs() < 0.2).all() and (k.abs() > 0.05).any()  # the per-parameter spread
    assert (table["x0_psi"].abs() <= 0.1).all() and (table["x0_dpsi"] == 0).all()
    # the written config.toml repeats the study
    cfg, table_mc = load_study(out / "config.toml")
    again = run_montecarlo(out / "config.toml", progress=False)
    pd.testing.assert_frame_equal(again.table, table, check_exact=True)
    assert resolve_settings(table_mc).seed == 3 and cfg.options.noise_psi == 1e-3
    # a non-empty --out is refused
    assert _main(["montecarlo", "--config", str(study), "--out", str(out)], monkeypatch) == 2
    assert "exists and is not empty" in capsys.readouterr().err


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"runs": 0}, "runs must be an integer >= 1"),
    ({"runs": 2, "uncertainty": -0.1}, "uncertainty must be finite, >= 0"),
    ({"runs": 2, "uncertainty": 1.0}, "uniform"),
    ({"runs": 2, "per_parameter": {"g": 0.1}}, "never perturbed"),
    ({"runs": 2, "per_parameter": {"k_xx": 0.1}}, "unknown parameter"),
    ({"runs": 2, "initial_spread": {"theta": 0.1}}, "unknown state"),
    ({"runs": 2, "distribution": "cauchy"}, "distribution must be one of"),
    ({"runs": 2, "after": 10.0}, "must be shorter than the duration"),
    ({}, "number of runs is not given"),
])  # fmt: skip
def test_bad_input(kwargs, message):
    with pytest.raises(ValueError, match=message):
        run_montecarlo({"simulation": {"duration": DURATION}}, progress=False, **kwargs)


def test_bad_study_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[montecarlo]\nruns = 3\nspread = 0.1\n")
    with pytest.raises(ConfigError, match=r"bad.toml: unknown key 'spread' in \[montecarlo\]"):
        load_study(bad)
    bad.write_text("[montecarlo]\nruns = 3\nuncertainty = -1\n")
    with pytest.raises(ValueError, match=r"\[montecarlo\] uncertainty must be"):
        run_montecarlo(bad, progress=False)


def test_unreachable_scheduler_fails_fast(tmp_path, monkeypatch, capsys):
    with pytest.raises(SchedulerError, match="cannot reach the Dask scheduler"):
        run_montecarlo(runs=2, duration=DURATION, after=AFTER, scheduler="tcp://127.0.0.1:9",
                       progress=False, out_dir=tmp_path / "never")
    assert not (tmp_path / "never").exists()  # nothing written before connecting
    argv = ["montecarlo", "--runs", "2", "--duration", "5", "--after", "3",
            "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "o")]
    assert _main(argv, monkeypatch) == 2
    err = capsys.readouterr().err
    assert "twinrotor: error: cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'" in err
    assert _main(["montecarlo", "--runs", "0"], monkeypatch) == 2
    assert "runs must be an integer >= 1" in capsys.readouterr().err
    assert _main(["montecarlo", "--runs", "3", "--uncertainty", "-0.5"], monkeypatch) == 2
    assert "uncertainty must be finite, >= 0" in capsys.readouterr().err


@pytest.mark.parametrize("path", sorted(Path(__file__).resolve().parents[1].glob(
    "configs/montecarlo-*.toml")), ids=lambda p: p.name)
def test_study_configs_load(path):
    cfg, table = load_study(path)
    settings = resolve_settings(table)
    assert settings.runs >= 100 and settings.after < cfg.duration


def test_the_figures_leave_the_callers_matplotlib_backend_alone(tmp_path):
    """A notebook's inline backend must survive writing a study's figures."""
    import matplotlib
    from PIL import Image

    from twinrotor.montecarlo import write_outputs

    previous = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        written = write_outputs(_run(runs=2), tmp_path, plots=True)
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use(previous)
    for name in ("mc_envelope.png", "mc_histograms.png"):
        assert tmp_path / name in written
        assert Image.open(tmp_path / name).size == {"mc_envelope.png": (1320, 720),
                                                    "mc_histograms.png": (1440, 720)}[name]


class _Lines:
    """The lines of a child's stream as they come, read by a thread of their own."""

    def __init__(self, stream) -> None:
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        self.thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self.thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            self.lines.put(line)
        self.lines.put("")  # end of stream

    def first_with(self, text: str, timeout: float = 240.0) -> str:
        """The first line holding ``text`` (a cold kernel cache first prints a notice),
        or "" at the end of the stream or after ``timeout`` s."""
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            self.seen.append(line)
            if text in line or not line:
                return line
        return ""

    def rest(self, timeout: float = 10.0) -> str:
        self.thread.join(timeout)
        while not self.lines.empty():
            self.seen.append(self.lines.get())
        return "".join(self.seen)


def test_sigterm_ends_a_cli_study_as_ctrl_c_does():
    from twinrotor.cli._common import terminate_as_interrupt

    seen = []

    def before(signum, frame):  # whatever was there: here, one that only takes note
        seen.append(signum)

    original = signal.signal(signal.SIGTERM, before)
    try:
        with pytest.raises(KeyboardInterrupt), terminate_as_interrupt():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler raises at once
        assert signal.getsignal(signal.SIGTERM) is before and not seen
    finally:
        signal.signal(signal.SIGTERM, original)


@pytest.mark.parametrize("signum", [signal.SIGINT])  # SIGTERM: the same, as Ctrl-C (above)
def test_a_signal_stops_a_study_inside_a_long_compiled_chunk(tmp_path, signum):
    # one chunk of 2 runs of 4e8 periods: minutes of compiled work, in which Ctrl-C must
    # be seen within a second (the chunk runs in a thread of its own)
    out = tmp_path / "mc"
    proc = start(["montecarlo", "--runs", "2", "--duration", "400000", "--no-plots",
                  "--no-progress", "--out", str(out)], tmp_path)
    try:
        stderr = _Lines(proc.stderr)
        line = stderr.first_with("runs of")  # the estimate, printed as the chunk starts
        assert "2 runs of 400000 s" in line, stderr.seen
        time.sleep(0.5)  # well inside the chunk
        proc.send_signal(signum)
        # a generous bound: the interpreter's exit may share a loaded machine
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = stderr.rest()
    assert proc.returncode == INTERRUPTED, err
    assert err.strip().splitlines()[-1] == (
        f"twinrotor: Monte Carlo interrupted after 0 of 2 runs; no chunk had finished; "
        f"{out / 'chunks'}/ holds no results; finish it with --resume --out {out}")
    assert (out / "config.toml").exists()  # the study resumes from there


# -- each run against its own simulate run; the table's verdicts against their definitions --
SHORT = {**NOISY, "simulation": {"duration": 1.0}}  # 1 s: enough for the noise to act


def replace(obj, **changes):
    """``dataclasses.replace``."""
    import dataclasses

    return dataclasses.replace(obj, **changes)


def _alone(mc, i: int) -> twinrotor.Result:
    """Run i of ``mc`` made alone by ``simulate``: its drawn plant (the table's perturbed
    parameters over the nominal set), its start and its noise seed (the study's settled
    metrics start at its ``after``, in its ``band``)."""
    from twinrotor._checks import STATE_NAMES

    row = mc.table.iloc[i]
    plant = mc.config.params.with_overrides(**{n: float(row[n]) for n in PERTURBED_NAMES})
    start = tuple(float(row[f"x0_{s}"]) for s in STATE_NAMES)
    options = replace(mc.config.options, seed=int(row["noise_seed"]),
                      settle_time=mc.settings.after, band=mc.settings.band)
    return twinrotor.simulate(replace(mc.config, params=plant, initial_state=start,
                                      options=options))


@pytest.fixture(scope="module")
def short_study():
    return run_montecarlo(SHORT, runs=3, seed=5, uncertainty=0.1, initial_spread=0.1,
                          after=0.5, progress=False)


def test_each_run_is_the_simulate_run_of_its_plant_start_and_noise_seed(short_study):
    mc = short_study
    every = engine.record_every(mc.config, 600)
    for i in range(3):
        alone = _alone(mc, i)
        for name in METRICS:
            a, b = mc.table[name].iloc[i], alone.metrics[name]
            assert a == b or (np.isnan(a) and np.isnan(b)), (i, name)
        e = np.stack([alone["psi"] - alone["psi_ref"], alone["phi"] - alone["phi_ref"]], axis=1)
        np.testing.assert_array_equal(mc.errors[i], e[::every].astype(np.float32))


def test_runs_of_one_plant_differ_by_their_noise_seeds_alone():
    # no spread: every run is the nominal plant from the nominal start, and only the seeds
    # (distinct, spawned from the study's seed) tell them apart
    mc = run_montecarlo(SHORT, runs=3, seed=5, uncertainty=0.0, initial_spread=0.0, after=0.5,
                        progress=False)
    seeds = mc.table["noise_seed"].to_numpy()
    assert len(set(seeds)) == 3
    assert len({mc.errors[i].tobytes() for i in range(3)}) == 3
    quiet = twinrotor.simulate(replace(mc.config, options=replace(
        mc.config.options, noise_psi=0.0, noise_phi=0.0, noise_omega=0.0)))
    for i in range(3):
        alone = _alone(mc, i)
        assert alone.metrics["e_psi_rms"] == mc.table["e_psi_rms"].iloc[i]
        assert alone.metrics["e_psi_rms"] != quiet.metrics["e_psi_rms"]  # the noise acts


def _hand_built(settle_psi, settle_phi, status, band=0.01, after=0.5):
    """The table and summary of a study whose runs' settled errors are given."""
    from twinrotor.montecarlo.report import chunk_table, summarize
    from twinrotor.montecarlo.settings import MonteCarloSettings
    from twinrotor.simulation.layout import METRICS as NAMES

    cfg = from_dict({"simulation": {"duration": 1.0}})
    n = len(settle_psi)
    settings = MonteCarloSettings(runs=n, band=band, after=after)
    draws = engine.draw(cfg, settings)
    metrics = np.full((n, len(NAMES)), 0.5)
    metrics[:, NAMES.index("e_psi_max_settled")] = settle_psi
    metrics[:, NAMES.index("e_phi_max_settled")] = settle_phi
    out = engine.ChunkOutput(metrics, np.array(status, dtype=np.int64),
                             np.zeros((n, 2, 2), np.float32), 0.0)
    table = chunk_table(cfg, settings, draws, 0, out)
    return table, summarize(table, cfg, settings)


def test_in_band_worst_case_and_failure_time_follow_their_definitions():
    # in band: finished and both settled errors below the band; the worst case: the
    # largest of the two over the finished runs; failed_at: the failing step times dt
    psi = [0.001, 0.02, 0.001, 0.002, 0.0]
    phi = [0.002, 0.001, 0.03, 0.001, 0.0]
    status = [[0, 1000], [0, 1000], [0, 1000], [0, 1000], [3, 250]]
    table, summary = _hand_built(psi, phi, status)
    assert table["in_band"].tolist() == [True, False, False, True, False]
    assert summary["fraction_in_band"] == pytest.approx(2 / 5)
    assert summary["fraction_in_band_psi"] == pytest.approx(3 / 5)
    assert summary["fraction_in_band_phi"] == pytest.approx(3 / 5)
    assert summary["worst_case"]["run"] == 2
    assert summary["worst_case"]["e_max_after_rad"] == pytest.approx(0.03)
    assert np.isnan(table["failed_at"].iloc[:4]).all()
    assert table["failed_at"].iloc[4] == pytest.approx(250 * 1e-3)
    assert summary["failed_runs"] == [4]


def test_drawn_starts_stay_inside_each_axis_own_stops():
    # a start spread far wider than the stops: pitch clipped to the pitch stops, yaw to the
    # yaw stops (which are wider), so the yaw starts reach beyond the pitch stops
    from twinrotor.montecarlo.settings import MonteCarloSettings

    cfg = from_dict({"simulation": {"duration": 1.0}})
    p = cfg.params
    draws = engine.draw(cfg, MonteCarloSettings(runs=200, initial_spread={"psi": 5.0,
                                                                          "phi": 5.0}))
    x0 = draws.initial_states
    assert x0[:, 0].min() == p.psi_min and x0[:, 0].max() == p.psi_max
    assert x0[:, 1].min() == p.phi_min and x0[:, 1].max() == p.phi_max


def test_chunks_side_by_side_give_the_table_of_chunks_in_order(monkeypatch):
    used = []
    side_by_side = engine._side_by_side
    monkeypatch.setattr(engine, "_side_by_side",
                        lambda *a: used.append(a[1]) or side_by_side(*a))
    apart = _run(runs=8, chunk_size=2, threads=2)  # 4 chunks on 2 threads: side by side
    assert used == [[0, 1, 2, 3]]
    together = _run(runs=8, chunk_size=8)  # one chunk, on both threads
    assert len(used) == 1
    pd.testing.assert_frame_equal(apart.table, together.table, check_exact=True)
    np.testing.assert_array_equal(apart.errors, together.errors)


def test_side_by_side_hands_the_next_chunk_to_the_first_free_thread():
    def run(i: int) -> int:
        time.sleep(0.4 if i == 0 else 0.01)
        return i

    start = time.perf_counter()
    order = [i for i, _ in engine._side_by_side(run, [0, 1, 2, 3, 4, 5], 2)]
    # the five short chunks all ran on the other thread while the first one slept
    assert sorted(order) == [0, 1, 2, 3, 4, 5] and order[-1] == 0
    assert time.perf_counter() - start < 0.4 + 0.3


def test_side_by_side_raises_a_chunks_error_and_starts_no_new_chunk():
    started = []

    def run(i: int) -> int:
        started.append(i)
        if i == 1:
            raise ValueError("chunk 1 failed")
        time.sleep(0.05)
        return i

    with pytest.raises(ValueError, match="chunk 1 failed"):
        for _ in engine._side_by_side(run, list(range(20)), 2):
            pass
    time.sleep(0.2)  # the chunk then running ends; none starts after the failure
    assert sorted(started) == [0, 1]


def test_plants_that_cannot_rest_at_the_references_pitch_are_counted_apart():
    # a voltage limit just above what the nominal plant needs to hold the reference's
    # highest pitch after `after`: some of the drawn plants cannot rest there at all
    from twinrotor.trim import TrimError, trim

    config = from_dict({"simulation": {"duration": DURATION},
                        "model": {"parameters": {"u_max": 1.2}}})
    mc = _run(config=config, runs=12, seed=5, uncertainty=0.2)
    t = np.arange(AFTER, DURATION + 1e-9, 0.05)
    psi = mc.config.reference.evaluate(t)[:, 0]
    draws = engine.draw(mc.config, mc.settings)

    def rests(row) -> bool:  # the public trim, one plant at a time
        try:
            trim(psi.min(), 0.0, twinrotor.Parameters.from_vector(row))
            trim(psi.max(), 0.0, twinrotor.Parameters.from_vector(row))
        except TrimError:
            return False
        return True

    expected = np.array([rests(row) for row in draws.params])
    assert 0 < (~expected).sum() < 12  # the case this test is about
    np.testing.assert_array_equal(mc.table["rests"].to_numpy(), expected)
    s = mc.summary
    assert s["cannot_rest"] == (~expected).sum()
    misses = ~mc.table["in_band"].to_numpy()
    assert s["misses_that_cannot_rest"] == (misses & ~expected).sum()
    assert s["fraction_in_band_of_plants_that_rest"] == pytest.approx(
        (~misses[expected]).mean())


@pytest.mark.parametrize("horizon", [3.0, 0.0])
def test_the_estimate_says_when_the_predictive_stage_is_not_in_it(monkeypatch, horizon):
    # the probe times the first periods of the runs: the law alone, before the stage's
    # supervisor may hand over (from supervise_after on), so its figure leaves it out
    from twinrotor import montecarlo

    cfg = from_dict({"simulation": {"duration": 20.0},
                     "controller": {"kind": "cascade-robust",
                                    "predictive": {"horizon": horizon}}})
    settings = resolve_settings({"runs": 4, "after": 10.0})
    draws = engine.draw(cfg, settings)
    monkeypatch.setattr(engine, "probe", lambda *a, **k: 0.01)  # not what is tested here
    lines: list[str] = []
    montecarlo._announce(cfg, draws, 100, 2, [(0, 2), (2, 4)], [0, 1], True, False,
                         lines.append)
    assert "on this machine" in lines[0]
    assert ("predictive stage's re-plans" in lines[0]) == (horizon > 0)
