"""``twinrotor run``: the controller in a fixed-rate loop against a rig.

Each period k: wait for the absolute deadline t_0 + k dt on the monotonic clock (sleep,
then busy-wait the last ``BUSY_WAIT`` s, at most a tenth of the period), read the newest
measurement, run the loop's compiled ``estimate_rates`` + ``law_step``
(``kernels.control_from_measurement``),
apply the safety layer (soft angle limits, voltage clamp, optional du/dt limit) and write
the command. In lock-step mode the rig paces the loop instead (no waiting), which makes a
run equal to ``twinrotor.simulate`` of the same config.

Real time degrades gracefully: a period in which no new measurement has arrived (the rig
late, a datagram lost) is *bridged*: the controller runs on the last measurement again (its
rate estimator predicts from it as from an encoder that has not moved) and the period is
counted. Measured on the paper scenario at 1 kHz with 9 measurements in 10 withheld, the
plant's settled errors stay within +4 % (pitch) and -12 % (yaw) of the full stream's;
advancing the angles by the estimated rates costs +97 % on the pitch, feeding the Kalman
filter its own prediction +17 % (+82 % with 1 in 3 withheld; ``studies/bridging.py``).
The safety stop is a wall-clock bound on the rig's side of the contract: when the newest
measurement is older than ``[rig] lost_after`` (50 ms), 0 V and stop, whatever the rate.

Before the loop the estimator gets its noise model from the rig's sensors
(``sensors.rig_sensors``: ``[rig]`` declarations, else ``[sensors]``, else measured from the
readings as they come); every measurement is checked (``checks``: the rig's clock against
dt, pinned axes still pinned, an experiment's start at ``[initial]``).

Every way out (end of run, Ctrl-C, lost rig, soft limit, any error) sends 0 V, writes
the log and the timing report, and then reports why. The log is on disk as the run goes
(:mod:`twinrotor.rig.log`), so a kill leaves the periods so far.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from twinrotor.config import ConfigError, SimulationConfig
from twinrotor.control.base import STATUS_MESSAGES
from twinrotor.folders import LiveFolder
from twinrotor.rig.base import Rig
from twinrotor.rig.checks import MeasurementChecks, measurement_checks
from twinrotor.rig.kernels import control_from_measurement
from twinrotor.rig.log import FILES as LOG_FILES
from twinrotor.rig.log import LogWriter, RunLog
from twinrotor.rig.planner import Planner
from twinrotor.rig.protocol import Measurement
from twinrotor.rig.sensors import RigSensors, rig_sensors
from twinrotor.rig.settings import RigSettings
from twinrotor.rig.sim import SimRig
from twinrotor.simulation import layout as L
from twinrotor.simulation.run import kernel_inputs
from twinrotor.simulation.step import SCRATCH_DIAG, SCRATCH_MEASURED, SCRATCH_REF, new_scratch

BUSY_WAIT = 1e-3  # s, the last part of each period is busy-waited (at most a tenth)
BUSY_SHARE = 0.1  # (a quarter at 500 Hz kept a core's quarter from the predictive stage)
DEFAULT_ESTIMATOR = "kalman"  # run uses measured signals only
TIMING = ("wall", "latency", "missed", "bridged", "meas_seq", "meas_t")
COLUMNS = (*L.SIGNALS, *TIMING)


class RunStopped(RuntimeError):
    """The run ended early; the message says why (the log is written)."""


def measured_only(cfg: SimulationConfig) -> SimulationConfig:
    """``cfg`` with a rate estimator that needs no true rates (exact -> kalman)."""
    if cfg.options.estimator != "exact":
        return cfg
    return dataclasses.replace(
        cfg, options=dataclasses.replace(cfg.options, estimator=DEFAULT_ESTIMATOR))


def _wait_until(deadline: float, busy: float) -> float:
    rest = deadline - time.monotonic()
    if rest > busy:
        time.sleep(rest - busy)
    now = time.monotonic()
    while now < deadline:
        now = time.monotonic()
    return now


def _clamp(u: float, u_max: float) -> float:
    """The voltage clamp (plain Python: no compiled call inside the paced loop)."""
    return u_max if u > u_max else -u_max if u < -u_max else u


def _checked(rig: Rig, k: int, m: Measurement, fresh: bool, sensors: RigSensors,
             checks: MeasurementChecks, opts: np.ndarray) -> None:
    """Period k's measurement through the step meters and the checks; 0 V and RunStopped
    on a failed one. ``fresh``: a new measurement (not the last one again)."""
    problem = sensors.observe(m, opts) if fresh else None
    problem = problem or checks.each(k, m)
    if problem:
        rig.stop()
        raise RunStopped(problem)


def run_loop(rig: Rig, cfg: SimulationConfig, safety: RigSettings, log: RunLog,
             on_start: Callable[[], None] | None = None, *,
             sensors: RigSensors | None = None,
             checks: MeasurementChecks | None = None) -> None:
    """The loop of ``cfg.n_steps`` periods; raises RunStopped with the reason on a stop.

    ``log`` receives one row per period (``COLUMNS``) as the run goes, so it holds the
    run up to the stop whatever happens. ``sensors`` and ``checks`` default to those of
    ``cfg`` and ``safety`` (``rig_sensors``, ``measurement_checks``).
    """
    if cfg.options.estimator == "exact":
        raise ConfigError("[estimator] kind = 'exact' needs the true rates, which a rig does "
                          "not measure; use 'derivative' or 'kalman'")
    _, controller, reference, opts = kernel_inputs(cfg)
    if sensors is None:
        sensors = rig_sensors(cfg, safety, simulated=isinstance(rig, SimRig))
    if checks is None:
        checks = measurement_checks(cfg, safety, lockstep=rig.lockstep)
    sensors.set_noise(opts)
    kind, gains, p_ctrl, cstate = controller
    control_from_measurement(0, 0.0, 0.0, 0.0, 0.0, (kind, gains, p_ctrl, cstate.copy()),
                             reference, cfg.dt, opts, new_scratch(0))  # compile or load now
    planner = Planner(controller, cfg.dt) if not rig.lockstep else None
    try:
        _periods(rig, cfg, safety, log, on_start, sensors, checks, controller, reference,
                 opts, planner)
    finally:
        if planner is not None:
            planner.close()
            log.planner = planner.stats()


def _periods(rig, cfg, safety, log, on_start, sensors, checks, controller, reference, opts,
             planner) -> None:
    """The loop's periods (``run_loop``); ``planner``: the predictive stage's re-plans
    beside the loop (real time), or None."""
    scratch = new_scratch(0)
    xm, ref, diag = scratch[SCRATCH_MEASURED], scratch[SCRATCH_REF], scratch[SCRATCH_DIAG]
    dt, n = cfg.dt, cfg.n_steps
    row = np.full(len(COLUMNS), np.nan)
    m = rig.query() if hasattr(rig, "query") and not rig.lockstep else rig.read()
    if m is None:
        raise RunStopped("no first measurement from the rig")
    m = sensors.calibrate(m)
    problem = checks.first(m)
    if problem:
        raise RunStopped(problem)
    last_u = (0.0, 0.0)
    if on_start is not None:
        on_start()
    busy = min(BUSY_WAIT, BUSY_SHARE * dt)
    start = heard = time.monotonic()
    for k in range(n + 1):
        deadline = start + k * dt
        woke = time.monotonic() if rig.lockstep else _wait_until(deadline, busy)
        new = rig.read() if k > 0 else None
        bridged = k > 0 and new is None
        if new is not None:
            m, heard = sensors.calibrate(new), woke
        elif bridged and woke - heard > safety.lost_after:
            rig.stop()
            raise RunStopped(f"rig lost: no measurement for {1e3 * (woke - heard):.0f} ms "
                             f"([rig] lost_after = {1e3 * safety.lost_after:g} ms) at "
                             f"t = {k * dt:.3f} s (last seq {m.seq})")
        _checked(rig, k, m, k == 0 or new is not None, sensors, checks, opts)
        for axis, value, lo, hi in (("psi", m.psi, safety.psi_min, safety.psi_max),
                                    ("phi", m.phi, safety.phi_min, safety.phi_max)):
            if not lo <= value <= hi:
                rig.stop()
                raise RunStopped(f"soft limit: {axis} = {value:.4f} rad outside "
                                 f"[{lo:g}, {hi:g}] rad at t = {k * dt:.3f} s")
        if planner is not None:
            planner.before()
        raw_m, raw_t, status = control_from_measurement(
            k, m.psi, m.phi, m.omega_m, m.omega_t, controller, reference, dt, opts, scratch)
        if planner is not None:
            planner.after()
        if status != L.STATUS_OK:
            raise RunStopped(f"controller: {STATUS_MESSAGES.get(status, status)}")
        u = [_clamp(raw_m, safety.u_max), _clamp(raw_t, safety.u_max)]
        if safety.max_slew > 0 and k > 0:
            step = safety.max_slew * dt
            u = [min(max(v, prev - step), prev + step) for v, prev in zip(u, last_u, strict=True)]
        if k < n:
            rig.write(u[0], u[1])
        last_u = (u[0], u[1])
        done = time.monotonic()
        row[L.COL_T] = k * dt
        row[L.COL_STATE:L.COL_STATE + 6] = xm
        row[L.COL_REF:L.COL_REF + 4] = ref[:4]
        row[L.COL_OMEGA_M_REF], row[L.COL_OMEGA_T_REF] = diag[0], diag[1]
        row[L.COL_U_M], row[L.COL_U_T] = u
        row[L.COL_GAMMA_PSI], row[L.COL_GAMMA_PHI] = diag[2], diag[3]
        base = L.N_SIGNALS
        row[base:] = (woke - start, done - woke, float(done > deadline + dt), float(bridged),
                      m.seq, m.t)
        log.add(row)
        if not rig.lockstep and k > 0:
            log.jitter.append(woke - deadline)


def run(rig: Rig, cfg: SimulationConfig, safety: RigSettings, out: Path,
        on_start: Callable[[], None] | None = None, *,
        sensors: RigSensors | None = None,
        checks: MeasurementChecks | None = None, overwrite: bool = False,
        inputs: Sequence[Path] = ()) -> dict:
    """The whole run: loop, 0 V on every way out, log and timing report written.

    ``out`` is locked from the start (:class:`twinrotor.folders.LiveFolder`: a second run
    into it is refused) and the log written into it as the run goes
    (:mod:`twinrotor.rig.log`); ``overwrite`` replaces an earlier run's folder, once this
    run's first period is on disk; ``inputs``: files the run reads (never replaced).
    Returns the timing report; re-raises what stopped the run after writing.
    """
    with LiveFolder(out, command="run", overwrite=overwrite, inputs=inputs) as folder:
        log = RunLog(LogWriter(folder, COLUMNS, cfg.to_toml()), cfg.dt, len(COLUMNS))
        try:
            with rig:
                run_loop(rig, cfg, safety, log, on_start, sensors=sensors, checks=checks)
        except KeyboardInterrupt:
            log.reason = "interrupted (Ctrl-C)"
            raise
        except Exception as exc:
            log.reason = str(exc)
            raise
        finally:
            report = finish_log(log, rig, cfg, folder)
    return report


def finish_log(log: RunLog, rig: Rig, cfg: SimulationConfig, folder: LiveFolder) -> dict:
    """The last rows on disk, then ``timing.json`` and the manifest (complete if the run
    was); nothing if no period was logged (``out`` is then left as it was)."""
    try:
        log.close()
    finally:
        report = log.writer.stats.report(log.reason, cfg.dt, rig.stats(),
                                         lockstep=rig.lockstep)
        if log.planner:
            report["predictive"] = log.planner
        if folder.published:
            (folder.dir / "timing.json").write_text(json.dumps(report, indent=2) + "\n")
            # a later --overwrite may replace the folder only because it lists what we wrote
            folder.write_manifest([*LOG_FILES, "timing.json"],
                                  complete=log.reason == "completed")
    return report
