"""cascade-robust's predictive stage beside a real-time loop (``rig.planner``): the loop
asks, a worker computes, the loop adopts after ``plan_latency``; the same code path as a
simulation with that latency, where the plan is computed in place."""

from __future__ import annotations

import time
from concurrent.futures import Future

import numpy as np
import pytest

import twinrotor as tr
from rig_peers import FakeClock
from twinrotor.config import ConfigError, from_dict
from twinrotor.rig import SimRig, planner, runner
from twinrotor.rig.runner import run
from twinrotor.rig.settings import rig_settings

DT = 0.001


def config(latency: float, duration: float = 10.0) -> dict:
    """A run whose supervisor hands over to the horizon at 8 s."""
    return {"simulation": {"duration": duration, "dt": DT},
            "estimator": {"kind": "kalman"},
            "sensors": {"resolution_psi": 2 * np.pi / 4096, "resolution_phi": 2 * np.pi / 4096},
            "controller": {"kind": "cascade-robust",
                           "predictive": {"horizon": 1.0, "supervise_after": 8.0,
                                          "switch_error": 1e-4, "saturation_hold": 0.0,
                                          "plan_latency": latency}}}  # fmt: skip


class RealTimeSim(SimRig):
    """The compiled plant, read as a real-time rig (the runner paces itself, on the fake
    clock), every measurement delivered."""

    lockstep = False


class SlowSim(RealTimeSim):
    """As RealTimeSim, with each command from the 7900th on costing 0.5 ms of wall time:
    the loop's wall time after the hand-over (8 s) then outlasts a plan's, whatever this
    machine's speed."""

    writes = 0

    def write(self, u_m: float, u_t: float) -> None:
        self.writes += 1
        if self.writes >= 7900:
            time.sleep(0.0005)
        super().write(u_m, u_t)


class AtOnce:
    """An executor that runs each job when it is submitted (the worker infinitely fast)."""

    def __init__(self, *args, **kwargs) -> None:
        self.jobs = 0

    def submit(self, fn, *args):
        self.jobs += 1
        done: Future = Future()
        done.set_result(fn(*args))
        return done

    def shutdown(self, **kwargs) -> None:
        pass


@pytest.fixture()
def fake_time(monkeypatch):
    monkeypatch.setattr(runner, "time", FakeClock())


def _rig_run(cfg_dict, tmp_path, rig=RealTimeSim):
    cfg = from_dict(cfg_dict)
    report = run(rig(cfg), cfg, rig_settings({}, cfg.params, DT), tmp_path / "out")
    log = np.genfromtxt(tmp_path / "out" / "trajectory.csv", delimiter=",", names=True)
    return report, log


@pytest.mark.parametrize("latency", [0.001, 0.02])
def test_the_plans_computed_beside_the_loop_are_the_simulations(tmp_path, fake_time,
                                                                monkeypatch, latency):
    """With a worker that is never late, the rig's commands equal simulate's with the same
    plan_latency to rounding: the request, the hold and the adoption are the law's own."""
    monkeypatch.setattr(planner, "ThreadPoolExecutor", AtOnce)
    report, log = _rig_run(config(latency), tmp_path)
    sim = tr.simulate(config(latency))
    assert report["predictive"]["plans"] > 20 and report["predictive"]["plans_late"] == 0
    np.testing.assert_allclose(log["u_m"], sim["u_m"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(log["u_t"], sim["u_t"], rtol=0, atol=1e-12)
    at_once = tr.simulate(config(0.0))  # the latency changes the run: the path is taken
    assert np.max(np.abs(at_once["u_m"] - sim["u_m"])) > 1e-3


def test_a_real_worker_never_holds_the_loop(tmp_path, fake_time, monkeypatch):
    """The worker is a real thread, made to take at least 50 ms of wall time a plan (a plan
    alone takes about 10 ms, and a busy machine can let the worker finish one while the
    loop waits for the CPU); the loop, on a clock where a period costs nothing (but
    ``SlowSim``'s wall time, so that the periods after the hand-over outlast a plan on a
    fast machine too), goes on and adopts each plan when it has arrived, late: counted."""
    compute = planner.Planner._compute

    def slow_compute(self, state):
        time.sleep(0.05)
        return compute(self, state)

    monkeypatch.setattr(planner.Planner, "_compute", slow_compute)
    report, log = _rig_run(config(0.001, duration=8.5), tmp_path, SlowSim)
    pred = report["predictive"]
    assert report["reason"] == "completed" and pred["plans"] >= 1
    assert pred["plans_late"] == pred["plans"] and pred["plan_time_max_s"] > 0.0
    assert np.all(np.isfinite(log["u_m"]))


def test_simulation_with_a_plan_latency_holds_the_last_plan_meanwhile():
    """A deferred re-plan at the start of a segment is adopted plan_latency later: until
    then the voltages are the last plan's for that segment, after it the new plan's."""
    latency = 0.02
    r = tr.simulate(config(latency))
    u = np.column_stack([r["u_m"], r["u_t"]])
    # the voltage changes only at a segment's start or plan_latency after it
    segment = round(0.05 / DT)
    steps = np.flatnonzero(np.any(np.diff(u[8000:], axis=0) != 0.0, axis=1)) + 8001
    handed = steps[steps > 8000]
    # the first change is the first plan's adoption, plan_latency after the takeover
    phase = (handed - handed[0] + round(latency / DT)) % segment
    assert set(np.unique(phase)) == {0, round(latency / DT)}


def test_a_plan_latency_of_a_segment_or_more_is_refused_by_name():
    with pytest.raises(ConfigError, match="plan_latency"):
        from_dict(config(0.05))
