"""One closed-loop period, written once: sense -> control -> delay -> saturate -> plant.

Every loop in twinrotor advances time through these kernels: the simulator
(``kernel.run_kernel``), the batch runner (``kernel.run_batch_kernel``), the
Python-controller path of ``simulate``, the gym environments (``gym.kernels``) and the
SciPy accuracy references (``accuracy``). A feature of the closed loop (a sensor model,
an input delay, a disturbance) is added here and nowhere else.

Timing of period k, from t_k = k dt to t_{k+1}:

1. ``sense``: the reference sample at t_k (Eqs. 65-68 or another kind) and what the
   sensors report of the true state x(t_k): Gaussian noise on psi, phi and both rotor
   speeds, a constant tacho bias on each rotor speed, then encoder quantization of psi
   and phi (round to the nearest count);
1b. ``estimate_rates`` (``simulation.estimators``): unless ``[estimator] kind = "exact"``,
   the measured rates are replaced by an estimate from the measured angles;
2. the controller maps (t_k, measured state, reference) to a raw command;
3. ``actuate_and_advance``: the command enters a delay line of ``delay_steps`` periods
   (0 V before the first one comes out), is saturated at +-u_max, the record row of
   sample k is written (true state, reference, diagnostics, applied voltage), a random
   disturbance torque is drawn if asked for, and the plant makes ``substeps`` classic
   RK4 steps of dt/substeps with the voltage held (zero-order hold) and the axes of
   ``[model] lock`` pinned.

Random draws (noise, then the torque) come from numba's generator, seeded once per run,
in this fixed order, so a run is reproducible from its seed whichever loop drives it.

``closed_loop_period`` is steps 1-3 with a compiled controller; ``held_command`` is
steps 1-2 plus the delay line (for references that integrate the hold themselves); the
Python-controller path calls ``sense``, the controller, then ``actuate_and_advance``.
The scratch buffers of a run come from ``new_scratch``; their positions are named by
``SCRATCH_*`` below.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from twinrotor.control.dispatch import DIAG_SIZE, law_step_sharing
from twinrotor.model import layout as P
from twinrotor.model.jit import inline_kernel, leaf_kernel
from twinrotor.model.plant import NO_TERMS, rk4_step_from, saturate, terms_of
from twinrotor.references import MAX_SINES, reference_on_grid
from twinrotor.simulation import estimators
from twinrotor.simulation.layout import (
    COL_GAMMA_PHI,
    COL_GAMMA_PSI,
    COL_OMEGA_M_REF,
    COL_OMEGA_T_REF,
    COL_REF,
    COL_STATE,
    COL_T,
    COL_U_M,
    COL_U_T,
    DIVERGENCE_LIMIT,
    EST_EXACT,
    N_SIGNALS,
    OPT_BIAS_OMEGA_M,
    OPT_BIAS_OMEGA_T,
    OPT_EST_KIND,
    OPT_LOCK,
    OPT_NOISE_OMEGA,
    OPT_NOISE_PHI,
    OPT_NOISE_PSI,
    OPT_QUANT_PHI,
    OPT_QUANT_PSI,
    OPT_RECORD_MEASURED,
    OPT_TAU_PHI,
    OPT_TAU_PSI,
    OPT_TAU_STD,
    STATUS_DIVERGED,
    STATUS_OK,
)

# positions in the scratch tuple of ``new_scratch``
SCRATCH_MEASURED, SCRATCH_DIAG, SCRATCH_QUEUE, SCRATCH_WORK = 0, 1, 2, 3
SCRATCH_REF, SCRATCH_PHASORS, SCRATCH_ROW, SCRATCH_EST = 4, 5, 6, 7


@leaf_kernel
def quantize(value: float, resolution: float) -> float:
    """An encoder's reading: ``value`` rounded to the nearest multiple of ``resolution``."""
    if resolution > 0.0:
        return resolution * math.floor(value / resolution + 0.5)
    return value


@njit(cache=True)
def seed_noise(seed: int) -> None:
    """Seed numba's generator, which every random draw of the loop uses."""
    np.random.seed(seed)


@njit(cache=True, error_model="numpy")
def new_scratch(delay_steps: int):
    """Buffers of one run: (measured state, diagnostics, delay line, RK4 work, reference
    sample, reference phasors, a record row for unrecorded samples, estimator memory)."""
    return (
        np.empty(6),
        np.full(DIAG_SIZE, np.nan),
        np.zeros((delay_steps + 1, 2)),
        np.empty((5, 6)),
        np.empty(6),
        np.empty((2 * MAX_SINES, 4)),
        np.empty(N_SIGNALS),
        np.zeros(estimators.EST_SIZE),
    )


@inline_kernel
def sense(k: int, x, reference, dt: float, opts, noisy: bool, scratch) -> None:
    """Step 1: the reference sample at t_k and the measured state, into ``scratch``."""
    ref_kind, ref_vec = reference
    reference_on_grid(ref_kind, k, dt, ref_vec, scratch[SCRATCH_PHASORS], scratch[SCRATCH_REF])
    measure(x, opts, noisy, scratch[SCRATCH_MEASURED])


@inline_kernel
def measure(x, opts, noisy: bool, xm) -> None:
    """What the sensors report of the true state ``x``, into ``xm`` (step 1, no reference)."""
    for i in range(6):
        xm[i] = x[i]
    if noisy:
        xm[0] += opts[OPT_NOISE_PSI] * np.random.standard_normal()
        xm[1] += opts[OPT_NOISE_PHI] * np.random.standard_normal()
        xm[4] += opts[OPT_NOISE_OMEGA] * np.random.standard_normal()
        xm[5] += opts[OPT_NOISE_OMEGA] * np.random.standard_normal()
    xm[4] += opts[OPT_BIAS_OMEGA_M]
    xm[5] += opts[OPT_BIAS_OMEGA_T]
    xm[0] = quantize(xm[0], opts[OPT_QUANT_PSI])
    xm[1] = quantize(xm[1], opts[OPT_QUANT_PHI])


@inline_kernel
def estimate_rates(k: int, dt: float, opts, scratch) -> None:
    """Step 1b: the rate estimate into the measured state (no-op for "exact", which
    makes no call)."""
    if opts[OPT_EST_KIND] != EST_EXACT:
        estimators.estimate_rates(k, scratch[SCRATCH_MEASURED], dt, opts,
                                  scratch[SCRATCH_DIAG], scratch[SCRATCH_EST])


@inline_kernel
def delay_and_saturate(k: int, raw_m: float, raw_t: float, queue, u_max: float):
    """The voltage applied over period k: the command of period k - d (d = len(queue) - 1,
    0 V before the first one), saturated at +-u_max."""
    d = queue.shape[0] - 1
    if d == 0:  # no delay: no line (and no integer division) to go through
        return saturate(raw_m, u_max), saturate(raw_t, u_max)
    slot = k % (d + 1)
    queue[slot, 0] = raw_m
    queue[slot, 1] = raw_t
    if k < d:
        return saturate(0.0, u_max), saturate(0.0, u_max)
    out = (k - d) % (d + 1)
    return saturate(queue[out, 0], u_max), saturate(queue[out, 1], u_max)


@inline_kernel
def hold(x, u_m: float, u_t: float, p, tau_psi: float, tau_phi: float, h: float,
         substeps: int, lock: int, terms0, have_terms0: bool) -> None:
    """The plant over one period with the voltage held: ``substeps`` RK4 steps of h,
    with the axes ``lock`` pins (``model.plant.LOCK_*``) held. ``terms0``: the model
    terms at x (``model.plant.state_terms``), if ``have_terms0``, for the first stage."""
    for i in range(substeps):
        rk4_step_from(x, terms0, have_terms0 and i == 0, u_m, u_t, p, tau_psi, tau_phi, h,
                      lock)


@inline_kernel
def record_and_advance(k: int, u_m: float, u_t: float, x, p, dt: float, substeps: int, opts,
                       noisy: bool, scratch, row, advance: bool, terms0,
                       have_terms0: bool) -> int:
    """The record row of sample k (``write_row``), then (if ``advance``) the plant from t_k
    to t_{k+1} under the applied voltage (u_m, u_t), from the terms at x ``terms0`` if
    ``have_terms0``. Returns STATUS_OK or STATUS_DIVERGED."""
    write_row(k, u_m, u_t, x, dt, opts, scratch[SCRATCH_MEASURED], scratch[SCRATCH_REF],
              scratch[SCRATCH_DIAG], row)
    if not advance:
        return STATUS_OK
    tau_psi, tau_phi = disturbance(opts, noisy)
    hold(x, u_m, u_t, p, tau_psi, tau_phi, dt / substeps, substeps, int(opts[OPT_LOCK]),
         terms0, have_terms0)
    return divergence_status(x)


@inline_kernel
def write_row(k: int, u_m: float, u_t: float, x, dt: float, opts, xm, ref, diag, row) -> None:
    """The record row of sample k: t, state, reference, diagnostics, applied voltage.

    With ``OPT_RECORD_MEASURED`` the state columns hold what ``sense`` reported (``xm``;
    the rate columns are NaN: a rig measures angles, not rates), as a rig's log would."""
    row[COL_T] = k * dt
    if opts[OPT_RECORD_MEASURED] > 0.0:
        for i in range(6):
            row[COL_STATE + i] = xm[i]
        row[COL_STATE + 2] = np.nan
        row[COL_STATE + 3] = np.nan
    else:
        for i in range(6):
            row[COL_STATE + i] = x[i]
    for i in range(4):
        row[COL_REF + i] = ref[i]
    row[COL_OMEGA_M_REF] = diag[0]
    row[COL_OMEGA_T_REF] = diag[1]
    row[COL_U_M] = u_m
    row[COL_U_T] = u_t
    row[COL_GAMMA_PSI] = diag[2]
    row[COL_GAMMA_PHI] = diag[3]


@inline_kernel
def disturbance(opts, noisy: bool):
    """The disturbance torque (tau_psi, tau_phi) over a period, N m: the constant one plus,
    in a noisy run, a Gaussian draw of ``OPT_TAU_STD``."""
    tau_psi = opts[OPT_TAU_PSI]
    tau_phi = opts[OPT_TAU_PHI]
    if noisy and opts[OPT_TAU_STD] > 0.0:
        tau_psi += opts[OPT_TAU_STD] * np.random.standard_normal()
        tau_phi += opts[OPT_TAU_STD] * np.random.standard_normal()
    return tau_psi, tau_phi


@inline_kernel
def divergence_status(x) -> int:
    """STATUS_DIVERGED if an entry of the state is not finite or beyond DIVERGENCE_LIMIT."""
    for i in range(6):
        if not abs(x[i]) < DIVERGENCE_LIMIT:
            return STATUS_DIVERGED
    return STATUS_OK


@inline_kernel
def actuate_and_advance(k: int, raw_m: float, raw_t: float, x, p, dt: float, substeps: int,
                        opts, noisy: bool, scratch, row, advance: bool) -> int:
    """Step 3 for a raw command: delay, saturation, then ``record_and_advance``."""
    u_m, u_t = delay_and_saturate(k, raw_m, raw_t, scratch[SCRATCH_QUEUE], p[P.u_max])
    return record_and_advance(k, u_m, u_t, x, p, dt, substeps, opts, noisy, scratch, row,
                              advance, NO_TERMS, False)


@inline_kernel
def same_value(a: float, b: float) -> bool:
    """a and b are the same float, bit for bit (0.0 and -0.0 differ; NaN is never same)."""
    return a == b and (a != 0.0 or math.copysign(1.0, a) == math.copysign(1.0, b))


@inline_kernel
def same_vector(a, b) -> bool:
    """Two vectors of the same length holding the same floats bit for bit."""
    same = a.shape[0] == b.shape[0]
    for i in range(a.shape[0] if same else 0):
        same = same and same_value(a[i], b[i])
    return same


@inline_kernel
def held_command(k: int, x, p, controller, reference, dt: float, opts, noisy: bool, scratch):
    """Steps 1-2 (with the rate estimate) and the delay line: the voltage (u_m, u_t,
    status) applied over period k.

    ``controller`` = (law, gains, nominal parameter vector, internal state) with ``law`` a
    ``control.dispatch.Law`` (the kernels compile for its kind only), ``reference`` =
    (kind, vector).
    """
    return command_with_terms(k, x, p, controller, reference, dt, opts, noisy, scratch,
                              NO_TERMS, False)


@inline_kernel
def command_with_terms(k: int, x, p, controller, reference, dt: float, opts, noisy: bool,
                       scratch, terms, shares_params: bool):
    """``held_command``, handing the law ``terms``, the model terms at x with p
    (``model.plant.terms_of``), where they are its own: when the controller's parameters
    are the plant's (``shares_params``) and the sensors reported x itself, bit for bit,
    the law takes them instead of computing them again (``dispatch.law_step_sharing``).
    """
    law, gains, p_ctrl, cstate = controller
    sense(k, x, reference, dt, opts, noisy, scratch)
    estimate_rates(k, dt, opts, scratch)
    xm = scratch[SCRATCH_MEASURED]
    shared = shares_params
    for i in range(6):
        shared = shared and same_value(xm[i], x[i])
    raw_m, raw_t, status = law_step_sharing(
        law, k * dt, xm, scratch[SCRATCH_REF], gains, p_ctrl, cstate, dt,
        scratch[SCRATCH_DIAG], terms, shared,
    )
    u_m, u_t = delay_and_saturate(k, raw_m, raw_t, scratch[SCRATCH_QUEUE], p[P.u_max])
    return u_m, u_t, status


@inline_kernel
def closed_loop_period(k: int, x, p, controller, reference, dt: float, substeps: int, opts,
                       noisy: bool, scratch, row, advance: bool, shares_params: bool) -> int:
    """Period k of the closed loop with a compiled controller, in place on ``x``;
    ``shares_params``: the controller's parameter vector equals ``p`` bit for bit
    (``same_vector``), so that the law may share the plant's model terms at x, which the
    plant's first RK4 stage takes in any case.

    Returns STATUS_OK, the controller's status (the state is then x(t_k)) or
    STATUS_DIVERGED (x is then the blown-up x(t_{k+1})).
    """
    terms = terms_of(x, p)
    u_m, u_t, status = command_with_terms(k, x, p, controller, reference, dt, opts, noisy,
                                          scratch, terms, shares_params)
    if status != STATUS_OK:
        return status
    return record_and_advance(k, u_m, u_t, x, p, dt, substeps, opts, noisy, scratch, row,
                              advance, terms, True)
