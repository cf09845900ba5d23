"""What ``twinrotor run`` checks in the measurements, besides the soft limits.

- **The rig's clock against dt.** Measurement seq s carries its time t. In lock-step
  each answer must be one period later than the one before: t = t_0 + k dt for period k
  (within ``LOCKSTEP_TOLERANCE`` dt). In real time the rig's mean period since the first
  measurement, (t - t_0) / (s - s_0), must be dt within ``REALTIME_TOLERANCE`` once
  ``REALTIME_AFTER`` periods have passed (single samples jitter; lost packets do not
  matter). A rig stepping 10 ms under a 1 ms controller is stopped at its first answer.
- **Pinned axes stay pinned.** An axis ``[model] lock`` pins (a clamp or a hand on a
  rig) must stay within ``[rig] lock_tolerance`` of its first reading; a log in which it
  moved is not the experiment the config describes.
- **The start of an experiment** (``run --experiment``): the first measured angles must
  be those of ``[initial]`` within ``[rig] initial_tolerance``.

Each check returns a one-line message (the runner stops with it) or None.
"""

from __future__ import annotations

from dataclasses import dataclass

from twinrotor.config import SimulationConfig
from twinrotor.rig.protocol import Measurement
from twinrotor.rig.sensors import LOCKED
from twinrotor.rig.settings import RigSettings

LOCKSTEP_TOLERANCE = 1e-3  # of dt: a lock-step answer's t against t_0 + k dt
REALTIME_TOLERANCE = 0.1  # of dt: the rig's mean period against dt
REALTIME_AFTER = 20  # rig periods before the real-time clock check applies


@dataclass
class MeasurementChecks:
    """The checks of one run; ``first`` takes the first measurement, ``each`` the rest."""

    dt: float
    lockstep: bool
    pinned: tuple[str, ...] = ()
    lock_tolerance: float = 0.02
    initial: tuple[float, float] | None = None  # (psi, phi) the run must start at
    initial_tolerance: float = 0.05
    _t0: float = 0.0
    _seq0: int = 0
    _last_seq: int = 0
    _held: tuple[float, float] = (0.0, 0.0)

    def first(self, m: Measurement) -> str | None:
        self._t0, self._seq0, self._last_seq = m.t, m.seq, m.seq
        self._held = (m.psi, m.phi)
        if self.initial is None:
            return None
        for axis, value, want in (("psi", m.psi, self.initial[0]),
                                  ("phi", m.phi, self.initial[1])):
            if abs(value - want) > self.initial_tolerance:
                rest = (f"; if this beam hangs at rest at {value:.3f} rad, set [initial] psi "
                        f"= {value:.3f} in the experiment's run.toml" if axis == "psi" else "")
                return (f"the rig starts at {axis} = {value:.4f} rad, the experiment at "
                        f"{axis} = {want:.4f} rad ([initial]; tolerance [rig] "
                        f"initial_tolerance = {self.initial_tolerance:g} rad): hold the beam "
                        f"there, then start again{rest}")
        return None

    def each(self, k: int, m: Measurement) -> str | None:
        """Period k's measurement (the same one again if no new one arrived)."""
        if m.seq != self._last_seq:
            self._last_seq = m.seq
            problem = self._clock(k, m)
            if problem:
                return problem
        for i, axis in enumerate(("psi", "phi")):
            if axis in self.pinned:
                value, held = (m.psi, m.phi)[i], self._held[i]
                if abs(value - held) > self.lock_tolerance:
                    return (f"pinned axis moved: {axis} = {value:.4f} rad, "
                            f"{value - held:+.4f} rad from where it was pinned, beyond "
                            f"[rig] lock_tolerance = {self.lock_tolerance:g} rad at "
                            f"t = {k * self.dt:.3f} s ([model] lock pins it)")
        return None

    def _clock(self, k: int, m: Measurement) -> str | None:
        periods = m.seq - self._seq0
        elapsed = m.t - self._t0
        if self.lockstep:
            expected = k * self.dt
            if abs(elapsed - expected) <= LOCKSTEP_TOLERANCE * self.dt:
                return None
        else:
            if periods < REALTIME_AFTER:
                return None
            expected = periods * self.dt
            if abs(elapsed - expected) <= REALTIME_TOLERANCE * expected:
                return None
        rig_dt = elapsed / periods if periods > 0 else float("nan")
        return (f"the rig's clock disagrees with dt = {self.dt:g} s: measurement seq "
                f"{m.seq} has t = {elapsed:.6g} s after the first, expected "
                f"{expected:.6g} s (the rig steps {rig_dt:.6g} s); set [simulation] dt "
                "to the rig's period")


def measurement_checks(cfg: SimulationConfig, safety: RigSettings, *, lockstep: bool,
                       experiment: bool = False) -> MeasurementChecks:
    """The checks of a run of ``cfg`` (``experiment``: also the start at ``[initial]``)."""
    x0 = cfg.initial_state
    return MeasurementChecks(
        dt=cfg.dt, lockstep=lockstep, pinned=LOCKED[cfg.options.lock],
        lock_tolerance=safety.lock_tolerance,
        initial=(x0[0], x0[1]) if experiment else None,
        initial_tolerance=safety.initial_tolerance,
    )


def pin_instructions(cfg: SimulationConfig, safety: RigSettings) -> list[str]:
    """What to do on the rig before an experiment starts: the axes to pin, where the
    beam starts, what the run checks (lines for the terminal)."""
    psi0, phi0 = cfg.initial_state[0], cfg.initial_state[1]
    level = " (level)" if psi0 == 0.0 else ""
    pin = {
        "both": f"clamp the beam at psi = {psi0:.3f} rad{level} and the yaw at "
                f"phi = {phi0:.3f} rad",
        "psi": f"clamp the pitch at psi = {psi0:.3f} rad{level}; the yaw turns freely from "
               f"phi = {phi0:.3f} rad",
        "phi": f"clamp the yaw at phi = {phi0:.3f} rad; hold the beam at psi = {psi0:.3f} "
               "rad and let it go when the run starts",
        "none": f"both axes free: the beam at psi = {psi0:.3f} rad, phi = {phi0:.3f} rad",
    }[cfg.options.lock]
    lines = [f"pin: {pin}",
             f"check: the first measured angles within {safety.initial_tolerance:g} rad of "
             "these ([rig] initial_tolerance)"]
    if cfg.options.lock != "none":
        lines.append(f"check: a pinned axis moving more than {safety.lock_tolerance:g} rad "
                     "stops the run ([rig] lock_tolerance)")
    return lines
