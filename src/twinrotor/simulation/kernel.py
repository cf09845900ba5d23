"""The compiled closed loop: reference -> measurement -> controller -> ZOH -> RK4 plant.

``run_kernel`` simulates one run and accumulates its metrics online (so that a batch of
thousands of long runs needs no full-rate traces); ``run_batch_kernel`` runs many in
parallel with ``prange``, each through the very same ``run_kernel`` (which is why a
batch is bit-for-bit equal to the same runs made one by one).

Timing: the controller is sampled at t_k = k dt, k = 0..n_steps, its (delayed,
saturated) voltage held over [t_k, t_{k+1}) while the plant advances by ``substeps``
classic RK4 steps of dt/substeps. Row k of the record holds the true state at t_k,
the reference at t_k, the voltage applied from t_k and the controller's diagnostics.
Metrics use the same samples (rectangle rule over k = 0..n_steps-1 for integrals).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from twinrotor.control.dispatch import DIAG_SIZE, controller_step
from twinrotor.model import layout as P
from twinrotor.model.plant import rk4_step, saturate
from twinrotor.references import MAX_SINES, reference_on_grid
from twinrotor.simulation.layout import (
    DIVERGENCE_LIMIT,
    N_METRICS,
    N_SIGNALS,
    OPT_BAND,
    OPT_DELAY_STEPS,
    OPT_NOISE_OMEGA,
    OPT_NOISE_PHI,
    OPT_NOISE_PSI,
    OPT_QUANT_PHI,
    OPT_QUANT_PSI,
    OPT_SEED,
    OPT_SETTLE_TIME,
    OPT_TAU_PHI,
    OPT_TAU_PSI,
    OPT_TAU_STD,
    STATUS_DIVERGED,
)


@njit(cache=True, error_model="numpy")
def _quantize(value: float, resolution: float) -> float:
    if resolution > 0.0:
        return resolution * math.floor(value / resolution + 0.5)
    return value


@njit(cache=True, error_model="numpy")
def _measure(x, opts, noisy: bool, xm) -> None:
    for i in range(6):
        xm[i] = x[i]
    if noisy:
        xm[0] += opts[OPT_NOISE_PSI] * np.random.standard_normal()
        xm[1] += opts[OPT_NOISE_PHI] * np.random.standard_normal()
        xm[4] += opts[OPT_NOISE_OMEGA] * np.random.standard_normal()
        xm[5] += opts[OPT_NOISE_OMEGA] * np.random.standard_normal()
    xm[0] = _quantize(xm[0], opts[OPT_QUANT_PSI])
    xm[1] = _quantize(xm[1], opts[OPT_QUANT_PHI])


@njit(cache=True, error_model="numpy")
def _accumulate(acc, k: int, t: float, x, ref, u_m: float, u_t: float, u_max: float,
                settle: float, band: float) -> None:
    # acc layout per axis a (base 8a): sum e^2, max|e|, sum e^2 settled, n settled,
    # max|e| settled, sum|e|, first in band, last out of band; per input (base 16+4j):
    # peak |u|, sum u^2, count of samples at the limit, unused
    for a in range(2):
        e = abs(x[a] - ref[a])
        b = 8 * a
        acc[b] += e * e
        acc[b + 1] = max(acc[b + 1], e)
        if t >= settle:
            acc[b + 2] += e * e
            acc[b + 3] += 1.0
            acc[b + 4] = max(acc[b + 4], e)
        acc[b + 5] += e
        if e < band:
            if math.isnan(acc[b + 6]):
                acc[b + 6] = t
        else:
            acc[b + 7] = k
    for j in range(2):
        u = u_m if j == 0 else u_t
        b = 16 + 4 * j
        acc[b] = max(acc[b], abs(u))
        acc[b + 1] += u * u
        if abs(u) >= u_max:
            acc[b + 2] += 1.0


@njit(cache=True, error_model="numpy")
def _finish_metrics(acc, n_samples: int, dt: float, metrics) -> None:
    for a in range(2):
        b = 8 * a
        m = 8 * a
        metrics[m] = math.sqrt(acc[b] / n_samples)
        metrics[m + 1] = acc[b + 1]
        metrics[m + 2] = math.sqrt(acc[b + 2] / acc[b + 3]) if acc[b + 3] > 0 else np.nan
        metrics[m + 3] = acc[b + 4] if acc[b + 3] > 0 else np.nan
        metrics[m + 4] = acc[b + 5] * dt
        metrics[m + 5] = acc[b] * dt
        metrics[m + 6] = acc[b + 6]
        last_out = acc[b + 7]
        if last_out < 0:
            metrics[m + 7] = 0.0
        elif last_out >= n_samples - 1:
            metrics[m + 7] = np.nan  # still outside the band at the end
        else:
            metrics[m + 7] = (last_out + 1) * dt
    for j in range(2):
        b = 16 + 4 * j
        metrics[b] = acc[b]
        metrics[b + 1] = math.sqrt(acc[b + 1] / n_samples)
        metrics[b + 2] = acc[b + 2] / n_samples
        metrics[b + 3] = acc[b + 1] * dt


@njit(cache=True, error_model="numpy")
def run_kernel(x, p, ctrl_kind, gains, p_ctrl, cstate, ref_kind, ref_vec, dt, n_steps,
               substeps, record_every, opts, record, metrics):
    """Simulate one run in place on state ``x`` (final state on return).

    Returns (status, step): status 0 on success, a controller status, or
    STATUS_DIVERGED with the step after which the state stopped being finite (then
    ``x`` holds that state). ``record`` needs n_steps // record_every + 1 rows when
    record_every > 0.
    """
    ref = np.empty(6)
    phasors = np.empty((2 * MAX_SINES, 4))
    xm = np.empty(6)
    diag = np.full(DIAG_SIZE, np.nan)
    work = np.empty((5, 6))
    acc = np.zeros(24)
    acc[6] = np.nan
    acc[14] = np.nan
    acc[7] = -1.0
    acc[15] = -1.0
    delay = int(opts[OPT_DELAY_STEPS])
    queue = np.zeros((delay + 1, 2))
    noisy = opts[OPT_SEED] >= 0.0
    if noisy:
        np.random.seed(int(opts[OPT_SEED]))
    u_max = p[P.u_max]
    settle = opts[OPT_SETTLE_TIME]
    band = opts[OPT_BAND]
    h = dt / substeps
    for k in range(n_steps + 1):
        t = k * dt
        reference_on_grid(ref_kind, k, dt, ref_vec, phasors, ref)
        _measure(x, opts, noisy, xm)
        raw_m, raw_t, status = controller_step(ctrl_kind, t, xm, ref, gains, p_ctrl, cstate,
                                               dt, diag)
        if status != 0:
            return status, k
        slot = k % (delay + 1)
        queue[slot, 0] = raw_m
        queue[slot, 1] = raw_t
        applied = (k - delay) % (delay + 1)
        cmd_m = queue[applied, 0] if k >= delay else 0.0
        cmd_t = queue[applied, 1] if k >= delay else 0.0
        u_m = saturate(cmd_m, u_max)
        u_t = saturate(cmd_t, u_max)
        if record_every > 0 and k % record_every == 0:
            row = record[k // record_every]
            row[0] = t
            for i in range(6):
                row[1 + i] = x[i]
            for i in range(4):
                row[7 + i] = ref[i]
            row[11] = diag[0]
            row[12] = diag[1]
            row[13] = u_m
            row[14] = u_t
            row[15] = diag[2]
            row[16] = diag[3]
        if k == n_steps:
            break
        _accumulate(acc, k, t, x, ref, u_m, u_t, u_max, settle, band)
        tau_psi = opts[OPT_TAU_PSI]
        tau_phi = opts[OPT_TAU_PHI]
        if noisy and opts[OPT_TAU_STD] > 0.0:
            tau_psi += opts[OPT_TAU_STD] * np.random.standard_normal()
            tau_phi += opts[OPT_TAU_STD] * np.random.standard_normal()
        for _ in range(substeps):
            rk4_step(x, u_m, u_t, p, tau_psi, tau_phi, h, work)
        for i in range(6):
            if not abs(x[i]) < DIVERGENCE_LIMIT:
                return STATUS_DIVERGED, k + 1
    _finish_metrics(acc, n_steps, dt, metrics)
    return 0, n_steps


@njit(cache=True, parallel=True, error_model="numpy")
def run_batch_kernel(x0, p, ctrl_kind, gains, p_ctrl, cstate0, ref_kind, ref_vec, dt,
                     n_steps, substeps, record_every, opts, record, metrics, x_final, status):
    """``run_kernel`` for each row of the 2-D inputs, in parallel over runs."""
    for r in prange(x0.shape[0]):
        x = x0[r].copy()
        cstate = cstate0[r].copy()
        rec = record[r] if record_every > 0 else record[0]
        st, step = run_kernel(x, p[r], ctrl_kind, gains[r], p_ctrl[r], cstate, ref_kind,
                              ref_vec[r], dt, n_steps, substeps, record_every, opts[r], rec,
                              metrics[r])
        status[r, 0] = st
        status[r, 1] = step
        x_final[r] = x


__all__ = ["N_METRICS", "N_SIGNALS", "run_batch_kernel", "run_kernel"]
