"""Reference solutions with SciPy's ``solve_ivp``, for accuracy checks of the compiled loop.

Two questions are kept apart:

* ``integrate_holds``: the integrator. The controller is sampled at t_k exactly as in
  the compiled loop (the loop's own ``step.held_command``: same sensors, reference
  sampling, controller and zero-order hold) and each hold interval
  [t_k, t_{k+1}] is integrated by an adaptive solver at tight tolerance. Comparing with
  ``simulate`` isolates the RK4 error.
* ``integrate_continuous``: the sampling. The controller is evaluated at every
  right-hand-side call (no hold), so comparing with ``simulate`` measures what sampling
  at dt costs.

Both call the same compiled kernels as the simulator (plant, controller, reference);
Coulomb friction's sgn makes the right-hand side discontinuous, so the adaptive solver
shortens its steps at velocity reversals but stays correct.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from twinrotor.config import SimulationConfig
from twinrotor.control.base import STATUS_MESSAGES, ControllerError
from twinrotor.control.dispatch import DIAG_SIZE, controller_step
from twinrotor.model.plant import apply_stops, plant_rhs, saturate
from twinrotor.references import REANCHOR_STEPS, reference_kernel, reference_on_grid
from twinrotor.simulation.layout import N_OPTIONS, OPT_SEED
from twinrotor.simulation.run import kernel_inputs
from twinrotor.simulation.step import SCRATCH_PHASORS, SCRATCH_REF, held_command, new_scratch

__all__ = ["integrate_continuous", "integrate_holds"]


@njit(cache=True)
def _prime_reference(reference, k0, dt, scratch) -> None:
    """Advance the reference phasors from the last anchor before k0 up to k0 - 1."""
    ref_kind, ref_vec = reference
    for k in range(k0 - k0 % REANCHOR_STEPS, k0):
        reference_on_grid(ref_kind, k, dt, ref_vec, scratch[SCRATCH_PHASORS],
                          scratch[SCRATCH_REF])


@njit(cache=True)
def _control(t, x, ctrl_kind, gains, p_ctrl, cstate, ref_kind, ref_vec, dt, u_max):
    ref = np.empty(6)
    diag = np.empty(DIAG_SIZE)
    reference_kernel(ref_kind, t, ref_vec, ref)
    u_m, u_t, status = controller_step(ctrl_kind, t, x, ref, gains, p_ctrl, cstate, dt, diag)
    return saturate(u_m, u_max), saturate(u_t, u_max), status


@njit(cache=True)
def _held_rhs(x, u_m, u_t, p):
    out = np.empty(6)
    plant_rhs(x, u_m, u_t, p, 0.0, 0.0, out)
    return out


@njit(cache=True)
def _continuous_rhs(t, x, p, ctrl_kind, gains, p_ctrl, cstate, ref_kind, ref_vec, dt):
    # the plant saturates the voltage itself, so no limit is applied here
    u_m, u_t, status = _control(t, x, ctrl_kind, gains, p_ctrl, cstate, ref_kind, ref_vec,
                                dt, np.inf)
    out = np.empty(6)
    plant_rhs(x, u_m, u_t, p, 0.0, 0.0, out)
    return out, status


def _held_rhs_ivp(_t: float, y: np.ndarray, u_m: float, u_t: float, p: np.ndarray
                  ) -> np.ndarray:
    return _held_rhs(y, u_m, u_t, p)


def _vectors(cfg: SimulationConfig):
    c = cfg.controller
    return (cfg.params.to_vector(), c.kind, c.gains_vector(), c.params_vector(),
            c.initial_state(), cfg.reference.kind, cfg.reference.to_vector())


def integrate_holds(cfg: SimulationConfig, x0: np.ndarray, t0: float, t1: float,
                    rtol: float = 1e-10, atol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """States at the sampling instants t0, t0 + dt, ..., t1 with the controller held over
    each interval and every interval integrated by DOP853 at (rtol, atol).

    ``t0`` must be a sampling instant; the controller must be stateless or its state is
    the design's initial state at t0. Returns (times, states).
    """
    p, controller, reference, _ = kernel_inputs(cfg)
    opts = np.zeros(N_OPTIONS)
    opts[OPT_SEED] = -1.0
    scratch = new_scratch(0)
    k0 = round(t0 / cfg.dt)
    _prime_reference(reference, k0, cfg.dt, scratch)
    n = round((t1 - t0) / cfg.dt)
    times = t0 + cfg.dt * np.arange(n + 1)
    states = np.empty((n + 1, 6))
    x = np.array(x0, dtype=np.float64)
    for k, t in enumerate(times):
        states[k] = x
        if k == n:
            break
        u_m, u_t, status = held_command(k0 + k, x, p, controller, reference, cfg.dt, opts, False,
                                        scratch)
        if status:
            raise ControllerError(f"t = {t:.6g} s: {STATUS_MESSAGES[status]}")
        sol = solve_ivp(_held_rhs_ivp, (t, times[k + 1]), x, args=(u_m, u_t, p),
                        method="DOP853", rtol=rtol, atol=atol)
        x = np.ascontiguousarray(sol.y[:, -1])
        apply_stops(x, p)
    return times, states


def integrate_continuous(cfg: SimulationConfig, x0: np.ndarray, t0: float, t1: float,
                         rtol: float = 1e-10, atol: float = 1e-12,
                         ) -> tuple[np.ndarray, np.ndarray]:
    """States at t0, t0 + dt, ..., t1 with the controller evaluated continuously (no hold);
    the voltage saturates as in the plant. Returns (times, states)."""
    p, kind, gains, p_ctrl, cstate, ref_kind, ref_vec = _vectors(cfg)
    n = round((t1 - t0) / cfg.dt)
    times = t0 + cfg.dt * np.arange(n + 1)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        out, status = _continuous_rhs(t, y, p, kind, gains, p_ctrl, cstate, ref_kind,
                                      ref_vec, cfg.dt)
        if status:
            raise ControllerError(f"t = {t:.6g} s: {STATUS_MESSAGES[status]}")
        return out

    sol = solve_ivp(rhs, (t0, t1), np.asarray(x0, dtype=np.float64), method="DOP853",
                    rtol=rtol, atol=atol, t_eval=times)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return times, sol.y.T
