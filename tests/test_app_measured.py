"""A measured log over the app's plots: read from what ``twinrotor run`` and ``simulate``
write, checked against the kernel's own metrics and against the file read by NumPy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import twinrotor as tr
from twinrotor.app.measured import MEASURED, read_measured
from twinrotor.config import from_dict
from twinrotor.rig import SimRig
from twinrotor.rig.runner import run
from twinrotor.rig.settings import rig_settings

pytest.importorskip("panel")

RIG = {"simulation": {"duration": 12.0, "dt": 0.01, "substeps": 10, "seed": 3},
       "sensors": {"resolution_psi": 2 * np.pi / 4096, "resolution_phi": 2 * np.pi / 4096},
       "estimator": {"kind": "kalman"}}  # fmt: skip


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """A ``twinrotor run`` folder (the in-process plant, lock-step) and its config."""
    cfg = from_dict(RIG)
    folder = tmp_path_factory.mktemp("measured") / "run"
    run(SimRig(cfg), cfg, rig_settings({}, cfg.params), folder)
    return folder, cfg


def test_a_run_folder_is_read_as_its_log_says(run_folder):
    folder, cfg = run_folder
    log = read_measured(folder)
    table = np.genfromtxt(folder / "trajectory.csv", delimiter=",", names=True)
    assert log.rows == table.size == cfg.n_steps + 1
    assert log.signals == MEASURED
    # 1201 rows: more than the 2001-point budget? no: shown as they are
    np.testing.assert_array_equal(log.curves["psi"], table["psi"])
    np.testing.assert_array_equal(log.curves["t_u_t"], table["t"])
    np.testing.assert_array_equal(log.curves["e_phi"], table["phi_ref"] - table["phi"])
    assert log.duration == pytest.approx(cfg.duration)


def test_the_logs_metrics_follow_their_definitions_and_the_run(run_folder):
    """From the file by hand (the definitions of ``twinrotor.metrics``: every row but the
    last, sums times dt), and against the compiled loop's online metrics of the same
    lock-step run (``simulate`` of its config): the log holds the encoder's angles, not
    the true ones, so these agree to the quantization (1.5 mrad steps), not exactly."""
    folder, cfg = run_folder
    log = read_measured(folder)
    rows = np.genfromtxt(folder / "trajectory.csv", delimiter=",", names=True)[:-1]
    assert log.metrics is not None
    e_psi = rows["psi_ref"] - rows["psi"]
    settled = np.abs(rows["phi_ref"] - rows["phi"])[rows["t"] >= 10.0]
    assert log.metrics["e_psi_rms"] == pytest.approx(np.sqrt(np.mean(e_psi**2)), rel=1e-12)
    assert log.metrics["e_phi_max_settled"] == pytest.approx(settled.max(), rel=1e-12)
    assert log.metrics["u_m_energy"] == pytest.approx(np.sum(rows["u_m"] ** 2) * cfg.dt,
                                                      rel=1e-12)  # fmt: skip
    sim = tr.simulate(cfg)
    for key in ("e_psi_rms", "e_phi_rms", "u_m_energy", "u_t_energy"):
        assert log.metrics[key] == pytest.approx(sim.metrics[key], rel=2e-3), key


def test_a_decimated_log_keeps_its_peaks(tmp_path):
    t = np.arange(100_001) * 1e-3
    psi = np.sin(t)
    psi[54_321] = 3.0  # one spike the plot must not lose
    (tmp_path / "log.csv").write_text("t,psi\n" + "\n".join(f"{a:.17g},{b:.17g}" for a, b in
                                                             zip(t, psi, strict=True)))
    log = read_measured(tmp_path / "log.csv")
    assert log.signals == ("psi",) and log.metrics is None
    assert len(log.curves["psi"]) <= 2001
    assert log.curves["psi"].max() == 3.0 and log.curves["psi"].min() == psi.min()


@pytest.mark.parametrize(("content", "message"), [
    (b"a,b\n0,1\n", "has no column 't'"),
    (b"t,x\n0,1\n1,2\n", "none of the plotted signals"),
    (b"t,psi\n0,1\n0,2\n", "t does not increase at row 2"),
    (b"t,psi\n0,a\n1,2\n", "column 'psi' is not numeric"),
    (b"t,psi\n0,1\n", "1 rows"),
    (b"PAR1 not really", "cannot be read as a table"),
])  # fmt: skip
def test_a_bad_log_is_one_line_naming_it(content, message):
    name = "mine.parquet" if content.startswith(b"PAR1") else "mine.csv"
    with pytest.raises(ValueError, match=message) as info:
        read_measured(content, name)
    assert name in str(info.value) and "\n" not in str(info.value)


def test_a_folder_without_a_log_and_a_missing_path_are_named(tmp_path):
    with pytest.raises(ValueError, match=r"holds no trajectory\.csv"):
        read_measured(tmp_path)
    with pytest.raises(ValueError, match="not found"):
        read_measured(tmp_path / "nothing.csv")


def test_the_page_lays_an_upload_over_its_plots_and_takes_it_away(run_folder):
    from twinrotor.app.page import TuningApp

    folder, _ = run_folder
    app = TuningApp()
    assert not app.plots.measured_lines[0].visible
    assert 'class="measured"' not in app.metrics.object
    app.upload.filename = "trajectory.csv"
    app.upload.value = (folder / "trajectory.csv").read_bytes()
    data = app.plots.measured.data
    np.testing.assert_array_equal(data["phi"], read_measured(folder).curves["phi"])
    assert all(line.visible for line in app.plots.measured_lines)
    assert 'class="measured"' in app.metrics.object
    assert "1201 rows" in app.log_status.object
    app.upload.filename, app.upload.value = "bad.csv", b"a\n1\n"
    assert "has no column" in app.log_status.object
    assert "unchanged" in app.log_status.object and app.measured is not None
    app.show_measured(None)
    assert not any(line.visible for line in app.plots.measured_lines)
    assert 'class="measured"' not in app.metrics.object


def test_the_app_command_reads_its_log_first(run_folder, monkeypatch, capsys, tmp_path):
    from twinrotor import app
    from twinrotor.app.measured import MeasuredLog
    from twinrotor.cli import main

    calls = []
    monkeypatch.setattr(app, "serve", lambda **kw: calls.append(kw))
    assert main(["app", "--no-browser", "--log", str(tmp_path / "none.csv")]) == 2
    err = capsys.readouterr().err
    assert "none.csv" in err and "not found" in err and len(err.strip().splitlines()) == 1
    assert calls == []  # nothing served
    folder, _ = run_folder
    assert main(["app", "--no-browser", "--log", str(folder)]) == 0
    assert isinstance(calls[0]["log"], MeasuredLog) and calls[0]["log"].rows == 1201
    assert "1201 rows" in capsys.readouterr().out


def test_a_log_over_the_size_limit_is_refused_by_name(run_folder, monkeypatch):
    from twinrotor.app import measured

    folder, _ = run_folder
    monkeypatch.setattr(measured, "MAX_LOG_BYTES", 1000)
    for source in (folder, (folder / "trajectory.csv").read_bytes()):
        with pytest.raises(ValueError, match="holds more than 0 MB: the app reads logs"):
            read_measured(source, None if isinstance(source, Path) else "big.csv")
    assert read_measured(b"t,psi\n0,1\n1,2\n", "small.csv").rows == 2
