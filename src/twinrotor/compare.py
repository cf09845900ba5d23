"""Controllers compared side by side on a set of scenarios (library side of ``twinrotor compare``).

A :class:`Scenario` fixes everything but the controller: reference, duration, initial
state, the *true* plant (which may differ from the controller's nominal parameters) and a
constant disturbance torque. :func:`compare` runs every controller on every scenario
through :func:`twinrotor.simulate` (the compiled closed loop) and returns one
DataFrame row per pair, with these columns (SI units; errors e = q - q*):

``rms_psi``, ``rms_phi`` (rad): RMS error over the whole run; ``rms_settled_psi``,
``rms_settled_phi`` and ``max_settled_psi``, ``max_settled_phi`` (rad): after
``settle_time``; ``max_psi``, ``max_phi`` (rad): largest error; ``ss_psi``, ``ss_phi``
(rad): mean signed error over the last 10 % of the run (steady-state offset);
``settling_psi``, ``settling_phi`` (s): time from ``event_time`` until the error stays
inside ``band`` (NaN: never settles); ``overshoot_psi``, ``overshoot_phi`` (%): overshoot
of a step, relative to its size (NaN for an axis without a step); ``energy`` (V^2 s):
integral of u_m^2 + u_t^2; ``saturated`` (s): time during which the commanded voltage
exceeded u_max, the longer of the two inputs'; ``status``: 0, or 1 for a run that failed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from twinrotor.config import GAMMA_KINDS, SimulationConfig, SimulationOptions
from twinrotor.control.base import ControllerDesign, ControllerError
from twinrotor.parameters import Parameters
from twinrotor.references import (
    ConstantReference,
    PaperReference,
    Reference,
    StepReference,
)
from twinrotor.simulation.layout import METRICS, SIGNALS
from twinrotor.simulation.run import SimulationDiverged, simulate
from twinrotor.trim import trim

__all__ = ["Scenario", "compare", "default_scenarios", "mismatched_plant", "run"]

RECORD_EVERY = 10  # samples kept in ``records`` (the figures); metrics use every sample
_M = {name: i for i, name in enumerate(METRICS)}
_S = {name: i for i, name in enumerate(SIGNALS)}


@dataclass(frozen=True, eq=False)
class Scenario:
    """One test condition. ``plant`` None means the controller's own (nominal) parameters;
    ``x0`` None means the trim at the reference's value at t = 0."""

    name: str
    reference: Reference
    duration: float
    x0: tuple[float, ...] | None = None
    plant: Parameters | None = None
    tau: tuple[float, float] = (0.0, 0.0)
    settle_time: float = 0.0
    event_time: float = 0.0
    band: float = 0.01
    description: str = ""
    steps: tuple[tuple[float, float] | None, ...] = field(default=(None, None))


def mismatched_plant(scale: float = 0.85, base: Parameters | None = None) -> Parameters:
    """A plant whose four thrust coefficients C_Tm+-, C_Tt+- are ``scale`` times nominal."""
    base = base or Parameters()
    names = ("C_Tm_pos", "C_Tm_neg", "C_Tt_pos", "C_Tt_neg")
    return base.with_overrides(**{n: scale * getattr(base, n) for n in names})


def default_scenarios() -> list[Scenario]:
    """Paper reference (nominal and with -15 % thrust), steps in psi and phi, disturbance."""
    paper = PaperReference()
    return [
        Scenario(
            "paper", paper, 400.0, x0=(0.0,) * 6, settle_time=20.0,
            description="Eqs. 65-68 from q = 0, rotors at rest (Section 4)",
        ),
        Scenario(
            "paper-thrust-15%", paper, 400.0, x0=(0.0,) * 6, plant=mismatched_plant(0.85),
            settle_time=20.0,
            description="as 'paper', true thrust coefficients 15 % below the nominal ones",
        ),
        Scenario(
            "step-psi", StepReference(0.0, 0.4, 2.0, 0.5, 0.0, 0.0), 30.0,
            event_time=2.0, steps=((0.0, 0.4), None), settle_time=15.0,
            description="pitch 0 -> 0.4 rad at t = 2 s (0.5 s quintic), from trim",
        ),
        Scenario(
            "step-phi", StepReference(0.2, 0.2, 0.0, 1.0, 0.0, 0.8, 2.0, 0.5), 40.0,
            event_time=2.0, steps=(None, (0.0, 0.8)), settle_time=25.0,
            description="yaw 0 -> 0.8 rad at t = 2 s (0.5 s quintic), pitch held at 0.2 rad",
        ),
        Scenario(
            "disturbance", ConstantReference(0.3, 0.0), 40.0, tau=(0.02, 0.01),
            settle_time=20.0,
            description="hold (0.3, 0) rad from trim against 0.02 N m (pitch), 0.01 N m (yaw)",
        ),
    ]  # fmt: skip


def run(
    design: ControllerDesign,
    scenario: Scenario,
    *,
    dt: float = 1e-3,
    substeps: int = 1,
    record_every: int = 1,
    sensors: SimulationOptions | None = None,
) -> tuple[int, np.ndarray, np.ndarray]:
    """Simulate one (controller, scenario) pair through :func:`twinrotor.simulate`.

    ``sensors`` gives the sensor model and rate estimator of the run (default: exact
    sensors and rates); the scenario sets the torque, settle time and band, and the
    Kalman estimator's gamma input follows the design (cascade kinds only).

    Returns (status, metrics vector, record array); a run that diverges or whose
    controller fails has status 1, NaN metrics and an empty record.
    """
    plant = scenario.plant if scenario.plant is not None else design.params
    if scenario.x0 is None:
        q0 = scenario.reference.evaluate(0.0)
        x0 = tuple(trim(q0[0], q0[1], plant).state)
    else:
        x0 = tuple(float(v) for v in scenario.x0)
    config = SimulationConfig(
        params=plant, controller=design, reference=scenario.reference, initial_state=x0,
        duration=scenario.duration, dt=dt, substeps=substeps,
        options=replace(
            sensors or SimulationOptions(),
            torque_psi=scenario.tau[0], torque_phi=scenario.tau[1],
            settle_time=scenario.settle_time, band=scenario.band,
            estimator_use_gamma=design.name in GAMMA_KINDS,
        ),
    )  # fmt: skip
    try:
        result = simulate(config, record_every=record_every)
    except (SimulationDiverged, ControllerError):
        return 1, np.full(len(METRICS), np.nan), np.empty((0, len(SIGNALS)))
    return 0, np.array([result.metrics[name] for name in METRICS]), result.record


def _overshoot(record: np.ndarray, axis: int, step: tuple[float, float] | None) -> float:
    if step is None:
        return float("nan")
    start, end = step
    q = record[:, _S["psi"] + axis]
    excess = np.max((q - end) * np.sign(end - start))
    return float(max(0.0, excess) / abs(end - start) * 100.0)


def compare(
    controllers: Mapping[str, ControllerDesign] | Sequence[ControllerDesign],
    scenarios: Sequence[Scenario] | None = None,
    *,
    dt: float = 1e-3,
    substeps: int = 1,
    records: dict[tuple[str, str], np.ndarray] | None = None,
    progress: Callable[[str, str], None] | None = None,
    sensors: SimulationOptions | None = None,
) -> pd.DataFrame:
    """One row per (controller, scenario) with the metrics listed in the module docstring.

    ``controllers`` is a mapping label -> design or a sequence of designs (labelled by
    their ``name``); ``scenarios`` defaults to :func:`default_scenarios`. If ``records``
    is a dict, it receives the (decimated) record of each run under (label, scenario).
    ``progress`` is called with (label, scenario name) after each run.
    ``sensors``: the sensor model and rate estimator of every run (see :func:`run`).
    """
    if not isinstance(controllers, Mapping):
        controllers = {c.name: c for c in controllers}
    scenarios = default_scenarios() if scenarios is None else list(scenarios)
    rows = []
    for scen in scenarios:
        for label, design in controllers.items():
            status, m, rec = run(design, scen, dt=dt, substeps=substeps, sensors=sensors)
            if progress is not None:
                progress(label, scen.name)
            if records is not None:
                records[(label, scen.name)] = rec[::RECORD_EVERY]
            tail = rec[rec[:, 0] >= 0.9 * scen.duration]
            row: dict[str, object] = {"controller": label, "scenario": scen.name}
            for a, axis in enumerate(("psi", "phi")):
                row[f"rms_{axis}"] = m[_M[f"e_{axis}_rms"]]
                row[f"max_{axis}"] = m[_M[f"e_{axis}_max"]]
                row[f"rms_settled_{axis}"] = m[_M[f"e_{axis}_rms_settled"]]
                row[f"max_settled_{axis}"] = m[_M[f"e_{axis}_max_settled"]]
                err = tail[:, _S[axis]] - tail[:, _S[f"{axis}_ref"]]
                row[f"ss_{axis}"] = float(np.mean(err)) if err.size else float("nan")
                settle = m[_M[f"e_{axis}_t_settle"]]
                row[f"settling_{axis}"] = (
                    max(0.0, settle - scen.event_time) if np.isfinite(settle) else np.nan
                )
                row[f"overshoot_{axis}"] = _overshoot(rec, a, scen.steps[a])
            row["energy"] = m[_M["u_m_energy"]] + m[_M["u_t_energy"]]
            sat = max(m[_M["u_m_sat_fraction"]], m[_M["u_t_sat_fraction"]])
            row["saturated"] = sat * scen.duration
            row["status"] = status
            rows.append(row)
    return pd.DataFrame(rows)
