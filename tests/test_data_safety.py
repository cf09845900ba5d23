"""No command destroys data: live locks honoured, manifests confined to their folder,
inputs never removed, nothing removed before a first result, rig logs and twin records on
disk as they are written. Real files, real processes (a lock's holder is a ``sleep``
child), every wait bounded."""

from __future__ import annotations

import io
import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from processes import wait_for
from twinrotor.cli import main
from twinrotor.config import load_config
from twinrotor.folders import (
    LOCK,
    FolderError,
    atomic_folder,
    check_out_folder,
    lock_holder,
    read_manifest,
    remove_own,
    write_manifest,
)
from twinrotor.rig import SimRig
from twinrotor.rig.base import Rig
from twinrotor.rig.log import Histogram, TimingStats
from twinrotor.rig.protocol import MEASUREMENT, Measurement, pack_command
from twinrotor.rig.runner import COLUMNS, RunStopped, run
from twinrotor.rig.settings import rig_settings
from twinrotor.rig.twin import open_record

RUN_CONFIG = """
[simulation]
duration = 3.0
dt = 0.01
substeps = 10
[estimator]
kind = "kalman"
"""


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder`` (relative name: bytes)."""
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("twinrotor: error:"), err
    return err[0]


def siblings(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.parent.iterdir() if p.name.startswith(".twinrotor-tmp"))


def own_folder(folder: Path, command: str = "montecarlo", files: dict | None = None) -> Path:
    """A folder twinrotor wrote: ``files`` (name: text) and their manifest."""
    files = files or {"config.toml": "[simulation]\n", "chunks/part-0000.parquet": "data"}
    for name, text in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(text)
    write_manifest(folder, command, complete=False)
    return folder


def hold_lock(folder: Path, pid: int) -> None:
    (folder / LOCK).write_text(json.dumps({"pid": pid, "host": socket.gethostname()}))


@pytest.fixture()
def live_pid():
    """The pid of a live process (a ``sleep``), killed after the test."""
    proc = subprocess.Popen(["sleep", "120"])
    yield proc.pid
    proc.kill()
    proc.wait(10)


@pytest.fixture()
def dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait(10)
    return proc.pid


def cli(args, cwd=None, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "twinrotor", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def run_config(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cfg") / "rig.toml"
    path.write_text(RUN_CONFIG)
    return path


# --- a live lock is never broken -----------------------------------------------------------

COMMANDS = {
    "simulate": ["simulate", "--duration", "0.01", "--no-plots"],
    "compare": ["compare", "--no-plots", "--no-progress", "--controllers", "pid"],
    "montecarlo": ["montecarlo", "--runs", "2", "--duration", "1", "--after", "0.5",
                   "--no-plots", "--no-progress"],
    "experiment": ["experiment", "rotors"],
    "run": ["run", "--rig", "sim", "--duration", "0.01"],
}


@pytest.mark.parametrize("command", COMMANDS)
def test_overwrite_never_breaks_a_live_lock(tmp_path, live_pid, capsys, command):
    study = own_folder(tmp_path / "S")
    hold_lock(study, live_pid)  # a study being written (montecarlo holds this lock)
    before = snapshot(study)
    assert main([*COMMANDS[command], "--out", str(study), "--overwrite"]) == 2
    assert f"another twinrotor run (pid {live_pid}) is writing into" in one_line(capsys)
    assert snapshot(study) == before and siblings(study) == []


def test_identify_never_breaks_a_live_lock(tmp_path, live_pid, capsys):
    study = own_folder(tmp_path / "S")
    hold_lock(study, live_pid)
    before = snapshot(study)
    assert main(["identify", "--data", str(study / "config.toml"), "--out", str(study),
                 "--overwrite"]) == 2
    assert "another twinrotor run" in one_line(capsys)
    assert snapshot(study) == before


def test_a_lock_taken_during_a_staged_run_refuses_its_move(tmp_path, live_pid):
    study = own_folder(tmp_path / "S")
    with (pytest.raises(FolderError, match="appeared or changed"),
          atomic_folder(study, command="simulate", overwrite=True) as stage):
        (stage.tmp / "metrics.json").write_text("{}")
        hold_lock(study, live_pid)  # e.g. montecarlo --resume started meanwhile
    assert (study / "chunks" / "part-0000.parquet").read_text() == "data"
    assert (tmp_path / "S-2" / "metrics.json").exists()


def test_a_stale_lock_is_reported_with_how_to_clear_it(tmp_path, dead_pid, capsys):
    study = own_folder(tmp_path / "S")
    hold_lock(study, dead_pid)  # a study killed with kill -9
    before = snapshot(study)
    assert main([*COMMANDS["simulate"], "--out", str(study), "--overwrite"]) == 2
    line = one_line(capsys)
    assert f"pid {dead_pid}) that is no longer running" in line
    assert f"delete {str(study / LOCK)!r}" in line and "--resume" in line
    assert snapshot(study) == before
    # --resume is what finishes a killed study: it may take the lock over
    assert check_out_folder(study, resume=True)["command"] == "montecarlo"


@pytest.mark.parametrize("content", ["", "not json", "dead"])
def test_a_folder_holding_only_a_stale_lock_is_taken_over(tmp_path, dead_pid, capsys, content):
    folder = tmp_path / "F"
    folder.mkdir()
    if content == "dead":
        hold_lock(folder, dead_pid)
    else:
        (folder / LOCK).write_text(content)
    assert main([*COMMANDS["simulate"], "--out", str(folder), "--overwrite"]) == 0, \
        capsys.readouterr().err
    assert (folder / "trajectory.parquet").exists() and read_manifest(folder)["complete"]
    assert not (folder / LOCK).exists() and siblings(folder) == []


def test_a_folder_holding_only_a_live_lock_is_refused(tmp_path, live_pid, capsys):
    folder = tmp_path / "F"
    folder.mkdir()
    hold_lock(folder, live_pid)
    assert main([*COMMANDS["simulate"], "--out", str(folder)]) == 2
    assert "another twinrotor run" in one_line(capsys)
    assert [p.name for p in folder.iterdir()] == [LOCK] and siblings(folder) == []


# --- manifests name only what is inside their folder --------------------------------------


@pytest.mark.parametrize("kind", ["dotdot", "absolute", "symlink"])
def test_a_forged_manifest_is_refused_and_nothing_deleted(tmp_path, capsys, kind):
    victims = tmp_path / "victims"
    victims.mkdir()
    victim = victims / "victim.txt"
    victim.write_text("precious")
    forged = tmp_path / "a" / "forged"
    forged.mkdir(parents=True)
    (forged / "mine.txt").write_text("listed")
    entry = {"dotdot": "../../victims/victim.txt", "absolute": str(victim),
             "symlink": "link/victim.txt"}[kind]
    files = [entry, "mine.txt"]
    if kind == "symlink":
        (forged / "link").symlink_to(victims)
        files.append("link/")
    write_manifest(forged, "simulate", files=files)
    before = snapshot(forged)
    assert main([*COMMANDS["simulate"], "--out", str(forged), "--overwrite"]) == 2
    line = one_line(capsys)
    assert f"lists {entry!r}, which is not inside the folder" in line
    assert victim.read_text() == "precious"
    assert snapshot(forged) == before
    with pytest.raises(FolderError, match="not inside the folder"):
        remove_own(forged, read_manifest(forged))
    assert victim.read_text() == "precious" and (forged / "mine.txt").exists()


# --- --overwrite never removes what the command reads -------------------------------------


@pytest.fixture()
def experiment(tmp_path, capsys) -> Path:
    folder = tmp_path / "exp" / "rotors"
    assert main(["experiment", "rotors", "--out", str(folder)]) == 0
    capsys.readouterr()
    assert {"run.toml", "program.csv"} <= set(os.listdir(folder))
    return folder


@pytest.mark.parametrize("command", ["simulate", "montecarlo", "run"])
def test_overwrite_never_removes_the_config_it_reads(experiment, capsys, command):
    before = snapshot(experiment)
    args = {"simulate": ["simulate", "--no-plots"],
            "montecarlo": ["montecarlo", "--runs", "2", "--no-plots", "--no-progress"],
            "run": ["run", "--rig", "sim", "--duration", "0.01"]}[command]
    assert main([*args, "--config", str(experiment / "run.toml"), "--out", str(experiment),
                 "--overwrite"]) == 2
    line = one_line(capsys)
    assert "run.toml" in line and "which this command reads" in line
    assert snapshot(experiment) == before


def test_overwrite_never_removes_the_program_file_a_config_names(experiment, tmp_path,
                                                                  capsys):
    text = (experiment / "run.toml").read_text().replace(
        '"program.csv"', json.dumps(str(experiment / "program.csv")))
    assert str(experiment / "program.csv") in text
    (tmp_path / "elsewhere.toml").write_text(text)
    before = snapshot(experiment)
    assert main(["simulate", "--no-plots", "--config", str(tmp_path / "elsewhere.toml"),
                 "--out", str(experiment), "--overwrite"]) == 2
    line = one_line(capsys)
    assert "program.csv" in line and "which this command reads" in line
    assert snapshot(experiment) == before


def test_identify_never_removes_the_log_it_fits(tmp_path, capsys):
    logs = own_folder(tmp_path / "logs" / "rotors", "simulate",
                      {"trajectory.parquet": "log", "config.toml": "[simulation]\n"})
    before = snapshot(logs)
    assert main(["identify", "--data", str(logs / "trajectory.parquet"), "--out", str(logs),
                 "--overwrite"]) == 2
    line = one_line(capsys)  # refused before the fit (which would then replace the folder)
    assert "trajectory.parquet" in line and "which this command reads" in line
    assert snapshot(logs) == before


def test_compare_never_removes_the_config_it_reads(tmp_path, capsys):
    root = Path(__file__).resolve().parents[1]
    folder = own_folder(tmp_path / "cmp", "compare",
                        {"pid.toml": (root / "configs" / "pid.toml").read_text()})
    before = snapshot(folder)
    assert main(["compare", "--no-plots", "--no-progress", "--controllers", "pid", "--config",
                 str(folder / "pid.toml"), "--out", str(folder), "--overwrite"]) == 2
    line = one_line(capsys)
    assert "pid.toml" in line and "which this command reads" in line
    assert snapshot(folder) == before


# --- twinrotor run: locked, nothing removed before its first period, logged as it goes ------


class ScriptedRig(Rig):
    """A lock-step rig answering ``answers`` measurements (None: never), then silent;
    ``hold`` (an Event) pauses it at its 5th answer until set."""

    lockstep = True

    def __init__(self, answers: int | None, hold: threading.Event | None = None) -> None:
        self.answers, self.hold, self.k = answers, hold, 0

    def read(self) -> Measurement | None:
        if self.answers is None:
            return None
        if self.k >= self.answers:  # silent: the rig is lost after lost_periods of wall time
            time.sleep(0.005)
            return None
        if self.k == 5 and self.hold is not None:
            assert self.hold.wait(60)
        self.k += 1
        return Measurement(self.k, 0.01 * self.k, 0.0, 0.0, 0.0, 0.0)

    def write(self, u_m: float, u_t: float) -> None:
        pass


@pytest.fixture(scope="module")
def earlier_run(run_config, tmp_path_factory) -> Path:
    """The folder of a finished ``twinrotor run`` (SimRig, 3 s at 100 Hz)."""
    out = tmp_path_factory.mktemp("earlier") / "R"
    cfg = load_config(run_config)
    run(SimRig(cfg), cfg, rig_settings({}, cfg.params), out)
    return out


def test_a_run_whose_rig_never_answers_keeps_the_earlier_log(earlier_run, run_config):
    cfg = load_config(run_config)
    before = snapshot(earlier_run)
    with pytest.raises(RunStopped, match="no first measurement"):
        run(ScriptedRig(None), cfg, rig_settings({}, cfg.params), earlier_run, overwrite=True)
    assert snapshot(earlier_run) == before and siblings(earlier_run) == []


def test_run_with_no_rig_answering_keeps_the_earlier_log_cli(earlier_run, run_config):
    before = snapshot(earlier_run)
    done = cli(["run", "--rig", "udp://127.0.0.1:9", "--config", str(run_config),
                "--duration", "2", "--out", str(earlier_run), "--overwrite"])
    assert done.returncode != 0 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert snapshot(earlier_run) == before and siblings(earlier_run) == []


def test_a_run_that_has_a_first_period_replaces_the_earlier_one(tmp_path, run_config):
    out = tmp_path / "R"
    cfg = load_config(run_config)
    safety = rig_settings({}, cfg.params)
    run(SimRig(cfg), cfg, safety, out)
    with pytest.raises(RunStopped, match="rig lost"):
        run(ScriptedRig(3), cfg, safety, out, overwrite=True)
    log = pd.read_csv(out / "trajectory.csv")
    seq = list(log["meas_seq"])
    assert list(log.columns) == list(COLUMNS) and seq[:3] == [1, 2, 3] and set(seq[3:]) <= {3}
    manifest = read_manifest(out)
    assert not manifest["complete"] and "timing.json" in manifest["files"]
    assert "rig lost" in json.loads((out / "timing.json").read_text())["reason"]
    assert not (out / LOCK).exists() and siblings(out) == []


def test_a_second_run_into_a_folder_being_written_is_refused(tmp_path, run_config, capsys):
    out = tmp_path / "R"
    cfg = load_config(run_config)
    safety = rig_settings({}, cfg.params)
    hold = threading.Event()
    errors: list = []

    def first() -> None:
        try:
            run(ScriptedRig(1000, hold), cfg, safety, out)
        except BaseException as exc:  # reported below
            errors.append(exc)

    thread = threading.Thread(target=first)
    thread.start()
    try:
        assert wait_for(lambda: (out / "trajectory.csv").exists(), 60)
        second = cli(["run", "--rig", "sim", "--config", str(run_config), "--duration", "0.05",
                      "--out", str(out)])
        assert second.returncode == 2, second.stderr
        assert second.stderr.strip().splitlines() == [
            f"twinrotor: error: another twinrotor run (pid {os.getpid()}) is writing into "
            f"{str(out)!r}; nothing was changed: wait for it to end or choose another --out"]
        with pytest.raises(FolderError, match="another twinrotor run"):
            run(SimRig(cfg), cfg, safety, out, overwrite=True)
    finally:
        hold.set()
        thread.join(60)
    assert errors == []
    log = pd.read_csv(out / "trajectory.csv")
    assert len(log) == cfg.n_steps + 1 and log["meas_seq"].iloc[-1] == cfg.n_steps + 1
    assert read_manifest(out)["complete"]


def _one_shot_csv(rows: np.ndarray) -> bytes:
    """The log written at once, as ``twinrotor run`` wrote it before it streamed."""
    import pyarrow as pa
    import pyarrow.csv

    table = pa.table({name: rows[:, i] for i, name in enumerate(COLUMNS)})
    buf = io.BytesIO()
    buf.write((",".join(COLUMNS) + "\n").encode())
    pyarrow.csv.write_csv(table, buf, pyarrow.csv.WriteOptions(include_header=False))
    return buf.getvalue()


def test_the_streamed_log_equals_the_log_written_at_once(earlier_run, run_config):
    import pyarrow.csv

    data = (earlier_run / "trajectory.csv").read_bytes()
    table = pyarrow.csv.read_csv(earlier_run / "trajectory.csv")
    rows = np.column_stack([table[c].to_numpy().astype(float) for c in COLUMNS])
    cfg = load_config(run_config)
    assert rows.shape == (cfg.n_steps + 1, len(COLUMNS))  # 301 rows: blocks of 1, 100, ...
    assert data == _one_shot_csv(rows)
    np.testing.assert_array_equal(rows[:, 0], np.arange(cfg.n_steps + 1) * cfg.dt)
    # the report, block by block, against numpy over the whole log
    timing = json.loads((earlier_run / "timing.json").read_text())
    seq = rows[:, COLUMNS.index("meas_seq")]
    assert timing["periods"] == len(rows) and timing["mode"] == "lock-step"
    assert timing["measurements_lost"] == int(seq[-1] - seq[0] + 1) - len(np.unique(seq))
    assert math.isclose(timing["latency_p99_s"],
                        np.percentile(rows[:, COLUMNS.index("latency")], 99), rel_tol=2e-3)
    assert set(read_manifest(earlier_run)["files"]) == {"trajectory.csv", "config.toml",
                                                        "timing.json"}


def test_the_timing_histogram_gives_numpys_percentiles():
    rng = np.random.default_rng(3)
    values = np.concatenate((rng.lognormal(-9, 1.5, 50_000), np.zeros(10), [2.5]))
    hist = Histogram()
    for block in np.array_split(values, 7):
        hist.add(block)
    for q in (0, 1, 50, 99, 99.9, 100):
        assert math.isclose(hist.percentile(q), np.percentile(values, q), rel_tol=1e-3,
                            abs_tol=1e-12), q
    assert hist.max == values.max() and Histogram().percentile(99) == 0.0


def _vm_hwm_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return math.nan


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")
def test_a_killed_run_leaves_its_periods_so_far_in_bounded_memory(tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text(RUN_CONFIG.replace("duration = 3.0", "duration = 10000.0")
                   .replace("dt = 0.01", "dt = 0.001").replace("substeps = 10", "substeps = 1"))
    out = tmp_path / "R"
    proc = subprocess.Popen([sys.executable, "-m", "twinrotor", "run", "--rig", "sim",
                             "--config", str(cfg), "--duration", "10000", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        def lines() -> int:
            try:
                with open(out / "trajectory.csv", "rb") as fh:
                    return fh.read().count(b"\n")
            except OSError:
                return 0

        assert wait_for(lambda: lines() > 3000 or proc.poll() is not None, 120), proc.stderr
        peak = _vm_hwm_mb(proc.pid)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    log = pd.read_csv(out / "trajectory.csv")
    n = len(log)
    assert list(log.columns) == list(COLUMNS) and n >= 3000
    np.testing.assert_array_equal(log["t"].to_numpy(), np.arange(n) * 0.001)
    assert np.isfinite(log[["psi", "phi", "u_m", "u_t"]].to_numpy()).all()
    manifest = read_manifest(out)
    assert manifest["command"] == "run" and not manifest["complete"]
    assert load_config(out / "config.toml").duration == 10000.0
    # the whole log of 10,000,001 periods would be 1.76 GB of float64 on top of the process
    # (about 270 MB with the kernels, numpy and pyarrow loaded)
    print(f"peak RSS {peak:.0f} MB after {n} periods")
    assert peak < 800, peak
    # a later --overwrite is told how to release the folder, and keeps the log
    with pytest.raises(FolderError, match="no longer running"):
        check_out_folder(out, overwrite=True)


# --- twinrotor twin --record -----------------------------------------------------------------


def _twin(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "twinrotor", "twin", "--port", "0", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _first_line(proc: subprocess.Popen, timeout: float = 120) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    if not ready:
        proc.kill()
        pytest.fail("no output from the twin")
    return proc.stdout.readline()


@pytest.mark.parametrize("case", ["exists", "overwrite-a-users-file", "no-folder", "config"])
def test_twin_record_refuses_at_start(tmp_path, run_config, capsys, monkeypatch, case):
    import twinrotor.rig.twin

    target = {"exists": tmp_path / "mine.csv", "overwrite-a-users-file": tmp_path / "mine.csv",
              "no-folder": tmp_path / "nonexistent" / "x.csv", "config": run_config}[case]
    if case in ("exists", "overwrite-a-users-file"):
        target.write_text("t,x\n1,2\n")
    before = target.read_bytes() if target.exists() else None
    extra = ["--overwrite"] if case in ("overwrite-a-users-file", "config") else []

    def serve(*args, **kwargs):
        pytest.fail("the twin started instead of refusing its --record")

    monkeypatch.setattr(twinrotor.rig.twin, "serve", serve)
    assert main(["twin", "--port", "0", "--config", str(run_config), "--record", str(target),
                 *extra]) == 2
    assert str(target) in one_line(capsys)
    assert (target.read_bytes() if target.exists() else None) == before
    folder = target.parent if target.parent.exists() else tmp_path
    assert [p.name for p in folder.iterdir() if p.name.startswith(".tmp-")] == []


def test_twin_record_is_written_as_it_goes(tmp_path, run_config):
    record = tmp_path / "twin.csv"
    proc = _twin("--config", str(run_config), "--lockstep", "--record", str(record))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(10)
    try:
        port = int(_first_line(proc).split("udp://127.0.0.1:")[1].split()[0])
        for k in range(20):
            sock.sendto(pack_command(k, 0.5, -0.5), ("127.0.0.1", port))
            assert len(sock.recv(MEASUREMENT.size + 1)) == MEASUREMENT.size
        assert wait_for(lambda: record.exists() and record.read_text().count("\n") == 21, 10)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
        sock.close()
    rows = np.genfromtxt(record, delimiter=",", names=True)
    np.testing.assert_array_equal(rows["t"], np.arange(20) * 0.01)
    assert np.all(rows["u_m"] == 0.5) and np.all(rows["cmd_seq"] == np.arange(20))
    # --overwrite replaces a twin's record, but only once it has a first period: a twin
    # stopped before any keeps the earlier record
    before = record.read_bytes()
    idle = open_record(record, overwrite=True)
    idle.flush()  # what a lock-step twin does after a second without commands
    idle.close()
    assert record.read_bytes() == before
    replaced = open_record(record, overwrite=True)
    replaced.add(tuple(range(12)))
    assert record.read_text().splitlines()[1:] == [",".join(map(str, range(12)))]
    replaced.close()
    assert [p.name for p in tmp_path.iterdir()] == ["twin.csv"]


def test_a_record_being_written_is_not_replaced(tmp_path):
    path = tmp_path / "twin.csv"
    first = open_record(path)
    first.add(tuple(range(12)))  # on disk, in place
    with pytest.raises(FolderError, match="another twinrotor run is writing"):
        open_record(path, overwrite=True)
    first.add(tuple(range(1, 13)))
    first.close()
    assert path.read_text().count("\n") == 3
    open_record(path, overwrite=True).close()  # now it may be (and is kept: no period)
    assert path.read_text().count("\n") == 3


def test_the_timing_report_block_by_block_equals_numpy_over_the_whole_log():
    rng = np.random.default_rng(8)
    n = 5000
    rows = np.zeros((n, len(COLUMNS)))
    rows[:, COLUMNS.index("missed")] = rng.random(n) < 0.3
    rows[995:1012, COLUMNS.index("missed")] = 1.0  # the longest run, across three blocks
    rows[:, COLUMNS.index("latency")] = rng.lognormal(-8, 1, n)
    rows[:, COLUMNS.index("meas_seq")] = np.cumsum(rng.integers(0, 3, n)) + 100  # 2: one lost
    rows[:, COLUMNS.index("bridged")] = rng.random(n) < 0.2
    rows[2990:3030, COLUMNS.index("bridged")] = 1.0  # the longest gap, across two blocks
    stats = TimingStats(COLUMNS)
    for block in np.array_split(rows, [1, 7, 8, 1000, 1001, 3000]):
        stats.add(block, np.zeros(0))
    report = stats.report("completed", 0.001, {})

    def longest_run(flags) -> int:
        return max(len(run) for run in "".join("x" if f else " " for f in flags).split())

    missed = rows[:, COLUMNS.index("missed")] > 0
    bridged = rows[:, COLUMNS.index("bridged")] > 0
    seq = rows[:, COLUMNS.index("meas_seq")]
    assert report["overruns"] == missed.sum()
    assert report["max_consecutive_overruns"] == longest_run(missed)
    assert report["bridged_periods"] == bridged.sum()
    assert report["max_consecutive_bridged"] == longest_run(bridged) >= 40
    assert report["longest_gap_s"] == pytest.approx(0.001 * (longest_run(bridged) + 1))
    assert report["measurements_lost"] == int(seq[-1] - seq[0] + 1) - len(np.unique(seq)) > 0
    assert math.isclose(report["latency_p99_s"],
                        np.percentile(rows[:, COLUMNS.index("latency")], 99), rel_tol=1e-3)


# --- montecarlo --overwrite keeps the earlier study until a chunk is on disk ---------------

def _study(out: Path, config=None, **kw):
    from twinrotor.montecarlo import run_montecarlo

    kw.setdefault("progress", False)
    return run_montecarlo(config, runs=4, duration=0.5, after=0.2, chunk_size=2, plots=False,
                          out_dir=out, **kw)


def test_an_overwriting_study_stopped_before_its_first_chunk_puts_the_earlier_back(tmp_path):
    out = tmp_path / "S"
    _study(out, seed=1)
    before = snapshot(out)

    def stop(_line):
        assert not (out / "runs.parquet").exists()  # set aside while the study starts
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _study(out, seed=2, overwrite=True, announce=stop)
    assert snapshot(out) == before
    assert siblings(out) == []


def test_an_overwriting_study_holds_its_lock_and_drops_the_earlier_at_its_first_chunk(tmp_path):
    out = tmp_path / "S"
    _study(out, seed=1)
    seen = []

    def check(done):
        holder = lock_holder(out)
        seen.append((done, holder is not None and holder.ours,
                     (out / "runs.parquet").exists(), siblings(out)))

    result = _study(out, seed=2, overwrite=True, progress=check)
    assert seen == [(2, True, False, []), (4, True, False, [])]
    pd.testing.assert_frame_equal(pd.read_parquet(out / "runs.parquet"), result.table)
    assert read_manifest(out)["complete"] and not (out / LOCK).exists()


def test_the_api_never_removes_the_study_config_it_reads(tmp_path):
    out = tmp_path / "S"
    _study(out, seed=1)
    before = snapshot(out)
    with pytest.raises(FolderError, match="which this command reads"):
        _study(out, config=out / "config.toml", overwrite=True)
    assert snapshot(out) == before


def test_a_twin_killed_before_its_first_period_leaves_nothing_behind(tmp_path, run_config):
    record = tmp_path / "twin.csv"
    proc = _twin("--config", str(run_config), "--lockstep", "--record", str(record))
    try:
        _first_line(proc)  # serving: its hidden record file is open, locked, not published
        assert wait_for(lambda: len(list(tmp_path.iterdir())) == 1, 10)
        held = open_record(tmp_path / "twin.csv")  # a second record beside a live one
        assert len(list(tmp_path.glob(".tmp-twin.csv.*"))) == 2  # the live one is kept
        held.discard()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    assert len(list(tmp_path.glob(".tmp-twin.csv.*"))) == 1  # left by the killed twin
    later = open_record(record)  # the next record into that folder removes it
    later.add(tuple(range(12)))
    later.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["twin.csv"]
