"""The identification experiments: a voltage program, the lock it needs, what it excites.

``twinrotor experiment NAME --out DIR`` writes ``DIR/program.csv`` (the schedule, rows
at its change points; the simulator holds each row until the next one) and
``DIR/run.toml``: a simulate config that plays it on the nominal plant with the lock,
a realistic sensor model (4096-count encoders, 1 rad/s tacho noise) and
``record = "measured"``, so that ``twinrotor simulate --config DIR/run.toml`` writes a
log in exactly a rig's format. Every program stays within +-u_max and, on the nominal
plant, off the stops (``tests/test_identify.py`` checks both).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from twinrotor.identify.lumps import LUMPS
from twinrotor.parameters import Parameters

__all__ = [
    "ENCODER_RESOLUTION", "EXPERIMENTS", "Experiment", "experiment_config", "write_experiment",
]

ENCODER_RESOLUTION = 2 * math.pi / 4096  # rad, a 4096-count encoder
TACHO_NOISE = 1.0  # rad/s
DT = 1e-3  # s, controller period of the experiments


def _levels(rng: np.random.Generator, t0: float, t1: float, amplitude: float,
            hold: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Random levels in [-amplitude, amplitude] held for random times in ``hold`` (s)."""
    times, values = [], []
    t = t0
    while t < t1:
        times.append(t)
        values.append(rng.uniform(-amplitude, amplitude))
        t = round(t + rng.uniform(*hold), 2)
    return np.array(times), np.array(values)


def _merge(duration: float, *channels: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Rows (t, u_m, u_t) at the union of the channels' change points, ZOH of each."""
    times = np.unique(np.concatenate([[0.0, duration], *(c[0] for c in channels)]))
    cols = []
    for t_c, v_c in channels:
        index = np.searchsorted(t_c, times + 1e-9, side="right") - 1
        cols.append(np.where(index >= 0, v_c[np.clip(index, 0, None)], 0.0))
    return np.column_stack([times, *cols])


def _staircase(t0: float, levels: list[float], step: float) -> tuple[np.ndarray, np.ndarray]:
    return t0 + step * np.arange(len(levels)), np.array(levels, dtype=float)


def _rotors() -> np.ndarray:
    rng = np.random.default_rng(1201)
    up = [0.6, 1.2, 1.8, 2.4, 0.0, -0.6, -1.2, -1.8, -2.4, 0.0]
    m = _staircase(0.5, up, 2.5)
    t = _staircase(0.5, [-v for v in up], 2.5)
    pm = _levels(rng, 25.5, 60.0, 2.4, (0.2, 1.2))
    pt = _levels(rng, 25.5, 60.0, 2.4, (0.2, 1.2))
    return _merge(60.0, (np.r_[m[0], pm[0]], np.r_[m[1], pm[1]]),
                  (np.r_[t[0], pt[0]], np.r_[t[1], pt[1]]))


def _pitch_swing() -> np.ndarray:
    off = (np.array([0.0]), np.array([0.0]))
    return _merge(60.0, off, off)


def _ramps(t0: float, levels: list[float], hold: float, ramp: float,
           dt: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Levels held for ``hold`` s, joined by raised-cosine ramps of ``ramp`` s sampled
    every ``dt`` s: slower than the beam's swing, so a lightly damped beam follows them
    without ringing."""
    times, values = [t0], [levels[0]]
    t = t0
    for prev, level in itertools.pairwise(levels):
        t += hold
        for s in np.arange(dt, ramp + 1e-9, dt):
            times.append(round(t + s, 3))
            values.append(prev + (level - prev) * (1.0 - math.cos(math.pi * s / ramp)) / 2.0)
        t += ramp
    return np.array(times), np.array(values)


def _pitch_thrust() -> np.ndarray:
    """Slow main-rotor ramps through both thrust directions (down to -0.7 V: the beam
    settles 0.15 rad above the lower stop on the nominal plant), random tail levels."""
    rng = np.random.default_rng(1202)
    m = _ramps(0.5, [0.0, 0.6, 1.0, 1.3, 0.9, 0.5, 0.1, -0.35, -0.7, -0.35, 0.4, 0.9],
               2.0, 3.0)
    pt = _levels(rng, 0.5, 60.0, 0.8, (0.3, 1.5))
    return _merge(60.0, m, pt)


def _yaw_free() -> np.ndarray:
    """Tail-rotor steps and levels with the pitch free (the beam hangs, main rotor off)."""
    rng = np.random.default_rng(1204)
    t = _staircase(0.5, [0.35, 0.5, 0.0, -0.5, -0.75, 0.0], 6.0)
    pt = _levels(rng, 36.5, 60.0, 0.6, (1.0, 4.0))
    return _merge(60.0, (np.array([0.0]), np.array([0.0])),
                  (np.r_[t[0], pt[0]], np.r_[t[1], pt[1]]))


# the coupled experiment's set point: a multisine in both axes (amplitude rad,
# frequency rad/s, phase rad), around psi = 0.1 rad; the PID turns it into voltages
COUPLED_REFERENCE = {
    "kind": "multisine", "psi_offset": 0.1, "phi_offset": 0.0,
    "psi_sines": [[0.12, 0.6, 0.0], [0.06, 1.7, 1.0], [0.04, 3.1, 2.0]],
    "phi_sines": [[0.5, 0.35, 0.5], [0.25, 1.1, 1.5], [0.1, 2.3, 2.5]],
}


def _yaw() -> np.ndarray:
    rng = np.random.default_rng(1203)
    t = _staircase(0.5, [0.35, 0.5, 0.0, -0.5, -0.75, 0.0], 6.0)
    pt = _levels(rng, 36.5, 90.0, 0.5, (1.0, 4.0))
    m = _staircase(36.5, [1.2, 0.0, -1.2, 0.0], 6.0)
    pm = _levels(rng, 60.5, 90.0, 1.2, (1.0, 4.0))
    return _merge(90.0, (np.r_[0.0, m[0], pm[0]], np.r_[0.0, m[1], pm[1]]),
                  (np.r_[t[0], pt[0]], np.r_[t[1], pt[1]]))


@dataclass(frozen=True)
class Experiment:
    """One identification experiment (see the module docstring)."""

    name: str
    excites: str
    lock: str
    duration: float
    program: Callable[[], np.ndarray] | None
    initial: dict[str, float] = field(default_factory=dict)
    channels: tuple[str, ...] = ()
    stage: str = ""  # the fit stage its logs join (default: its own name)
    refits: tuple[str, ...] = ()  # lumps of earlier stages it determines again
    omits: tuple[str, ...] = ()  # lumps of its stage that it does not excite
    controller: dict | None = None  # a closed-loop experiment's [controller] table
    reference: dict | None = None  # and its [reference] table
    dt: float = DT  # s, the controller and log period
    substeps: int = 1  # RK4 steps of the simulated rig per period

    @property
    def fit_stage(self) -> str:
        return self.stage or self.name

    @property
    def lumps(self) -> tuple[str, ...]:
        """The lumped coefficients this experiment determines (``lumps.LUMPS``)."""
        return tuple(name for name, lump in LUMPS.items()
                     if (lump.experiment == self.fit_stage and name not in self.omits)
                     or name in self.refits)


EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        Experiment("rotors", "staircases and random levels on both rotors in both directions, "
                   "beam locked: the motor and load coefficients of Eqs. 7-11",
                   "both", 60.0, _rotors, channels=("omega_m", "omega_t")),
        Experiment("pitch-swing", "rotors off, the beam released 0.37 rad above where it hangs "
                   "(psi = -0.25 rad on the paper's rig) with yaw locked: gravity and pitch "
                   "friction (relative to the inertia)",
                   "phi", 60.0, _pitch_swing, {"psi": -0.25}, channels=("psi",)),
        Experiment("pitch-thrust", "slow main-rotor ramps in both directions, tail-rotor "
                   "levels, yaw locked: C_Tm+-, C_Rt and k_gt (relative to the inertia)",
                   "phi", 60.0, _pitch_thrust, {"psi": -0.62}, channels=("psi",)),
        Experiment("yaw", "tail- then main-rotor steps and levels, pitch locked at 0: C_Tt+-, "
                   "C_Rm+-, k_gm, the cable C_c and yaw friction (relative to the inertia)",
                   "psi", 90.0, _yaw, channels=("phi",)),
        Experiment("yaw-free", "tail-rotor steps and levels with the pitch free (the beam "
                   "hangs, main rotor off): the yaw lumps again, now at the hanging pitch "
                   "(the M22(psi) of the mass model) and with the tail rotor's pitch torques",
                   "none", 60.0, _yaw_free, {"psi": -0.62}, channels=("psi", "phi"),
                   stage="yaw", omits=("r_m_pos", "r_m_neg", "k_m")),  # main rotor off
        Experiment("coupled", "closed loop under the PID at 100 Hz, set point a multisine "
                   "in both axes, both axes free: the reaction torques k_gt and k_gm "
                   "(k_t, k_m)",
                   "none", 60.0, None, {"psi": -0.62}, channels=("psi", "phi"),
                   refits=("k_t", "k_m"), controller={"kind": "pid"},
                   reference=COUPLED_REFERENCE, dt=0.01, substeps=10),
    )
}


SWING = 0.37  # rad, pitch-swing's release above the hanging beam (at -0.25 on the paper's)
SWING_MARGIN = 0.1  # rad, the swing's lowest point at least this far inside the soft limit


def start_angles(experiment: Experiment, hang: float | None = None) -> dict[str, float]:
    """``[initial]`` of ``experiment`` on a beam that hangs at ``hang`` rad (None: the
    paper's): the hanging experiments start there, and pitch-swing is released SWING above
    it (towards level), or less, so that it swings back no further than SWING_MARGIN inside
    the default soft pitch limit."""
    from twinrotor.rig.settings import rig_settings

    initial = dict(experiment.initial)
    if hang is None or "psi" not in initial:
        return initial
    soft = rig_settings({}, Parameters())  # the default soft limits of the paper's rig
    low, high = soft.psi_min, soft.psi_max
    if not (math.isfinite(hang) and low < hang < high):
        raise ValueError(f"--hang {hang!r}: expected the pitch angle (rad) where the beam "
                         f"hangs, within the soft limits [{low:g}, {high:g}] rad")
    if experiment.name != "pitch-swing":
        initial["psi"] = hang
        return initial
    toward = 1.0 if hang < 0.0 else -1.0  # release towards level; it swings back past hang
    room = (hang - low if toward > 0 else high - hang) - SWING_MARGIN
    if room < 0.1:
        raise ValueError(f"--hang {hang!r}: a beam hanging {room + SWING_MARGIN:.3g} rad from "
                         "the soft pitch limit leaves no room for pitch-swing's swing")
    initial["psi"] = round(hang + toward * min(SWING, room), 4)
    return initial


def experiment_config(experiment: Experiment, hang: float | None = None) -> dict:
    """The simulate config (as TOML tables) that plays ``experiment`` as a rig would log it,
    on a beam that hangs at ``hang`` rad (None: the paper's, ``start_angles``)."""
    cfg = {
        "model": {"preset": "paper", "lock": experiment.lock, "parameters": {}},
        "simulation": {"duration": experiment.duration, "dt": experiment.dt,
                       "substeps": experiment.substeps, "seed": 1},
        "initial": start_angles(experiment, hang),
        "controller": experiment.controller or {"kind": "program", "file": "program.csv"},
        "sensors": {"resolution_psi": ENCODER_RESOLUTION, "resolution_phi": ENCODER_RESOLUTION,
                    "noise_omega": TACHO_NOISE},
        "output": {"record": "measured"},
    }
    if experiment.reference is not None:
        cfg["reference"] = dict(experiment.reference)
    return cfg


def write_experiment(name: str, folder, hang: float | None = None) -> list:
    """Write ``program.csv`` (open-loop experiments) and ``run.toml`` of experiment
    ``name`` into ``folder``, for a beam that hangs at ``hang`` rad (None: the paper's
    -0.62); the files written."""
    from pathlib import Path

    import tomli_w

    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r} (known: {', '.join(EXPERIMENTS)})")
    exp = EXPERIMENTS[name]
    folder = Path(folder)
    written = []
    if exp.program is not None:
        program = folder / "program.csv"
        with program.open("w") as fh:
            fh.write("t,u_m,u_t\n")
            for t, u_m, u_t in exp.program():
                fh.write(f"{float(t)!r},{float(u_m)!r},{float(u_t)!r}\n")
        written.append(program)
    run = folder / "run.toml"
    header = (f"# twinrotor experiment {name}: {exp.excites}.\n"
              f"# Determines: {', '.join(exp.lumps)}.\n"
              "# Point it at another plant by editing [model.parameters]; record the log with\n"
              "#   twinrotor simulate --config run.toml --out LOG\n")
    run.write_text(header + tomli_w.dumps(experiment_config(exp, hang)))
    return [*written, run]
