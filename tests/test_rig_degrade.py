"""Real time that degrades gracefully: periods without a new measurement are bridged
(the controller runs on the newest measurement again) and counted; the stop is a
wall-clock bound ([rig] lost_after), not a number of periods; lock-step reports no
real-time figures.

The runner runs on a fake clock (``rig_peers.FakeClock``) against the compiled plant in
process, with measurements withheld on chosen periods, so that every figure is exact.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from rig_peers import FakeClock
from twinrotor.config import ConfigError, from_dict
from twinrotor.rig import SimRig, runner
from twinrotor.rig.runner import RunStopped, run
from twinrotor.rig.settings import rig_settings

DT = 0.001
CONFIG = {"simulation": {"duration": 2.0, "dt": DT, "substeps": 1},
          "sensors": {"resolution_psi": 2 * np.pi / 4096, "resolution_phi": 2 * np.pi / 4096},
          "estimator": {"kind": "kalman"}}  # fmt: skip


class LossyRig(SimRig):
    """The compiled plant, read in real time: no new measurement in the periods of
    ``silent`` (the plant still advances under each command)."""

    lockstep = False

    def __init__(self, cfg, silent) -> None:
        super().__init__(cfg)
        self.silent = set(silent)
        self.period = -1  # the first read is the loop's start, period 0
        self.true: list[np.ndarray] = []  # the plant's angles at each period

    def read(self):
        self.period += 1
        self.true.append(self.plant.x[:2].copy())
        return None if self.period in self.silent else super().read()


@pytest.fixture()
def law_inputs(monkeypatch):
    """Every call of the compiled controller on the fake clock: (k, psi, phi, the rates
    it estimated)."""
    monkeypatch.setattr(runner, "time", FakeClock())
    calls = []
    law = runner.control_from_measurement

    def spy(k, psi, phi, omega_m, omega_t, controller, reference, dt, opts, scratch):
        out = law(k, psi, phi, omega_m, omega_t, controller, reference, dt, opts, scratch)
        xm = scratch[runner.SCRATCH_MEASURED]
        calls.append((k, psi, phi, float(xm[2]), float(xm[3])))
        return out

    monkeypatch.setattr(runner, "control_from_measurement", spy)
    return calls


def _run(tmp_path, silent, table=None):
    cfg = from_dict(CONFIG)
    rig = LossyRig(cfg, silent)
    return run(rig, cfg, rig_settings(table or {}, cfg.params, DT), tmp_path / "out")


def test_a_period_without_a_measurement_is_bridged_and_counted(tmp_path, law_inputs):
    silent = {*range(100, 2000, 3), *range(500, 540)}  # one in three, and a 40 ms gap
    report = _run(tmp_path, silent)
    assert report["reason"] == "completed" and report["mode"] == "real-time"
    calls = {k: c for k, *c in law_inputs}
    log = np.genfromtxt(tmp_path / "out" / "trajectory.csv", delimiter=",", names=True)
    fresh = 0
    for k in range(1, 2001):
        assert log["bridged"][k] == float(k in silent), k
        if k not in silent:
            fresh = k
        # the law runs on the newest measurement: a bridged period on the last one again
        assert tuple(calls[k][:2]) == (log["psi"][fresh], log["phi"][fresh]), k
        assert log["meas_seq"][k] == log["meas_seq"][fresh]
    assert len(set(log["meas_seq"])) == 2001 - len(silent)
    assert report["bridged_periods"] == len(silent)
    longest = max(len(range(k, next(j for j in range(k, 2002) if j not in silent)))
                  for k in silent)
    assert longest == 41  # 499 (one in three) to 539
    assert report["max_consecutive_bridged"] == longest
    assert report["longest_gap_s"] == pytest.approx((longest + 1) * DT)
    assert json.loads((tmp_path / "out" / "timing.json").read_text()) == report


@pytest.mark.slow
def test_bridged_periods_track_as_the_full_stream_does(tmp_path, law_inputs):
    """The paper scenario, 15 s at 1 kHz, 9 measurements in 10 withheld: the plant's
    settled errors (after 10 s) within 10 % of those with every measurement (measured:
    +4 % and -12 %; advancing the angles by the estimated rates instead: +97 % on the
    pitch, ``studies/bridging.py``)."""
    errors = []
    for silent in (set(), {k for k in range(1, 15001) if k % 10}):
        cfg = from_dict(CONFIG).replace(duration=15.0)
        rig = LossyRig(cfg, silent)
        out = tmp_path / f"out{len(silent)}"
        run(rig, cfg, rig_settings({}, cfg.params, DT), out)
        log = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
        true, late = np.array(rig.true), log["t"] >= 10.0
        errors.append([np.max(np.abs(true[late, i] - log[f"{a}_ref"][late]))
                       for i, a in enumerate(("psi", "phi"))])
    full, lossy = np.array(errors)
    assert np.all(lossy <= 1.1 * full), errors


def test_the_rig_is_lost_after_lost_after_of_wall_time_whatever_the_rate(tmp_path,
                                                                          law_inputs):
    with pytest.raises(RunStopped, match=r"no measurement for 21 ms \(\[rig\] lost_after "
                                         r"= 20 ms\) at t = 0\.320 s"):
        _run(tmp_path, range(300, 2000), {"lost_after": 0.02})
    report = json.loads((tmp_path / "out" / "timing.json").read_text())
    assert "rig lost" in report["reason"] and report["bridged_periods"] == 20


def test_lock_step_reports_no_real_time_figures(tmp_path):
    cfg = from_dict(CONFIG).replace(duration=0.05)
    report = run(SimRig(cfg), cfg, rig_settings({}, cfg.params, DT), tmp_path / "out")
    assert report["mode"] == "lock-step" and report["periods"] == 51
    assert not [key for key in report if "jitter" in key or "overrun" in key
                or "bridged" in key]


def test_the_old_period_counts_are_read_as_wall_times_with_a_warning():
    params = from_dict(CONFIG).params
    with pytest.warns(FutureWarning, match="lost_after = 0.01"):
        assert rig_settings({"lost_periods": 10}, params, DT).lost_after == 0.01
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert rig_settings({}, params, DT).watchdog_after == 0.05


@pytest.mark.parametrize("table", [{"lost_after": 0.0015}, {"watchdog_after": 0.001},
                                   {"lost_periods": 0}])
def test_a_bound_shorter_than_two_periods_is_refused_by_name(table):
    with pytest.raises(ConfigError, match=next(iter(table))):
        rig_settings(table, from_dict(CONFIG).params, DT)
