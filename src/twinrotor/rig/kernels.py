"""The compiled pieces a rig loop shares with the simulator (``simulation.step``).

The controller side (``control_from_measurement``) fills the measured state from a
measurement, then runs the loop's own ``estimate_rates`` and ``law_step``; the
plant side (``VirtualPlant``) uses ``sense`` for its sensors and ``delay_and_saturate`` +
``record_and_advance`` for its actuators and dynamics. A lock-step run through a rig is
therefore the simulator's period split at the measurement, bit for bit.
"""

from __future__ import annotations

import numpy as np

from twinrotor.config import SimulationConfig
from twinrotor.control.dispatch import law_step
from twinrotor.model import layout as P
from twinrotor.model.jit import leaf_kernel
from twinrotor.model.plant import NO_TERMS
from twinrotor.references import reference_on_grid
from twinrotor.rig.protocol import Measurement
from twinrotor.simulation import layout as L
from twinrotor.simulation.run import kernel_inputs
from twinrotor.simulation.step import (
    SCRATCH_DIAG,
    SCRATCH_MEASURED,
    SCRATCH_PHASORS,
    SCRATCH_QUEUE,
    SCRATCH_REF,
    SCRATCH_ROW,
    delay_and_saturate,
    estimate_rates,
    new_scratch,
    record_and_advance,
    seed_noise,
    sense,
)


@leaf_kernel  # the inlined period kernels must not meet reference counting
def control_from_measurement(k: int, psi: float, phi: float, omega_m: float, omega_t: float,
                             controller, reference, dt: float, opts, scratch):
    """Steps 1b-2 of the loop for a measured sample k: (raw u_m, raw u_t, status).

    The reference (``reference_on_grid``) must be asked for k = 0, 1, 2, ... in order."""
    law, gains, p_ctrl, cstate = controller
    ref_kind, ref_vec = reference
    reference_on_grid(ref_kind, k, dt, ref_vec, scratch[SCRATCH_PHASORS], scratch[SCRATCH_REF])
    xm = scratch[SCRATCH_MEASURED]
    xm[0], xm[1], xm[2], xm[3], xm[4], xm[5] = psi, phi, 0.0, 0.0, omega_m, omega_t
    estimate_rates(k, dt, opts, scratch)
    return law_step(law, k * dt, xm, scratch[SCRATCH_REF], gains, p_ctrl, cstate, dt,
                    scratch[SCRATCH_DIAG])


@leaf_kernel
def plant_period(k: int, u_m: float, u_t: float, x, p, dt: float, substeps: int, opts,
                 noisy: bool, scratch):
    """The plant over period k under a commanded voltage: delay, saturation, dynamics,
    then the sensors at t_{k+1}. Returns (applied u_m, applied u_t, status)."""
    a_m, a_t = delay_and_saturate(k, u_m, u_t, scratch[SCRATCH_QUEUE], p[P.u_max])
    status = record_and_advance(k, a_m, a_t, x, p, dt, substeps, opts, noisy, scratch,
                                scratch[SCRATCH_ROW], True, NO_TERMS, False)
    return a_m, a_t, status


@leaf_kernel
def plant_sense(k: int, x, reference, dt: float, opts, noisy: bool, scratch) -> None:
    sense(k, x, reference, dt, opts, noisy, scratch)


class VirtualPlant:
    """The compiled plant of a config with its sensor model, one period at a time.

    Its random draws (sensor noise, disturbance torque) come from numba's generator seeded
    with the config's seed, in the simulator's order.
    """

    def __init__(self, cfg: SimulationConfig) -> None:
        self.cfg = cfg
        self.p, _, self.reference, self.opts = kernel_inputs(cfg)
        self.x = np.array(cfg.initial_state, dtype=np.float64)
        self.scratch = new_scratch(int(self.opts[L.OPT_DELAY_STEPS]))
        self.noisy = bool(self.opts[L.OPT_SEED] >= 0.0)
        if self.noisy:
            seed_noise(int(self.opts[L.OPT_SEED]))
        self.k = 0
        self.applied = (0.0, 0.0)
        # compile (or load) the kernels now, on copies and without random draws
        warm = new_scratch(int(self.opts[L.OPT_DELAY_STEPS]))
        plant_sense(0, self.x.copy(), self.reference, cfg.dt, self.opts, False, warm)
        plant_period(0, 0.0, 0.0, self.x.copy(), self.p, cfg.dt, cfg.substeps, self.opts,
                     False, warm)
        plant_sense(0, self.x, self.reference, cfg.dt, self.opts, self.noisy, self.scratch)

    def measurement(self) -> Measurement:
        xm = self.scratch[SCRATCH_MEASURED]
        return Measurement(self.k, self.k * self.cfg.dt, float(xm[0]), float(xm[1]),
                           float(xm[4]), float(xm[5]))

    def advance(self, u_m: float, u_t: float) -> Measurement:
        """Apply (u_m, u_t) over [t_k, t_{k+1}); the measurement at t_{k+1}."""
        cfg = self.cfg
        a_m, a_t, status = plant_period(self.k, u_m, u_t, self.x, self.p, cfg.dt, cfg.substeps,
                                        self.opts, self.noisy, self.scratch)
        if status != L.STATUS_OK:
            raise RuntimeError(f"virtual plant diverged at t = {(self.k + 1) * cfg.dt:.6g} s")
        self.applied = (a_m, a_t)
        self.k += 1
        plant_sense(self.k, self.x, self.reference, cfg.dt, self.opts, self.noisy,
                    self.scratch)
        return self.measurement()
