"""Compiled step of the TRMS environments: ZOH action, RK4 substeps, reference, reward.

``env_step`` advances one environment by one control period in place, through the
closed loop's own plant period (``twinrotor.simulation.step.hold``): the saturated
voltage is held over [t_k, t_{k+1}), the plant makes ``substeps`` RK4 steps of
h = dt/substeps (stop impacts included), and the reference is
sampled at t_{k+1} = (k + 1) dt (a product, not a running sum, so long episodes do
not drift). ``env_step_batch`` runs it over a batch with ``prange``.
"""

from __future__ import annotations

import math

from numba import njit, prange

from twinrotor.gym.config import (
    CFG_ACTION_SCALE,
    CFG_DT,
    CFG_STOP_PENALTY,
    CFG_SUBSTEPS,
    CFG_TERMINATE,
    CFG_W_PHI,
    CFG_W_PSI,
    CFG_W_U,
)
from twinrotor.model import layout as P
from twinrotor.model.plant import NO_TERMS, saturate
from twinrotor.references import reference_kernel
from twinrotor.simulation.step import hold

#: ``env_step`` status codes
RUNNING, AT_STOP, DIVERGED = 0, 1, 2


@njit(cache=True, _nrt=False)
def observe(x, ref_kind: int, ref_vec, t: float, low, high, ref, obs) -> None:
    """obs = clip([x, q*(t), dq*(t), ddq*(t)], low, high); ``ref`` receives the sample."""
    reference_kernel(ref_kind, t, ref_vec, ref)
    for i in range(6):
        obs[i] = x[i]
        obs[6 + i] = ref[i]
    for i in range(12):
        v = obs[i]
        if not math.isfinite(v):
            obs[i] = 0.0
        elif v < low[i]:
            obs[i] = low[i]
        elif v > high[i]:
            obs[i] = high[i]


@njit(cache=True, _nrt=False)
def env_step(x, a_m: float, a_t: float, p, ref_kind: int, ref_vec, k: int, cfg, low, high,
             ref, obs, u):
    """One control period from t_k = k dt, in place on ``x``; returns (reward, status).

    ``a_m, a_t``: action (scaled by ``cfg[CFG_ACTION_SCALE]`` into volts, then saturated
    at +-u_max); ``u`` receives the applied voltages. On return ``obs`` holds the
    observation at t_{k+1}. Status: RUNNING, AT_STOP (psi or phi on a stop and
    ``cfg[CFG_TERMINATE]`` set) or DIVERGED (non-finite state; always terminal).
    """
    dt = cfg[CFG_DT]
    substeps = int(cfg[CFG_SUBSTEPS])
    u_max = p[P.u_max]
    u_m = saturate(a_m * cfg[CFG_ACTION_SCALE], u_max)
    u_t = saturate(a_t * cfg[CFG_ACTION_SCALE], u_max)
    u[0] = u_m
    u[1] = u_t
    hold(x, u_m, u_t, p, 0.0, 0.0, dt / substeps, substeps, 0, NO_TERMS, False)
    observe(x, ref_kind, ref_vec, (k + 1) * dt, low, high, ref, obs)
    e_psi = x[0] - ref[0]
    e_phi = x[1] - ref[1]
    reward = -(cfg[CFG_W_PSI] * e_psi * e_psi + cfg[CFG_W_PHI] * e_phi * e_phi)
    reward -= cfg[CFG_W_U] * ((u_m / u_max) ** 2 + (u_t / u_max) ** 2)
    status = RUNNING
    for i in range(6):
        if not math.isfinite(x[i]):
            status = DIVERGED
    if status == RUNNING and cfg[CFG_TERMINATE] != 0.0:
        on_psi_stop = x[0] <= p[P.psi_min] or x[0] >= p[P.psi_max]
        on_phi_stop = x[1] <= p[P.phi_min] or x[1] >= p[P.phi_max]
        if on_psi_stop or on_phi_stop:
            status = AT_STOP
    if status != RUNNING:
        reward = -cfg[CFG_STOP_PENALTY] if status == DIVERGED else reward - cfg[CFG_STOP_PENALTY]
    return reward, status


@njit(cache=True, _nrt=False)
def _batch_row(i, X, A, Pv, ref_kind, REF, K, restart, max_steps, cfg, low, high, REFS, OBS,
               U, reward, status, terminated, truncated) -> None:
    if restart[i]:  # next-step autoreset: the vector env resets this row in Python
        reward[i] = 0.0
        status[i] = RUNNING
        terminated[i] = False
        truncated[i] = False
        return
    r, s = env_step(X[i], A[i, 0], A[i, 1], Pv[i], ref_kind[i], REF[i], K[i], cfg, low, high,
                    REFS[i], OBS[i], U[i])
    K[i] += 1
    reward[i] = r
    status[i] = s
    terminated[i] = s != RUNNING
    truncated[i] = s == RUNNING and K[i] >= max_steps


@njit(cache=True, parallel=True)
def env_step_batch(X, A, Pv, ref_kind, REF, K, restart, max_steps, cfg, low, high, REFS, OBS,
                   U, reward, status, terminated, truncated) -> None:
    """``env_step`` for every row i not flagged ``restart``, in parallel (``prange``).

    K[i] is row i's step index (incremented); ``truncated[i]`` is set when it reaches
    ``max_steps`` without terminating. Rows flagged ``restart`` get reward 0 and no
    flags, their state untouched (the vector env resets them in Python).
    """
    for i in prange(X.shape[0]):
        _batch_row(i, X, A, Pv, ref_kind, REF, K, restart, max_steps, cfg, low, high, REFS,
                   OBS, U, reward, status, terminated, truncated)


@njit(cache=True)
def env_step_batch_serial(X, A, Pv, ref_kind, REF, K, restart, max_steps, cfg, low, high,
                          REFS, OBS, U, reward, status, terminated, truncated) -> None:
    """``env_step_batch`` on one thread: faster for small batches or a loaded machine."""
    for i in range(X.shape[0]):
        _batch_row(i, X, A, Pv, ref_kind, REF, K, restart, max_steps, cfg, low, high, REFS,
                   OBS, U, reward, status, terminated, truncated)
