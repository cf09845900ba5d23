"""The compiled run: ``closed_loop_period`` over the whole time grid, metrics online.

``run_kernel`` simulates one run and accumulates its metrics online (so that a batch of
thousands of long runs needs no full-rate traces); ``run_batch_kernel`` runs many in
parallel with ``prange``, each through the very same ``run_kernel`` (which is why a
batch is bit-for-bit equal to the same runs made one by one). ``run_kernel`` is one
``run_span`` over all samples; a long run is the same spans one after another, carrying
``start_run``'s buffers between them, its record handed out chunk by chunk
(``simulation.run.simulate_streamed``), and equals the run of one call bit for bit.

Timing: the controller is sampled at t_k = k dt, k = 0..n_steps, and one period of the
loop is ``step.closed_loop_period``. Row k of the record holds the true state at t_k,
the reference at t_k, the voltage applied from t_k and the controller's diagnostics.
Metrics use the same samples (rectangle rule over k = 0..n_steps-1 for integrals).

Argument groups (tuples, so that a feature adds a field, not a positional argument):
``controller`` = (law, gains, nominal parameter vector, internal state), ``law`` a
``control.dispatch.Law``: the kernels are compiled for its kind only,
``reference`` = (kind, vector), ``timing`` = (dt, n_steps, substeps),
``output`` = (record_every, record, metrics).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from twinrotor.model import layout as P
from twinrotor.model.jit import leaf_kernel
from twinrotor.simulation.layout import (
    N_METRICS,
    N_SIGNALS,
    OPT_BAND,
    OPT_DELAY_STEPS,
    OPT_SEED,
    OPT_SETTLE_TIME,
    STATUS_DIVERGED,
    STATUS_OK,
)
from twinrotor.simulation.online_metrics import accumulate, finish_metrics, new_accumulators
from twinrotor.simulation.step import (
    SCRATCH_ROW,
    closed_loop_period,
    new_scratch,
    same_vector,
    seed_noise,
)


@njit(cache=True, error_model="numpy")
def start_run(opts):
    """What a run carries from one span to the next, before its first sample: (scratch
    buffers of ``step.new_scratch``: delay line, estimator memory, reference phasors, ...;
    metric accumulators). Seeds numba's generator when the run is noisy."""
    scratch = new_scratch(int(opts[OPT_DELAY_STEPS]))
    if opts[OPT_SEED] >= 0.0:
        seed_noise(int(opts[OPT_SEED]))
    return scratch, new_accumulators()


@njit(cache=True, error_model="numpy", nogil=True)  # trajectory files are written meanwhile
def run_span(k0, k1, x, p, controller, reference, timing, opts, record_every, record, carry):
    """Samples k0 <= k < k1 (at most n_steps + 1) of a run, in place on ``x``, the
    controller's internal state and ``carry`` (from ``start_run``).

    Spans 0..k1, k1..k2, ..., ..n_steps + 1 in order give the run of one call bit for bit:
    every state of the loop is in ``x``, the controller tuple and ``carry``, and the noise
    comes from numba's generator, seeded once by ``start_run`` and never again, so the
    spans must run in one thread with no other noisy run in between. The row of sample k
    (k % record_every == 0) is ``record[k // record_every - ceil(k0 / record_every)]``;
    record_every = 0 records nothing. Returns (status, step) as ``run_kernel``.
    """
    scratch, acc = carry
    return span_loop(k0, k1, x, p, controller, reference, timing, opts, record_every, record,
                     scratch, acc)


@leaf_kernel
def span_loop(k0, k1, x, p, controller, reference, timing, opts, record_every, record, scratch,
              acc):
    """The loop of ``run_span`` over ``closed_loop_period``, a leaf kernel (no reference
    counting): the period's kernels are inlined into it (``model.jit.inline_kernel``), so
    a sample makes no call that passes the scratch tuple's ~60 array fields on the stack.
    """
    dt, n_steps, substeps = timing
    noisy = opts[OPT_SEED] >= 0.0
    u_max = p[P.u_max]
    settle = opts[OPT_SETTLE_TIME]
    band = opts[OPT_BAND]
    shares_params = same_vector(p, controller[2])
    # the next recorded sample and its row, counted (no integer division per sample)
    next_k = -(-k0 // record_every) * record_every if record_every > 0 else k1
    next_row = 0
    for k in range(k0, k1):
        if k == next_k:
            row = record[next_row]
            next_row += 1
            next_k += record_every
        else:
            row = scratch[SCRATCH_ROW]
        status = closed_loop_period(k, x, p, controller, reference, dt, substeps, opts, noisy,
                                    scratch, row, k < n_steps, shares_params)
        if status != STATUS_OK:
            return status, k + 1 if status == STATUS_DIVERGED else k
        if k < n_steps:
            accumulate(acc, k, row, u_max, settle, band)
    return STATUS_OK, k1


@njit(cache=True, error_model="numpy")
def run_kernel(x, p, controller, reference, timing, opts, output):
    """Simulate one run in place on state ``x`` (final state on return).

    Returns (status, step): status 0 on success, a controller status (``step`` = the
    sample k at which it failed), or STATUS_DIVERGED with the step after which the state
    stopped being finite (then ``x`` holds that state). ``record`` needs
    n_steps // record_every + 1 rows when record_every > 0. The run is one ``run_span``
    over all samples.
    """
    dt, n_steps, _ = timing
    record_every, record, metrics = output
    carry = start_run(opts)
    # k0 as an int64, not the literal 0: the same compiled run_span as a call from Python
    status, step = run_span(np.int64(0), n_steps + 1, x, p, controller, reference, timing, opts,
                            record_every, record, carry)
    if status != STATUS_OK:
        return status, step
    finish_metrics(carry[1], n_steps, dt, metrics)
    return STATUS_OK, n_steps


@njit(cache=True, error_model="numpy")
def _batch_run(r, x0, p, law, gains, p_ctrl, cstate0, ref_kind, ref_vec, timing,
               record_every, opts, record, metrics, x_final, status):
    """Row r of a batch (``run_batch_kernel``'s arguments)."""
    x = x0[r].copy()
    cstate = cstate0[r].copy()
    rec = record[r] if record_every > 0 else record[0]
    st, step = run_kernel(x, p[r], (law, gains[r], p_ctrl[r], cstate),
                          (ref_kind, ref_vec[r]), timing, opts[r],
                          (record_every, rec, metrics[r]))
    status[r, 0] = st
    status[r, 1] = step
    x_final[r] = x


@njit(cache=True, parallel=True, error_model="numpy", nogil=True)  # Ctrl-C: batch._interruptible
def run_batch_kernel(x0, p, law, gains, p_ctrl, cstate0, ref_kind, ref_vec, timing,
                     record_every, opts, record, metrics, x_final, status):
    """``run_kernel`` for each row of the 2-D inputs, in parallel over runs (``law``: a
    ``control.dispatch.Law``, shared)."""
    for r in prange(x0.shape[0]):
        _batch_run(r, x0, p, law, gains, p_ctrl, cstate0, ref_kind, ref_vec, timing,
                   record_every, opts, record, metrics, x_final, status)


@njit(cache=True, error_model="numpy", nogil=True)
def run_batch_serial(x0, p, law, gains, p_ctrl, cstate0, ref_kind, ref_vec, timing,
                     record_every, opts, record, metrics, x_final, status):
    """``run_batch_kernel`` on the calling thread alone, outside numba's threading layer:
    several of these may run at once, one per Python thread (``montecarlo.engine``)."""
    for r in range(x0.shape[0]):
        _batch_run(r, x0, p, law, gains, p_ctrl, cstate0, ref_kind, ref_vec, timing,
                   record_every, opts, record, metrics, x_final, status)


__all__ = ["N_METRICS", "N_SIGNALS", "run_batch_kernel", "run_batch_serial", "run_kernel",
           "run_span", "start_run"]
