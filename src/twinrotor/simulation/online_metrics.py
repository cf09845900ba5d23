"""Metrics accumulated online, one record row at a time (compiled).

The definitions are those of ``twinrotor.metrics`` (which computes them from a full
record with NumPy and serves as the independent check): per axis the RMS and maximum of
|e| = |q - q*| over the run and after ``settle_time``, IAE and ISE by the rectangle rule,
the first time inside ``band`` and the time from which it stays inside; per input the
peak, RMS, share of samples at the limit and the energy sum u^2 dt. Samples are rows
k = 0..n-1 (the last row, the final state, is not a sample of a hold interval).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from twinrotor.model.jit import leaf_kernel
from twinrotor.simulation.layout import (
    ACC_AXIS_STRIDE,
    ACC_INPUT0,
    ACC_INPUT_STRIDE,
    ACC_K_LAST_OUT,
    ACC_MAX_E,
    ACC_MAX_E_SETTLED,
    ACC_N_SATURATED,
    ACC_N_SETTLED,
    ACC_PEAK_U,
    ACC_SUM_ABS_E,
    ACC_SUM_E2,
    ACC_SUM_E2_SETTLED,
    ACC_SUM_U2,
    ACC_T_ENTER,
    COL_REF,
    COL_STATE,
    COL_T,
    COL_U_M,
    MET_AXIS0,
    MET_AXIS_STRIDE,
    MET_ENERGY,
    MET_IAE,
    MET_INPUT0,
    MET_INPUT_STRIDE,
    MET_ISE,
    MET_MAX,
    MET_MAX_SETTLED,
    MET_PEAK,
    MET_RMS,
    MET_RMS_SETTLED,
    MET_SAT_FRACTION,
    MET_T_ENTER,
    MET_T_SETTLE,
    MET_U_RMS,
    N_ACC,
)


@njit(cache=True, error_model="numpy")
def new_accumulators():
    """Accumulators before the first sample (t_enter unknown, never outside the band)."""
    acc = np.zeros(N_ACC)
    for a in range(2):
        acc[a * ACC_AXIS_STRIDE + ACC_T_ENTER] = np.nan
        acc[a * ACC_AXIS_STRIDE + ACC_K_LAST_OUT] = -1.0
    return acc


@leaf_kernel
def accumulate(acc, k: int, row, u_max: float, settle: float, band: float) -> None:
    """Add sample ``k`` (a record row: t, state, reference, applied voltage) to ``acc``."""
    t = row[COL_T]
    for a in range(2):
        e = abs(row[COL_STATE + a] - row[COL_REF + a])
        b = a * ACC_AXIS_STRIDE
        acc[b + ACC_SUM_E2] += e * e
        acc[b + ACC_MAX_E] = max(acc[b + ACC_MAX_E], e)
        if t >= settle:
            acc[b + ACC_SUM_E2_SETTLED] += e * e
            acc[b + ACC_N_SETTLED] += 1.0
            acc[b + ACC_MAX_E_SETTLED] = max(acc[b + ACC_MAX_E_SETTLED], e)
        acc[b + ACC_SUM_ABS_E] += e
        if e < band:
            if math.isnan(acc[b + ACC_T_ENTER]):
                acc[b + ACC_T_ENTER] = t
        else:
            acc[b + ACC_K_LAST_OUT] = k
    for j in range(2):
        u = row[COL_U_M + j]
        b = ACC_INPUT0 + j * ACC_INPUT_STRIDE
        acc[b + ACC_PEAK_U] = max(acc[b + ACC_PEAK_U], abs(u))
        acc[b + ACC_SUM_U2] += u * u
        if abs(u) >= u_max:
            acc[b + ACC_N_SATURATED] += 1.0


@njit(cache=True, error_model="numpy")
def finish_metrics(acc, n_samples: int, dt: float, metrics) -> None:
    """Write the metrics of ``layout.METRICS`` from the accumulators of n samples."""
    for a in range(2):
        b = a * ACC_AXIS_STRIDE
        m = MET_AXIS0 + a * MET_AXIS_STRIDE
        n_settled = acc[b + ACC_N_SETTLED]
        metrics[m + MET_RMS] = math.sqrt(acc[b + ACC_SUM_E2] / n_samples)
        metrics[m + MET_MAX] = acc[b + ACC_MAX_E]
        metrics[m + MET_RMS_SETTLED] = (
            math.sqrt(acc[b + ACC_SUM_E2_SETTLED] / n_settled) if n_settled > 0 else np.nan
        )
        metrics[m + MET_MAX_SETTLED] = acc[b + ACC_MAX_E_SETTLED] if n_settled > 0 else np.nan
        metrics[m + MET_IAE] = acc[b + ACC_SUM_ABS_E] * dt
        metrics[m + MET_ISE] = acc[b + ACC_SUM_E2] * dt
        metrics[m + MET_T_ENTER] = acc[b + ACC_T_ENTER]
        last_out = acc[b + ACC_K_LAST_OUT]
        if last_out < 0:
            metrics[m + MET_T_SETTLE] = 0.0
        elif last_out >= n_samples - 1:
            metrics[m + MET_T_SETTLE] = np.nan  # still outside the band at the end
        else:
            metrics[m + MET_T_SETTLE] = (last_out + 1) * dt
    for j in range(2):
        b = ACC_INPUT0 + j * ACC_INPUT_STRIDE
        m = MET_INPUT0 + j * MET_INPUT_STRIDE
        metrics[m + MET_PEAK] = acc[b + ACC_PEAK_U]
        metrics[m + MET_U_RMS] = math.sqrt(acc[b + ACC_SUM_U2] / n_samples)
        metrics[m + MET_SAT_FRACTION] = acc[b + ACC_N_SATURATED] / n_samples
        metrics[m + MET_ENERGY] = acc[b + ACC_SUM_U2] * dt
