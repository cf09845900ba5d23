"""The batch in SIMD lanes: ``LANES`` runs advanced in lock-step by each thread.

``kernel.run_batch_kernel`` runs one closed loop after the other in each thread; the loop
is scalar code, so a core does one run's arithmetic at a time. Here a thread takes
``LANES`` runs at once and stores their signals side by side ("struct of arrays"): entry i
of run j of a group is ``W[i * LANES + j]``. Each phase of a period is then one loop over
the lanes, with the same kernels as the scalar loop (``step.measure``, the law,
``step.write_row``, ``rk4_stage``, ``accumulate``), each handed a strided view of its
lane (``lane_view``). LLVM vectorizes those loops: 4 runs per AVX2 instruction, 8 per
AVX-512 one (``wide_vectors``). The model's sin and cos are ``model.trig.sin_cos`` for
this reason (a call of the C library would stop the vectorizer).

Bit for bit the same runs as ``run_batch_kernel``: the same operations in the same order
on each run (SIMD arithmetic is IEEE arithmetic, and numba does not contract a * b + c
into FMA). ``tests/test_lanes.py`` checks it on runs that diverge, fail in the law, rest on
a stop or record their trajectories.

Which batches run in lanes (``lanes_apply``): runs without random draws (seed < 0), without
an input delay and with the exact rates (``[estimator] kind = "exact"``); the others keep
the scalar loop, which seeds one generator per run and keeps a delay line and estimator
memory per run.

Period k in lanes, for every run j of the group that is still running:
1. the reference sample (once for the group when its runs share the reference);
2. ``measure``, the law, saturation, the record row and the online metrics (one loop);
3. ``substeps`` RK4 steps (one loop each), then the divergence check.
A run that fails (a law status or a blown-up state) is written out at once and then
ignored: its lane keeps computing on whatever it holds, with no effect on the others.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import llvmlite.binding as llvm
import numba
import numpy as np
from numba import njit, prange, types
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

from twinrotor.control.dispatch import DIAG_SIZE, STATE_SIZE, lane_law_step
from twinrotor.model import layout as P
from twinrotor.model.jit import inline_kernel, leaf_kernel
from twinrotor.model.plant import rk4_finish, rk4_stage, saturate
from twinrotor.parameters import VECTOR_SIZE
from twinrotor.references import MAX_SINES, reference_on_grid
from twinrotor.simulation.layout import (
    N_ACC,
    N_OPTIONS,
    N_SIGNALS,
    OPT_BAND,
    OPT_DELAY_STEPS,
    OPT_EST_KIND,
    OPT_LOCK,
    OPT_SEED,
    OPT_SETTLE_TIME,
    STATUS_DIVERGED,
    STATUS_OK,
)
from twinrotor.simulation.online_metrics import accumulate, finish_metrics, new_accumulators
from twinrotor.simulation.step import disturbance, divergence_status, measure, write_row

# the accumulators inlined into the lanes' loop (a call would stop the vectorizer); the
# scalar loop calls ``accumulate`` itself, which the compile helper caches
_accumulate_inlined = inline_kernel(accumulate.py_func)

LANES = 32
"""Runs per group. LLVM vectorizes a loop with a runtime alias check only from 16
iterations on (shorter ones are treated as code-size critical); 32 is 8 AVX2 vectors or
4 AVX-512 ones."""

# read-only inputs of a group, ``R``: entry i of run j at (REGION + i) * LANES + j
R_P = 0  # plant parameter vector
R_PC = R_P + VECTOR_SIZE  # controller's nominal parameter vector
R_OPT = R_PC + VECTOR_SIZE  # options vector
R_GAINS = R_OPT + N_OPTIONS  # gains vector (its width last: it depends on the kind)
# read-write signals of a group, ``W``
W_X = 0  # true state
W_XM = W_X + 6  # measured state
W_REF = W_XM + 6  # reference sample [q*, dq*, ddq*]
W_DIAG = W_REF + 6  # controller diagnostics
W_CSTATE = W_DIAG + DIAG_SIZE  # controller's internal state
W_ROW = W_CSTATE + STATE_SIZE  # the record row of the sample
W_ACC = W_ROW + N_SIGNALS  # metric accumulators
W_U = W_ACC + N_ACC  # applied voltages (u_m, u_t)
W_STATUS = W_U + 2  # the law's status
W_STAGE = W_STATUS + 1  # the RK4 stage's derivative
W_STAGE_SUM = W_STAGE + 6  # k1 + 2 k2 + 2 k3 + k4 so far
W_SIZE = W_STAGE_SUM + 6


@intrinsic
def lane_view(typingctx, flat, region, lane, count):
    """``flat[(region + i) * LANES + lane]`` for i < count, as a 1-D array view (no copy).

    The stride is the constant LANES: the view's loads are affine in ``lane``, which the
    vectorizer needs (a slice ``flat[a::LANES]`` clamps its bounds, which hides that)."""
    view = types.Array(types.float64, 1, "A")

    def codegen(context, builder, signature, args):
        flat_arr = make_array(signature.args[0])(context, builder, args[0])
        intp = context.get_value_type(types.intp)
        start = builder.add(builder.mul(args[1], intp(LANES)), args[2])
        out = make_array(view)(context, builder)
        populate_array(out, data=builder.gep(flat_arr.data, [start]), shape=[args[3]],
                       strides=[intp(LANES * 8)], itemsize=intp(8), meminfo=None)
        return out._getvalue()

    return view(flat, types.intp, types.intp, types.intp), codegen


def lanes_apply(options: np.ndarray) -> bool:
    """Whether the runs with these option vectors (N, N_OPTIONS) can run in lanes."""
    return bool(np.all(options[:, OPT_SEED] < 0.0) and np.all(options[:, OPT_DELAY_STEPS] == 0)
                and np.all(options[:, OPT_EST_KIND] == 0))


@njit(cache=True, error_model="numpy")
def _load_group(lo, n, x0, p, p_ctrl, gains, opts, cstate0, R, W):
    """Lane j of the group takes run lo + j (the last run again past n: a padding lane)."""
    n_gains = gains.shape[1]
    for j in range(LANES):
        r = min(lo + j, n - 1)
        for i in range(VECTOR_SIZE):
            R[(R_P + i) * LANES + j] = p[r, i]
            R[(R_PC + i) * LANES + j] = p_ctrl[r, i]
        for i in range(N_OPTIONS):
            R[(R_OPT + i) * LANES + j] = opts[r, i]
        for i in range(n_gains):
            R[(R_GAINS + i) * LANES + j] = gains[r, i]
        for i in range(6):
            W[(W_X + i) * LANES + j] = x0[r, i]
        for i in range(DIAG_SIZE):
            W[(W_DIAG + i) * LANES + j] = np.nan
        for i in range(STATE_SIZE):
            W[(W_CSTATE + i) * LANES + j] = cstate0[r, i]
        acc = new_accumulators()
        for i in range(N_ACC):
            W[(W_ACC + i) * LANES + j] = acc[i]


@njit(cache=True, error_model="numpy")
def _references(k, dt, ref_kind, ref_vec, lo, n, shared, phasors, sample, W):
    """Phase 1: the reference sample at t_k into every lane."""
    for j in range(1 if shared else LANES):
        r = min(lo + j, n - 1)
        reference_on_grid(ref_kind, k, dt, ref_vec[r], phasors[j], sample)
        if shared:
            for i in range(6):
                for jj in range(LANES):
                    W[(W_REF + i) * LANES + jj] = sample[i]
        else:
            for i in range(6):
                W[(W_REF + i) * LANES + j] = sample[i]


@leaf_kernel  # no reference counting: a refcount call in the loop stops the vectorizer
def _control(k, dt, n_steps, law, n_gains, R, W):
    """Phase 2: sensing, the law and saturation (one loop over the lanes), the record row,
    then (before the last sample) the metrics. Three loops: LLVM does not vectorize the
    one that writes the row ("unsafe indirect dependence"), and would not vectorize the
    others with it."""
    t = k * dt
    for j in range(LANES):
        xm = lane_view(W, W_XM, j, 6)
        measure(lane_view(W, W_X, j, 6), lane_view(R, R_OPT, j, N_OPTIONS), False, xm)
        raw_m, raw_t, status = lane_law_step(
            law, t, xm, lane_view(W, W_REF, j, 6), lane_view(R, R_GAINS, j, n_gains),
            lane_view(R, R_PC, j, VECTOR_SIZE), lane_view(W, W_CSTATE, j, STATE_SIZE), dt,
            lane_view(W, W_DIAG, j, DIAG_SIZE))
        u_max = R[(R_P + P.u_max) * LANES + j]
        W[W_U * LANES + j] = saturate(raw_m, u_max)
        W[(W_U + 1) * LANES + j] = saturate(raw_t, u_max)
        W[W_STATUS * LANES + j] = status
    for j in range(LANES):
        write_row(k, W[W_U * LANES + j], W[(W_U + 1) * LANES + j], lane_view(W, W_X, j, 6), dt,
                  lane_view(R, R_OPT, j, N_OPTIONS), lane_view(W, W_XM, j, 6),
                  lane_view(W, W_REF, j, 6), lane_view(W, W_DIAG, j, DIAG_SIZE),
                  lane_view(W, W_ROW, j, N_SIGNALS))
    if k < n_steps:
        for j in range(LANES):
            opts = lane_view(R, R_OPT, j, N_OPTIONS)
            _accumulate_inlined(lane_view(W, W_ACC, j, N_ACC), k,
                                lane_view(W, W_ROW, j, N_SIGNALS), R[(R_P + P.u_max) * LANES + j],
                                opts[OPT_SETTLE_TIME], opts[OPT_BAND])


@leaf_kernel  # no reference counting: a refcount call in the loop stops the vectorizer
def _advance(h, substeps, R, W):
    """Phase 3: ``substeps`` RK4 steps of every lane, the voltage held: each stage one
    loop over the lanes (``rk4_stage``, as ``rk4_step`` makes them), then the update."""
    for _ in range(substeps):
        for stage in range(4):
            for j in range(LANES):
                opts = lane_view(R, R_OPT, j, N_OPTIONS)
                tau_psi, tau_phi = disturbance(opts, False)  # no draws in lanes
                x = lane_view(W, W_X, j, 6)
                d = lane_view(W, W_STAGE, j, 12)  # the stage's derivative, then the sum
                d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10], d[11] = (
                    rk4_stage(stage, h, x[0], x[1], x[2], x[3], x[4], x[5], d[0], d[1], d[2],
                              d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10], d[11],
                              W[W_U * LANES + j], W[(W_U + 1) * LANES + j],
                              lane_view(R, R_P, j, VECTOR_SIZE), tau_psi, tau_phi,
                              int(opts[OPT_LOCK])))
        for j in range(LANES):
            s = lane_view(W, W_STAGE_SUM, j, 6)
            rk4_finish(lane_view(W, W_X, j, 6), h, s[0], s[1], s[2], s[3], s[4], s[5],
                       lane_view(R, R_P, j, VECTOR_SIZE))


@njit(cache=True, error_model="numpy")
def _finish_lane(j, r, st, step, W, x_final, status):
    for i in range(6):
        x_final[r, i] = W[(W_X + i) * LANES + j]
    status[r, 0] = st
    status[r, 1] = step


@njit(cache=True, error_model="numpy")
def _run_group(lo, x0, p, law, gains, p_ctrl, cstate0, ref_kind, ref_vec, shared, timing,
               record_every, opts, record, metrics, x_final, status):
    """The runs lo .. lo + LANES - 1 (fewer at the end) of the batch, in lanes."""
    dt, n_steps, substeps = timing
    n = x0.shape[0]
    n_gains = gains.shape[1]
    R = np.empty((R_GAINS + n_gains) * LANES)
    W = np.zeros(W_SIZE * LANES)
    _load_group(lo, n, x0, p, p_ctrl, gains, opts, cstate0, R, W)
    running = np.zeros(LANES, dtype=np.bool_)
    for j in range(min(LANES, n - lo)):
        running[j] = True
    phasors = np.empty((LANES, 2 * MAX_SINES, 4))
    sample = np.empty(6)
    h = dt / substeps
    for k in range(n_steps + 1):
        _references(k, dt, ref_kind, ref_vec, lo, n, shared, phasors, sample, W)
        _control(k, dt, n_steps, law, n_gains, R, W)
        for j in range(LANES):
            if running[j] and W[W_STATUS * LANES + j] != STATUS_OK:
                _finish_lane(j, lo + j, int(W[W_STATUS * LANES + j]), k, W, x_final, status)
                running[j] = False
            elif running[j] and record_every > 0 and k % record_every == 0:
                for c in range(N_SIGNALS):
                    record[lo + j, k // record_every, c] = W[(W_ROW + c) * LANES + j]
        if k == n_steps or not running.any():  # the end, or every run has failed
            break
        _advance(h, substeps, R, W)
        for j in range(LANES):
            if running[j] and divergence_status(lane_view(W, W_X, j, 6)) != STATUS_OK:
                _finish_lane(j, lo + j, STATUS_DIVERGED, k + 1, W, x_final, status)
                running[j] = False
    for j in range(LANES):
        if running[j]:
            _finish_lane(j, lo + j, STATUS_OK, n_steps, W, x_final, status)
            finish_metrics(lane_view(W, W_ACC, j, N_ACC), n_steps, dt, metrics[lo + j])


@njit(cache=True, parallel=True, error_model="numpy", nogil=True)  # Ctrl-C: batch._interruptible
def run_lanes_kernel(x0, p, law, gains, p_ctrl, cstate0, ref_kind, ref_vec, shared, timing,
                     record_every, opts, record, metrics, x_final, status):
    """``kernel.run_batch_kernel`` (same arguments, plus ``shared``: every run has the same
    reference vector) in groups of LANES runs, the groups in parallel."""
    n_groups = (x0.shape[0] + LANES - 1) // LANES
    for g in prange(n_groups):
        _run_group(g * LANES, x0, p, law, gains, p_ctrl, cstate0, ref_kind, ref_vec, shared,
                   timing, record_every, opts, record, metrics, x_final, status)


@njit(cache=True, error_model="numpy", nogil=True)
def run_lanes_serial(x0, p, law, gains, p_ctrl, cstate0, ref_kind, ref_vec, shared, timing,
                     record_every, opts, record, metrics, x_final, status):
    """``run_lanes_kernel`` on the calling thread alone, outside numba's threading layer
    (``kernel.run_batch_serial``)."""
    for g in range((x0.shape[0] + LANES - 1) // LANES):
        _run_group(g * LANES, x0, p, law, gains, p_ctrl, cstate0, ref_kind, ref_vec, shared,
                   timing, record_every, opts, record, metrics, x_final, status)


@contextmanager
def wide_vectors() -> Iterator[None]:
    """Compile with 8 doubles a vector where the CPU has AVX-512 (else LLVM's choice).

    LLVM's cost model prefers 256-bit vectors on AVX-512 CPUs; measured on this project's
    2-core Xeon, one RK4 stage of 32 lanes takes 36-38 ns a lane with 4 doubles a vector
    and 19.5 ns with 8. The width is LLVM's ``-force-vector-width`` option, which is global
    to the process: it is set for the compilation of the lane kernels and put back to 0
    (LLVM's own choice) after. Results do not depend on it: the lanes are independent
    element-wise arithmetic, the same IEEE operations at any width."""
    width = 8 if llvm.get_host_cpu_features().get("avx512f") else 0
    if width:
        llvm.set_option("", f"-force-vector-width={width}")
    try:
        yield
    finally:
        if width:
            llvm.set_option("", "-force-vector-width=0")


@contextmanager
def _quiet_llvm() -> Iterator[None]:
    """Mute the C-level stderr: with a forced width, LLVM prints a remark for every loop of
    the kernels it does not vectorize (the scalar bookkeeping loops), which is noise."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to mute
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def run_lanes(*args, serial: bool = False) -> None:
    """``run_lanes_kernel(*args)`` (``serial``: ``run_lanes_serial``); a first call for
    these argument types compiles it (or loads it from numba's cache) under
    ``wide_vectors``."""
    kernel = run_lanes_serial if serial else run_lanes_kernel
    types_of_args = tuple(numba.typeof(a) for a in args)
    if types_of_args not in kernel.overloads:
        with wide_vectors(), _quiet_llvm():
            kernel.compile(types_of_args)
    kernel(*args)


__all__ = ["LANES", "lanes_apply", "run_lanes", "run_lanes_kernel", "run_lanes_serial",
           "wide_vectors"]
