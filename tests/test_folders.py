"""Output folders never lose a user's files: real files, real
processes, real signals."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from processes import start, wait_for
from twinrotor.folders import MANIFEST, MARKER, clean_stale, read_manifest

QUICK = ["simulate", "--duration", "1", "--no-plots"]
# a run that is still going when a signal arrives: about 10 s of compiled loop on 2 cores
LONG = ["simulate", "--duration", "30000", "--every", "1000", "--no-plots"]


def cli(args, cwd, *, env=None, umask=None, timeout=300) -> subprocess.CompletedProcess:
    def pre():
        if umask is not None:
            os.umask(umask)

    return subprocess.run([sys.executable, "-m", "twinrotor", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout,
                          env=env, preexec_fn=pre)  # fmt: skip


def staging(parent: Path) -> list[Path]:
    return sorted(parent.glob(".twinrotor-tmp-*"))


def one_line_error(proc) -> str:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("twinrotor: error:"), proc.stderr
    return lines[0]


# --- 1. --overwrite never deletes what twinrotor did not write ----------------------------


@pytest.mark.parametrize("out", [".", "", "..", "HOME"])
@pytest.mark.parametrize("command", [QUICK, ["compare", "--no-plots"],
                                     ["montecarlo", "--runs", "2", "--no-plots"]])
def test_overwrite_refuses_cwd_parent_home(tmp_path, out, command):
    work = tmp_path / "home" / "work"
    work.mkdir(parents=True)
    (work / "keep.txt").write_text("hi")
    (tmp_path / "home" / "mine.txt").write_text("mine")
    env = os.environ | {"HOME": str(tmp_path / "home")}
    target = str(tmp_path / "home") if out == "HOME" else out
    proc = cli([*command, "--out", target, "--overwrite"], work, env=env)
    line = one_line_error(proc)
    assert "current directory" in line or "home directory" in line or "empty" in line
    assert sorted(p.name for p in work.iterdir()) == ["keep.txt"]
    assert (tmp_path / "home" / "mine.txt").read_text() == "mine"


def test_overwrite_replaces_only_a_folder_of_twinrotor_files(tmp_path):
    out = tmp_path / "run"
    assert cli([*QUICK, "--out", str(out)], tmp_path).returncode == 0
    first = read_manifest(out)
    assert set(first["files"]) == {p.name for p in out.iterdir()} - {MANIFEST}
    # a file of the user's own in it: --overwrite refuses and touches nothing
    (out / "notes.txt").write_text("my notes")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    line = one_line_error(cli([*QUICK, "--out", str(out), "--overwrite"], tmp_path))
    assert "notes.txt" in line
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # without it, --overwrite replaces the run
    (out / "notes.txt").unlink()
    assert cli([*QUICK, "--out", str(out), "--overwrite"], tmp_path).returncode == 0
    assert read_manifest(out)["run_id"] != first["run_id"]
    assert not staging(tmp_path)


def test_out_that_is_a_file_or_below_one(tmp_path):
    (tmp_path / "f").write_text("x")
    assert "not a folder" in one_line_error(cli([*QUICK, "--out", "f"], tmp_path))
    assert "is a file" in one_line_error(cli([*QUICK, "--out", "f/sub"], tmp_path))
    assert (tmp_path / "f").read_text() == "x"


# --- 2. concurrent runs: atomic move, refusal, unique default names ------------------------


def test_folder_that_appears_during_the_run_is_left_alone(tmp_path):
    out = tmp_path / "run"
    proc = start(["simulate", "--duration", "400", "--out", str(out)], tmp_path)
    assert wait_for(lambda: staging(tmp_path))
    out.mkdir()
    (out / "theirs.txt").write_text("someone else's")
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 2, err
    assert "appeared or changed during this run" in err
    assert [p.name for p in out.iterdir()] == ["theirs.txt"]
    kept = tmp_path / "run-2"
    assert (kept / "trajectory.parquet").exists() and read_manifest(kept) is not None


def test_two_runs_into_one_folder_one_wins_one_refuses(tmp_path):
    out = tmp_path / "run"
    procs = [start([*QUICK, "--out", str(out)], tmp_path) for _ in range(2)]
    codes = sorted(p.wait(timeout=300) for p in procs)
    assert codes == [0, 2], [p.stderr.read() for p in procs]
    assert read_manifest(out) is not None
    assert not staging(tmp_path)


def test_default_names_are_unique(tmp_path):
    procs = [start(QUICK, tmp_path) for _ in range(3)]
    assert [p.wait(timeout=300) for p in procs] == [0, 0, 0]
    folders = sorted((tmp_path / "twinrotor-out").iterdir())
    assert len(folders) == 3
    printed = {p.stdout.read().strip().splitlines()[-1] for p in procs}
    assert printed == {f"files written to {f.relative_to(tmp_path)}/" for f in folders}
    for folder in folders:
        assert (folder / "trajectory.parquet").exists()


# --- 3. SIGINT cleans up; SIGKILL leaves a staging folder a later run removes --------------


def test_sigint_leaves_nothing(tmp_path):
    out = tmp_path / "run"
    proc = start([*LONG, "--out", str(out)], tmp_path)
    assert wait_for(lambda: staging(tmp_path))
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert not out.exists() and not staging(tmp_path)


def test_sigkill_leftover_is_cleaned_after_the_grace_period_only(tmp_path):
    out = tmp_path / "run"
    proc = start([*LONG, "--out", str(out)], tmp_path)
    # the folder is made, then its marker written: a kill between the two leaves a folder
    # with no marker, which no later run touches (as the foreign one below)
    assert wait_for(lambda: any((p / MARKER).exists() for p in staging(tmp_path)))
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    [left] = staging(tmp_path)
    assert (left / MARKER).exists()
    foreign = tmp_path / ".twinrotor-tmp-not-ours"  # no marker: never touched
    foreign.mkdir()
    (foreign / "data").write_text("x")
    assert cli([*QUICK, "--out", str(tmp_path / "a")], tmp_path).returncode == 0
    assert left.exists()  # within the grace period: could be a live run elsewhere
    old = time.time() - 2 * 3600
    os.utime(left / MARKER, (old, old))
    os.utime(foreign, (old, old))
    assert cli([*QUICK, "--out", str(tmp_path / "b")], tmp_path).returncode == 0
    assert not left.exists()
    assert (foreign / "data").read_text() == "x"


def test_staging_of_a_live_process_is_kept_however_old(tmp_path):
    live = tmp_path / ".twinrotor-tmp-x-live"
    live.mkdir()
    import socket

    (live / MARKER).write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname()}))
    old = time.time() - 10 * 3600
    os.utime(live / MARKER, (old, old))
    assert clean_stale(tmp_path) == []
    assert live.exists()


# --- 4. an interrupted Monte Carlo study resumes to the uninterrupted result ---------------

MC = ["montecarlo", "--runs", "12", "--chunk-size", "2", "--duration", "3000", "--after", "5",
      "--seed", "4", "--threads", "1", "--no-plots", "--no-progress"]  # fmt: skip


def _study_files(folder: Path) -> dict:
    summary = json.loads((folder / "summary.json").read_text())
    for key in ("wall_time_s", "backend"):
        summary.get("run", {}).pop(key, None)
        summary.pop(key, None)
    return {"runs": pd.read_parquet(folder / "runs.parquet"),
            "envelope": pd.read_parquet(folder / "envelope.parquet"), "summary": summary}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mc") / "whole"
    proc = cli([*MC, "--out", str(folder)], folder.parent, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return _study_files(folder)


@pytest.mark.slow  # two Monte Carlo studies in processes, killed and resumed
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_montecarlo_resume_equals_an_uninterrupted_study(tmp_path, uninterrupted, sig):
    out = tmp_path / "study"
    proc = start([*MC, "--out", str(out)], tmp_path)
    assert wait_for(lambda: (out / "chunks" / "part-0000.parquet").exists())
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == (130 if sig == signal.SIGINT else -9), err
    if sig == signal.SIGINT:
        assert f"--resume --out {out}" in err
    parts = sorted((out / "chunks").glob("part-*.parquet"))
    assert 1 <= len(parts) < 6
    # plain rerun refuses; a different study refuses --resume; both leave the chunks
    assert "exists and is not empty" in one_line_error(cli([*MC, "--out", str(out)], tmp_path))
    other = [*MC[:-4], "--seed", "5", "--no-plots", "--no-progress"]
    assert "config differs" in one_line_error(cli([*other, "--out", str(out), "--resume"],
                                                  tmp_path))
    assert sorted((out / "chunks").glob("part-*.parquet")) == parts
    proc = cli([*MC, "--out", str(out), "--resume"], tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert f"resumed: {len(parts)} of 6 chunks were on disk" in proc.stdout
    resumed = _study_files(out)
    pd.testing.assert_frame_equal(resumed["runs"], uninterrupted["runs"], check_exact=True)
    pd.testing.assert_frame_equal(resumed["envelope"], uninterrupted["envelope"],
                                  check_exact=True)
    assert resumed["summary"] == uninterrupted["summary"]
    assert not (out / "chunks").exists()
    manifest = read_manifest(out)
    assert manifest["complete"]
    assert set(manifest["files"]) == {p.name for p in out.iterdir()} - {MANIFEST}
    assert "is complete" in one_line_error(cli([*MC, "--out", str(out), "--resume"],
                                               tmp_path))


# --- 5. folders respect the umask; --overwrite keeps the folder's mode ---------------------


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_folder_mode_follows_the_umask(tmp_path, umask):
    out = tmp_path / "run"
    assert cli([*QUICK, "--out", str(out)], tmp_path, umask=umask).returncode == 0
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~umask
    assert stat.S_IMODE((out / "metrics.json").stat().st_mode) == 0o666 & ~umask


def test_overwrite_keeps_the_mode_of_the_folder(tmp_path):
    out = tmp_path / "run"
    assert cli([*QUICK, "--out", str(out)], tmp_path).returncode == 0
    os.chmod(out, 0o750)
    assert cli([*QUICK, "--out", str(out), "--overwrite"], tmp_path).returncode == 0
    assert stat.S_IMODE(out.stat().st_mode) == 0o750
