"""What the page runs, without any widget: settings -> config tables -> ``simulate`` -> views.

:class:`Settings` is everything the controls set. :func:`config_tables` turns it into the
config tables of ``twinrotor.simulate`` (the same tables ``twinrotor simulate --config``
reads), :func:`run` simulates and prepares what the browser is sent: curves decimated to
a few thousand points (min-max per bucket, so saturation chatter keeps its envelope), the
animation frames at a fixed simulated-time step and the run's warnings (``run_checks``);
:func:`closed_loop_at` gives the closed-loop poles at an operating point of the run
(``twinrotor.closed_loop``). None of it touches a widget: the page calls both in a
worker thread.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twinrotor import Parameters, Result, simulate
from twinrotor.app.run_checks import RunWarning, run_warnings
from twinrotor.closed_loop import ClosedLoopPoles, closed_loop_poles, root_locus
from twinrotor.control import cascade_robust_stages
from twinrotor.sampling import sample_parameters

__all__ = [
    "INDIVIDUAL_PARAMETERS",
    "METRIC_ROWS",
    "AppRun",
    "Settings",
    "closed_loop_at",
    "config_tables",
    "export_name",
    "frame_point",
    "locus_at",
    "locus_gain",
    "minmax_decimate",
    "poles_at",
    "run",
    "trajectory_csv",
]

# The parameters whose error matters most for the cascade (thrust arms and coefficients)
INDIVIDUAL_PARAMETERS = ("l_t", "l_m", "C_Tm_pos", "C_Tm_neg", "C_Tt_pos", "C_Tt_neg")

# (metric key, label, unit, display scale) of the metrics table
METRIC_ROWS = (
    ("e_psi_rms", "ψ error, RMS", "rad", 1.0),
    ("e_psi_max_settled", "ψ error, settled max", "rad", 1.0),
    ("e_psi_t_settle", "ψ settling time", "s", 1.0),
    ("e_phi_rms", "φ error, RMS", "rad", 1.0),
    ("e_phi_max_settled", "φ error, settled max", "rad", 1.0),
    ("e_phi_t_settle", "φ settling time", "s", 1.0),
    ("u_m_sat_fraction", "u_m saturated", "%", 100.0),
    ("u_t_sat_fraction", "u_t saturated", "%", 100.0),
    ("u_m_energy", "u_m energy ∫u² dt", "V² s", 1.0),
    ("u_t_energy", "u_t energy ∫u² dt", "V² s", 1.0),
)

CURVE_BUCKETS = 1000  # min-max buckets per curve: 2001 points whatever the duration
FRAME_DT = 0.05  # s of simulated time between animation frames


@dataclass(frozen=True)
class Settings:
    """Everything the page's controls set. Angles in rad, times in s."""

    controller: str = "cascade"
    gains: dict[str, Any] = field(default_factory=dict)  # field -> [pitch, yaw] or bool
    reference: str = "paper"
    reference_args: dict[str, Any] = field(default_factory=dict)  # the kind's config keys
    duration: float = 60.0
    dt: float = 0.001
    spread: float = 0.0  # relative, uniform, every perturbable parameter of the plant
    seed: int = 0
    errors: dict[str, float] = field(default_factory=dict)  # name -> relative error of plant
    noise_psi: float = 0.0  # rad, std
    noise_phi: float = 0.0  # rad, std
    encoder_counts: int = 0  # counts per revolution on both axes (0: ideal)
    estimator: str = "exact"  # [estimator] kind: exact, derivative, kalman
    estimator_args: dict[str, float] = field(default_factory=dict)  # cutoff, accel_std
    delay_periods: int = 0  # input delay, whole controller periods ([actuators] delay)
    disturbance: dict[str, float] = field(default_factory=dict)  # [disturbance] keys
    initial: dict[str, float] = field(default_factory=dict)  # [initial] keys


def plant_parameters(s: Settings, nominal: Parameters | None = None) -> Parameters:
    """The plant: the nominal set with a seeded global spread, then the individual errors."""
    nominal = Parameters() if nominal is None else nominal
    plant = nominal
    if s.spread > 0:
        plant = sample_parameters(np.random.default_rng(s.seed), nominal, s.spread)
    if s.errors:
        plant = plant.with_overrides(
            **{name: getattr(plant, name) * (1.0 + rel) for name, rel in s.errors.items()}
        )
    return plant


def config_tables(s: Settings) -> dict[str, Any]:
    """The config tables of ``s`` (``[model.parameters]`` is the plant, and the controller
    keeps the nominal ``paper`` model whenever the plant differs from it)."""
    nominal = Parameters()
    plant = plant_parameters(s, nominal)
    base = nominal.to_dict()
    overrides = {k: v for k, v in plant.to_dict().items() if v != base[k]}
    controller: dict[str, Any] = {"kind": s.controller, **s.gains}
    if s.controller == cascade_robust_stages.KIND:  # its settings under their stage's table
        controller = cascade_robust_stages.group(controller)
    if overrides:
        controller |= {"preset": "paper", "parameters": {}}
    sensors: dict[str, float] = {"noise_psi": s.noise_psi, "noise_phi": s.noise_phi}
    if s.encoder_counts:
        step = 2.0 * np.pi / s.encoder_counts
        sensors |= {"resolution_psi": step, "resolution_phi": step}
    return {
        "model": {"preset": "paper", "parameters": overrides},
        "simulation": {"duration": float(s.duration), "dt": float(s.dt), "seed": int(s.seed)},
        "controller": controller,
        "reference": {"kind": s.reference, **s.reference_args},
        "sensors": sensors,
        "estimator": {"kind": s.estimator, **s.estimator_args},
        "actuators": {"delay": s.delay_periods * float(s.dt)},
        "disturbance": dict(s.disturbance),
        "initial": dict(s.initial),
    }


def minmax_decimate(t: np.ndarray, y: np.ndarray, buckets: int) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced to the min and max of each of ``buckets`` equal slices plus the last
    sample, in time order; unchanged when it is already short. Peaks are kept exactly."""
    n = len(t)
    if n <= 2 * buckets + 1:
        return t, y
    k = (n - 1) // buckets
    body = y[: k * buckets].reshape(buckets, k)
    start = np.arange(buckets) * k
    pair = np.stack([body.argmin(axis=1) + start, body.argmax(axis=1) + start], axis=1)
    idx = np.append(np.sort(pair, axis=1).ravel(), n - 1)
    return t[idx], y[idx]


CURVES = ("psi", "phi", "psi_ref", "phi_ref", "e_psi", "e_phi", "u_m", "u_t",
          "omega_m", "omega_t")  # fmt: skip
FRAME_SIGNALS = ("t", "psi", "phi", "dpsi", "dphi", "omega_m", "omega_t",
                 "psi_ref", "phi_ref", "u_m", "u_t")  # fmt: skip


@dataclass
class AppRun:
    """A finished run as the page shows it."""

    settings: Settings
    result: Result
    curves: dict[str, np.ndarray]  # name and "t_" + name, decimated
    frames: dict[str, np.ndarray]  # FRAME_SIGNALS every FRAME_DT
    warnings: list[RunWarning] = field(default_factory=list)  # run_checks.run_warnings
    closed_loop: dict[tuple[float, float], ClosedLoopPoles | str] = field(default_factory=dict)
    loci: dict[tuple, list | str] = field(default_factory=dict)  # locus_at's, by key

    @property
    def metrics(self) -> dict[str, float]:
        return self.result.metrics

    @property
    def toml(self) -> str:
        return self.result.config.to_toml()


def _signal(result: Result, name: str) -> np.ndarray:
    if name == "e_psi":
        return result["psi_ref"] - result["psi"]
    if name == "e_phi":
        return result["phi_ref"] - result["phi"]
    return result[name]


def run(s: Settings) -> AppRun:
    """Simulate ``s``; raises what ``twinrotor.simulate`` raises (ConfigError,
    SimulationDiverged, ControllerError) with the simulator's message."""
    result = simulate(config_tables(s))
    t = result.t
    curves: dict[str, np.ndarray] = {}
    for name in CURVES:
        curves["t_" + name], curves[name] = minmax_decimate(t, _signal(result, name), CURVE_BUCKETS)
    stride = max(1, round(FRAME_DT / result.config.dt))
    frames = {name: result[name][::stride].copy() for name in FRAME_SIGNALS}
    return AppRun(s, result, curves, frames, run_warnings(result))


def closed_loop_at(run: AppRun, psi: float, phi: float) -> ClosedLoopPoles | str:
    """Closed-loop poles of ``run``'s controller on its plant at the trim (psi, phi), sampled
    at its period (``twinrotor.closed_loop``), or the message saying why there are none.
    Kept on the run by point: the animation asks again for the points it passes."""
    point = (psi, phi)
    if point not in run.closed_loop:
        cfg = run.result.config
        try:
            run.closed_loop[point] = closed_loop_poles(cfg.controller, psi, phi, cfg.params,
                                                       cfg.dt, cfg.substeps)  # fmt: skip
        except (ValueError, RuntimeError) as exc:  # TrimError, a saturated point, a law's stop
            run.closed_loop[point] = str(exc)
    return run.closed_loop[point]


#: a gain of a locus: (setting, component of a pitch/yaw pair or None for a scalar)
LocusGain = tuple[str, int | None]


def locus_gain(new: Settings, old: Settings | None,
               last: LocusGain | None) -> LocusGain | None:  # fmt: skip
    """The gain whose root locus the page shows: the one component that changed from
    ``old`` to ``new`` (the same controller), else ``last`` if ``new`` still has it, else
    the first numeric gain of ``new``; None when it has none."""
    def numeric(value) -> bool:
        return not isinstance(value, bool) and isinstance(value, int | float)

    def components(gains) -> dict[LocusGain, float]:
        out = {}
        for name, value in gains.items():
            if isinstance(value, list | tuple) and len(value) == 2:
                out |= {(name, i): v for i, v in enumerate(value) if numeric(v)}
            elif numeric(value):
                out[(name, None)] = value
        return out

    now = components(new.gains)
    if old is not None and old.controller == new.controller:
        before = components(old.gains)
        moved = [key for key, v in now.items() if key in before and before[key] != v]
        if len(moved) == 1:
            return moved[0]
    if last in now:
        return last
    return next(iter(now), None)


def locus_at(run: AppRun, psi: float, phi: float, gain: LocusGain):
    """The root locus of ``run``'s controller at the trim (psi, phi) as ``gain`` is scaled
    0.25x to 4x (``twinrotor.closed_loop.root_locus``), or the message saying why there
    is none. Kept on the run by point and gain."""
    key = (psi, phi, *gain)
    if key not in run.loci:
        cfg = run.result.config
        try:
            run.loci[key] = root_locus(cfg.controller, gain[0], gain[1], psi, phi, cfg.params,
                                       cfg.dt, cfg.substeps)  # fmt: skip
        except (ValueError, TypeError) as exc:
            run.loci[key] = str(exc)
    return run.loci[key]


def frame_point(run: AppRun, k: int) -> tuple[float, float]:
    """The reference (psi*, phi*) at animation frame k, rounded to 1 mrad (a trim point)."""
    f = run.frames
    k = min(max(k, 0), len(f["t"]) - 1)
    return round(float(f["psi_ref"][k]), 3), round(float(f["phi_ref"][k]), 3)


def poles_at(params: Parameters, psi: float, phi: float) -> np.ndarray:
    """Open-loop poles (1/s) of the plant linearized at its trim holding (psi, phi) at rest
    (``twinrotor.trim``, ``twinrotor.linearize``; Eqs. 9, 45), sorted by real part."""
    from twinrotor.linearize import linearize

    poles = np.linalg.eigvals(linearize(psi, phi, params).A)
    return poles[np.lexsort((poles.imag, poles.real))]


def export_name(toml: str) -> str:
    """File name of a config download: a short hash of its text, so command and file match."""
    return f"twinrotor-{hashlib.sha1(toml.encode()).hexdigest()[:8]}.toml"


def command_line(toml: str) -> str:
    """The shell line that reproduces the run from the downloaded config."""
    return f"twinrotor simulate --config {export_name(toml)}"


def trajectory_csv(result: Result) -> bytes:
    """The trajectory exactly as ``twinrotor simulate`` writes ``trajectory.csv``."""
    from twinrotor.output import write_result

    with tempfile.TemporaryDirectory() as tmp:
        write_result(result, Path(tmp), formats=("csv",))
        return (Path(tmp) / "trajectory.csv").read_bytes()
