"""The rig's sensors and the runner's checks: the estimator's noise model from ``[rig]``,
the encoder step measured from the readings, the rig's clock against dt, pinned axes,
an experiment's start.

Rigs: the twin on 127.0.0.1 in a thread (lock-step, every wait bounded), ``SimRig``, and
rigs whose readings are scripted here.
"""

from __future__ import annotations

import contextlib
import math
import threading

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from twinrotor.cli import main
from twinrotor.config import from_dict, load_config
from twinrotor.identify.experiments import EXPERIMENTS, experiment_config, write_experiment
from twinrotor.rig import Measurement, Rig, SimRig, UdpRig
from twinrotor.rig.checks import REALTIME_AFTER, MeasurementChecks, measurement_checks
from twinrotor.rig.runner import COLUMNS, RunLog, RunStopped, measured_only, run_loop
from twinrotor.rig.sensors import StepMeter, rig_sensors, simulated_rig_config
from twinrotor.rig.settings import rig_settings
from twinrotor.rig.twin import Twin, bind_socket
from twinrotor.simulation import layout as L

COUNTS = 4096
STEP = 2 * math.pi / COUNTS  # rad, the step of a 4096-count encoder


class KeptLog(RunLog):
    """The run's log with every row kept in memory (no writer): ``kept()`` reads it back."""

    def __init__(self, dt: float) -> None:
        super().__init__(None, dt, len(COLUMNS))
        self.blocks: list[np.ndarray] = []

    def hand_over(self) -> None:
        if self.fill:
            self.blocks.append(self.rows[:self.fill].copy())
        super().hand_over()

    def kept(self) -> np.ndarray:
        return np.vstack([*self.blocks, self.rows[:self.fill]])


def _loop(rig: Rig, cfg, table: dict | None = None, **kwargs) -> KeptLog:
    """``run_loop`` of ``cfg`` against ``rig``; the log (also when the run stopped)."""
    log = KeptLog(cfg.dt)
    with rig:
        run_loop(rig, cfg, rig_settings(table or {}, cfg.params), log, **kwargs)
    return log


class MemoryRecord:
    """What the twin applied, period by period, kept in memory (its ``--record`` rows)."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, ...]] = []

    def add(self, row: tuple[float, ...]) -> None:
        self.rows.append(row)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


class LockstepTwin:
    """The virtual rig of ``cfg`` on a free loopback port, served from a thread."""

    def __init__(self, cfg) -> None:
        self.sock = bind_socket("127.0.0.1", 0)
        self.record = MemoryRecord()
        self.twin = Twin(cfg, self.sock, lockstep=True, watchdog_after=0.005, record=self.record)
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        with contextlib.suppress(OSError):  # the socket closed: the test is over
            self.twin.serve_lockstep()

    def rig(self) -> UdpRig:
        return UdpRig("127.0.0.1", self.sock.getsockname()[1], lockstep=True, timeout=5.0)

    def close(self) -> None:
        self.sock.close()
        self.thread.join(5.0)


class Unknown(Rig):
    """A SimRig's plant behind the bare contract: the runner knows nothing of its sensors."""

    def __init__(self, cfg) -> None:
        self.inner = SimRig(cfg)

    def read(self):
        return self.inner.read()

    def write(self, u_m: float, u_t: float) -> None:
        self.inner.write(u_m, u_t)

    def stop(self) -> None:
        self.inner.stop()


# -- the acceptance run: a config holding only dt against a 4096-count twin ---------------

@pytest.fixture(scope="module")
def dt_only_run(tmp_path_factory):
    """12 s of the paper scenario at 100 Hz, the runner's run.toml holding only dt, against
    a lock-step twin whose own config quantizes both angles to 4096 counts."""
    path = tmp_path_factory.mktemp("dt-only") / "run.toml"
    path.write_text("[simulation]\ndt = 0.01\n")
    cfg = measured_only(load_config(path)).replace(duration=12.0)
    twin_cfg = from_dict({"simulation": {"dt": 0.01, "duration": 1000.0},
                          "sensors": {"resolution_psi": STEP, "resolution_phi": STEP}})
    server = LockstepTwin(twin_cfg)
    sensors = rig_sensors(cfg, rig_settings({}, cfg.params))
    try:
        log = _loop(server.rig(), cfg, sensors=sensors)
    finally:
        server.close()
    return log, np.array(server.record.rows), sensors


def test_a_dt_only_config_holds_a_4096_count_twin_within_10_mrad_after_10_s(dt_only_run):
    log, true, _ = dt_only_run
    rows = log.kept()
    assert log.n == 1201
    n = len(true)  # the twin's true state at t_k, k = 0 .. 1200, as it applied period k
    t, psi, phi = true[:, 0], true[:, 1], true[:, 2]
    np.testing.assert_allclose(rows[:n, L.COL_T], t, atol=1e-12)
    after = t >= 10.0
    e_psi = np.abs(psi - rows[:n, L.COL_REF])[after]
    e_phi = np.abs(phi - rows[:n, L.COL_REF + 1])[after]
    assert e_psi.max() < 0.01 and e_phi.max() < 0.01, (e_psi.max(), e_phi.max())


def test_the_step_measured_from_the_readings_is_the_twins_encoder(dt_only_run):
    _, _, sensors = dt_only_run
    for axis in sensors.axes:
        assert axis.source == "the readings"
        assert axis.meter.step == pytest.approx(STEP, rel=1e-9)
    assert "4096 counts/rev" in sensors.describe()


@pytest.mark.parametrize("counts, offset", [(4096, 0.0), (1000, 0.3), (360, -1.1)])
def test_step_meter_finds_the_step_of_any_encoder_lattice(counts, offset):
    step = 2 * math.pi / counts
    rng = np.random.default_rng(counts)
    angle = np.cumsum(rng.normal(0.0, 0.7 * step, 400))  # a wandering angle
    meter = StepMeter("psi")
    bound = []
    for y in offset + step * np.floor(angle / step + 0.5):
        assert meter.add(float(y)) is None
        bound.append(meter.step)
    assert meter.step == pytest.approx(step, rel=1e-9)
    seen = np.array([b for b in bound if b > 0])
    assert np.all(seen >= step * (1 - 1e-9))  # before: an upper bound, never below


def test_readings_off_any_lattice_are_refused_in_one_line():
    meter = StepMeter("phi")
    problems = [meter.add(float(y)) for y in np.random.default_rng(3).normal(0, 1e-3, 20)]
    problem = next(p for p in problems if p)
    assert "phi readings are not an encoder's" in problem and "encoder_counts_phi" in problem
    assert "\n" not in problem


def test_a_run_on_unknown_noisy_angles_stops_instead_of_differentiating_them():
    rig_cfg = from_dict({"simulation": {"dt": 0.01, "duration": 5.0, "seed": 2},
                         "sensors": {"noise_psi": 1e-3, "noise_phi": 1e-3}})
    cfg = measured_only(from_dict({"simulation": {"dt": 0.01, "duration": 5.0}}))
    with pytest.raises(RunStopped, match=r"readings are not an encoder's"):
        _loop(Unknown(rig_cfg), cfg)


def test_only_a_controller_that_reads_the_rates_waits_for_a_measured_step(tmp_path):
    tables, folder = _experiment("pitch-swing", tmp_path, 1.0)  # a voltage program
    del tables["sensors"]
    program = measured_only(from_dict(tables, base_dir=folder))
    pid = measured_only(from_dict(dict(tables, controller={"kind": "pid"})))
    safety = rig_settings({}, program.params)
    assert [a.meter for a in rig_sensors(program, safety).axes] == [None, None]
    psi, phi = rig_sensors(pid, safety).axes  # [model] lock = "phi": the yaw is pinned
    assert psi.meter is not None and phi.meter is None


# -- the declared sensors set the filter ------------------------------------------------

def _alpha_beta(y: np.ndarray, accel_std: float, meas_std: float, dt: float) -> np.ndarray:
    """The steady-state Kalman filter's rate estimate, gain from scipy's Riccati solver."""
    a = np.array([[1.0, dt], [0.0, 1.0]])
    g = np.array([[dt * dt / 2], [dt]])
    c = np.array([[1.0, 0.0]])
    prior = solve_discrete_are(a.T, c.T, accel_std**2 * g @ g.T, np.array([[meas_std**2]]))
    gain = (prior @ c.T / (c @ prior @ c.T + meas_std**2)).ravel()
    p, v, out = y[0], 0.0, [0.0]
    for yk in y[1:]:
        p, v = p + dt * v, v
        r = yk - p
        p, v = p + gain[0] * r, v + gain[1] * r
        out.append(v)
    return np.array(out)


def test_declared_encoder_counts_are_the_filters_noise_model():
    table = {"encoder_counts_psi": 4096, "encoder_counts_phi": 2000}
    cfg = measured_only(from_dict({"simulation": {"dt": 0.01, "duration": 3.0},
                                   "estimator": {"use_gamma": False}, "rig": table}))
    safety = rig_settings(table, cfg.params)
    opts = cfg.options.to_vector()
    rig_sensors(cfg, safety).set_noise(opts)
    closed = [2 * math.pi / n / math.sqrt(12) for n in (4096, 2000)]
    np.testing.assert_allclose(opts[[L.OPT_EST_MEAS_PSI, L.OPT_EST_MEAS_PHI]], closed,
                               rtol=1e-12)
    # end to end: the rates the controller saw are the Riccati filter on the readings
    rig = SimRig(simulated_rig_config(cfg, safety))
    rows = _loop(rig, cfg, table).kept()
    for i, std in enumerate(closed):
        y = rows[:, L.COL_STATE + i]
        counts = y / (2 * math.pi / (4096, 2000)[i])
        assert np.all(np.abs(counts - np.rint(counts)) < 1e-6)  # the rig's encoder readings
        rate = _alpha_beta(y, 1.0, std, cfg.dt)
        np.testing.assert_allclose(rows[:, L.COL_STATE + 2 + i], rate, rtol=0, atol=1e-9)


def test_tacho_scale_converts_what_the_rig_sends():
    cfg = measured_only(from_dict({"simulation": {"dt": 0.01, "duration": 1.0},
                                   "sensors": {"resolution_psi": STEP,
                                               "resolution_phi": STEP}}))
    plain = _loop(SimRig(cfg), cfg).kept()
    scaled = _loop(SimRig(cfg, tacho_scale=40.0), cfg, {"tacho_scale": 40.0}).kept()
    cols = [L.COL_STATE + 4, L.COL_STATE + 5, L.COL_U_M, L.COL_U_T]
    assert np.ptp(plain[:, L.COL_STATE + 4]) > 10.0  # the rotor did spin up
    np.testing.assert_allclose(scaled[:, cols], plain[:, cols], rtol=1e-9, atol=1e-9)


# -- the rig's clock against dt -----------------------------------------------------------

def test_a_rig_stepping_10_ms_under_a_1_ms_run_stops_at_its_first_answer():
    rig_cfg = from_dict({"simulation": {"dt": 0.01, "duration": 5.0}})
    cfg = measured_only(from_dict({"simulation": {"dt": 0.001, "duration": 5.0}}))
    log = KeptLog(cfg.dt)
    rig = Unknown(rig_cfg)
    with pytest.raises(RunStopped) as stop, rig:
        run_loop(rig, cfg, rig_settings({}, cfg.params), log)
    message = str(stop.value)
    assert "clock disagrees with dt = 0.001 s" in message and "steps 0.01 s" in message
    assert log.n == 1 and rig.inner.last_command == (0.0, 0.0)


def _stream(period: float, jitter: float, n: int) -> list[Measurement]:
    noise = np.random.default_rng(5).uniform(-jitter, jitter, n)
    return [Measurement(s, 100.0 + s * period + noise[s], 0.0, 0.0, 0.0, 0.0)
            for s in range(n)]


def test_real_time_clock_check_tolerates_jitter_not_another_period():
    ok = MeasurementChecks(dt=0.001, lockstep=False)
    stream = _stream(0.001, 0.0004, 200)  # each sample +-40 % of a period
    assert ok.first(stream[0]) is None
    assert all(ok.each(k, m) is None for k, m in enumerate(stream[1:], 1))
    wrong = MeasurementChecks(dt=0.001, lockstep=False)
    stream = _stream(0.002, 0.0, 200)
    wrong.first(stream[0])
    problems = [wrong.each(k, m) for k, m in enumerate(stream[1:], 1)]
    first = next(i for i, p in enumerate(problems, 1) if p)
    assert first == REALTIME_AFTER and "steps 0.002 s" in problems[first - 1]


# -- pinned axes and an experiment's start --------------------------------------------------

def _experiment(name: str, tmp_path, duration: float, dt: float | None = None):
    """The tables and folder of experiment ``name``, shortened (and at another period)."""
    folder = tmp_path / name
    folder.mkdir()
    write_experiment(name, folder)
    tables = experiment_config(EXPERIMENTS[name])
    tables["simulation"]["duration"] = duration
    if dt is not None:  # the program holds each row for its time, whatever the period
        tables["simulation"].update(dt=dt, substeps=round(dt / 1e-3))
    return tables, folder


def test_a_pinned_axis_that_moves_stops_the_run(tmp_path):
    tables, folder = _experiment("pitch-thrust", tmp_path, 2.0, dt=0.01)  # yaw moves at 1.2 s
    cfg = measured_only(from_dict(tables, base_dir=folder))  # says: yaw pinned
    unpinned = dict(tables, model=dict(tables["model"], lock="none"))
    rig = SimRig(from_dict(unpinned, base_dir=folder))  # whose yaw is free
    with pytest.raises(RunStopped, match=r"pinned axis moved: phi = -?0\.02\d* rad") as stop:
        _loop(rig, cfg)
    assert "lock_tolerance = 0.02 rad" in str(stop.value)
    assert rig.last_command == (0.0, 0.0)
    held = _loop(SimRig(cfg), cfg)  # the same run on a rig whose yaw is pinned
    assert held.n == cfg.n_steps + 1


def test_an_experiment_that_does_not_start_at_its_initial_angles_is_refused(tmp_path):
    tables, folder = _experiment("pitch-swing", tmp_path, 0.5)  # starts at psi = -0.25
    cfg = measured_only(from_dict(tables, base_dir=folder))
    safety = rig_settings({}, cfg.params)
    lower = from_dict(dict(tables, initial={"psi": -0.5}), base_dir=folder)
    checks = measurement_checks(cfg, safety, lockstep=True, experiment=True)
    with pytest.raises(RunStopped, match=r"starts at psi = -0\.500\d rad, the experiment at "
                                         r"psi = -0\.2500 rad"):
        _loop(SimRig(lower), cfg, checks=checks)  # a beam held lower than it should be
    checks = measurement_checks(cfg, safety, lockstep=True, experiment=True)
    assert _loop(SimRig(cfg), cfg, checks=checks).n == cfg.n_steps + 1


def test_run_experiment_says_which_axis_to_pin_and_where_the_beam_starts(tmp_path, capsys):
    _, folder = _experiment("pitch-swing", tmp_path, 1.0)
    code = main(["run", "--experiment", str(folder), "--rig", "sim", "--duration", "0.2",
                 "--out", str(tmp_path / "log")])
    out = capsys.readouterr().out
    assert code == 0
    assert "experiment 'pitch-swing': rotors off" in out
    assert "clamp the yaw at phi = 0.000 rad; hold the beam at psi = -0.250 rad" in out
    assert (tmp_path / "log" / "trajectory.csv").is_file()
