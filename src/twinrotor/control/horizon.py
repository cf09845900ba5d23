"""A receding horizon on the nominal model: the predictive stage of cascade-robust.

Every ``segment`` s the controller optimises both voltages over the next ``horizon`` s,
piecewise constant over segments and within +-u_max, and applies the first segment's pair
as a zero-order hold:

- the **model** is the nominal Eq. 45 (RK4 of ``model_step`` s, no stops) plus four
  constant acceleration offsets a = [pitch, yaw, main rotor, tail rotor] added to the last
  four rows of dx/dt (``model_step``);
- the **reference** over the horizon is the present sample extrapolated, q* + dq* s +
  ddq* s^2 / 2 (``taylor_reference``): all a law of the controller contract receives;
- the **cost** is the sum of squares of both angle errors every ``every`` model steps plus
  ``weight`` x each voltage change between segments, the first against the voltage applied
  last (``rollout``, ``smoothness``);
- the **solver** is Levenberg-Marquardt, each step clipped to +-u_max, at most
  ``iterations`` steps, warm-started from the previous plan shifted by one segment
  (``plan``). Its Jacobian is carried along one rollout (``rollout_jacobian``): each
  model step's derivative with respect to state and voltages (``step_jacobian``, the
  model's derivative taken once per step, at its start), chained through the horizon, in
  place of one re-simulation per planned voltage (``fd_jacobian``, kept as its check);
- after each segment, the offsets move by ``gain`` x the acceleration that explains the
  velocities the model mispredicted: a <- a + gain (v - v_predicted) / segment
  (``replan``). A constant torque or rotor-acceleration error is thus learnt
  geometrically (factor 1 - gain per segment), which removes the offset it would leave.

The plan is a vector z = [u_m of each segment, u_t of each segment] (V).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from twinrotor.model import layout as P
from twinrotor.model.plant import _rhs

DIVERGED = 10.0  # rad: an error sample beyond this (or NaN) counts as this


@njit(cache=True, error_model="numpy")
def model_step(x, u_m: float, u_t: float, p, acc, h: float) -> None:
    """One RK4 step of h on the model (Eq. 45, no stops) plus the acceleration offsets
    ``acc`` = [pitch, yaw, main rotor, tail rotor] added to dx/dt's last four rows."""
    k = np.empty((4, 6))
    y = np.empty(6)
    for s in range(4):
        f = h if s == 3 else 0.5 * h
        for i in range(6):
            y[i] = x[i] if s == 0 else x[i] + f * k[s - 1, i]
        d = _rhs(y[0], y[1], y[2], y[3], y[4], y[5], u_m, u_t, p, 0.0, 0.0, 0)
        for i in range(6):
            k[s, i] = d[i] + (acc[i - 2] if i >= 2 else 0.0)
    for i in range(6):
        x[i] += h / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])


@njit(cache=True, error_model="numpy")
def rollout(x_start, j0: int, z, n_seg: int, seg_steps: int, every: int, h: float, p, acc,
            ref, k_ref: int, stride: int, r, boundaries, store: bool) -> None:
    """The plan z from segment j0 (state x_start): the angle errors every ``every`` model
    steps into r (from j0's first sample on) against ``ref[k_ref + i stride]`` after model
    step i; with ``store``, the state at each segment's start into ``boundaries``."""
    x = x_start.copy()
    for j in range(j0, n_seg):
        if store:
            boundaries[j, :] = x
        for step in range(seg_steps):
            model_step(x, z[j], z[n_seg + j], p, acc, h)
            i = j * seg_steps + step + 1
            if i % every == 0:
                s = i // every - 1
                k = k_ref + i * stride
                e_psi = x[0] - ref[k, 0]
                e_phi = x[1] - ref[k, 1]
                if not (abs(e_psi) < DIVERGED and abs(e_phi) < DIVERGED):
                    e_psi = e_phi = DIVERGED
                r[2 * s] = e_psi
                r[2 * s + 1] = e_phi
    if store:
        boundaries[n_seg, :] = x


@njit(cache=True, error_model="numpy")
def smoothness(z, n_seg: int, u_last, weight: float, r, offset: int) -> None:
    """Rows weight (u_j - u_{j-1}) of both voltages (u_{-1}: the voltage applied last)."""
    for a in range(2):
        for j in range(n_seg):
            prev = u_last[a] if j == 0 else z[a * n_seg + j - 1]
            r[offset + a * n_seg + j] = weight * (z[a * n_seg + j] - prev)


FD_STEP = 1e-7  # relative step of the rhs differences in ``step_jacobian``


@njit(cache=True, error_model="numpy")
def _rhs_offset(y, u_m: float, u_t: float, p, acc, out) -> None:
    """dx/dt of the planning model (Eq. 45, no stops, plus the offsets ``acc``) into out."""
    d = _rhs(y[0], y[1], y[2], y[3], y[4], y[5], u_m, u_t, p, 0.0, 0.0, 0)
    for i in range(6):
        out[i] = d[i] + (acc[i - 2] if i >= 2 else 0.0)


@njit(cache=True, error_model="numpy")
def step_work():
    """Scratch arrays of ``step_jacobian``, allocated once per rollout."""
    return (np.empty((4, 6)), np.empty((4, 6, 8)), np.empty(6), np.empty((6, 8)),
            np.empty(6), np.empty(6), np.empty((6, 8)))


@njit(cache=True, error_model="numpy")
def step_jacobian(x, u_m: float, u_t: float, p, acc, h: float, ab, work,
                  every_stage: bool = True) -> None:
    """``model_step`` from x (x advanced in place, the same arithmetic) and its derivative
    with respect to (x, u_m, u_t) into ``ab`` (6 x 8: A = dx_new/dx, then B = dx_new/du).

    The chain rule through the four RK4 stages: k_s = f(y_s) with y_s = x + c_s h k_{s-1},
    so dk_s = f'(y_s) (dx + c_s h dk_{s-1}) (+ df/du). With ``every_stage`` off, f' is
    taken at the first stage's point x for all four (one set of differences in place of
    four, the cheaper derivative the planner uses): the exact tangent of RK4 on the model
    linearised at x, which differs from the step's own derivative by O(h^2). f' comes from
    one-sided differences of the rhs, one state or voltage at a time. The rhs has
    kinks where a velocity or a rotor speed crosses zero (the Coulomb sgn of Eq. 49, the
    direction-dependent thrust and drag coefficients): those four states are perturbed
    away from zero, so that both points lie on the stage's side of the kink and no
    derivative is a jump divided by the step. A voltage is perturbed upwards, as the
    forward differences of a whole rollout are (at +u_max its column is 0: saturated).
    ``work``: its scratch arrays (``step_work``)."""
    k, dk, y, dy, f_base, f_step, fy = work  # fy: f'(y_s), df / d(y, u_m, u_t)
    for s in range(4):
        c = 0.0 if s == 0 else (h if s == 3 else 0.5 * h)
        for i in range(6):
            y[i] = x[i] + c * k[s - 1, i] if s > 0 else x[i]
            for v in range(8):
                dy[i, v] = (1.0 if i == v else 0.0) + (c * dk[s - 1, i, v] if s > 0 else 0.0)
        _rhs_offset(y, u_m, u_t, p, acc, f_base)
        k[s, :] = f_base
        for v in range(8 if s == 0 or every_stage else 0):
            if v < 6:
                saved = y[v]
                step = FD_STEP * max(1.0, abs(saved))
                if v >= 2 and saved < 0.0:
                    step = -step
                if v >= 2 and saved == 0.0:  # on a kink: difference on its upper side
                    y[v] = saved + step
                    _rhs_offset(y, u_m, u_t, p, acc, f_base)
                y[v] = saved + (2.0 * step if v >= 2 and saved == 0.0 else step)
                _rhs_offset(y, u_m, u_t, p, acc, f_step)
                y[v] = saved
            else:
                step = FD_STEP * max(1.0, abs(u_m if v == 6 else u_t))
                _rhs_offset(y, u_m + (step if v == 6 else 0.0),
                            u_t + (step if v == 7 else 0.0), p, acc, f_step)
            for i in range(6):
                fy[i, v] = (f_step[i] - f_base[i]) / step
            f_base[:] = k[s, :]
        for i in range(6):
            for v in range(8):
                total = fy[i, v] if v >= 6 else 0.0
                for m in range(6):
                    total += fy[i, m] * dy[m, v]
                dk[s, i, v] = total
    for i in range(6):
        x[i] += h / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
        for v in range(8):
            ab[i, v] = (1.0 if i == v else 0.0) + h / 6.0 * (
                dk[0, i, v] + 2.0 * dk[1, i, v] + 2.0 * dk[2, i, v] + dk[3, i, v])


@njit(cache=True, error_model="numpy")
def rollout_jacobian(x_start, z, n_seg: int, seg_steps: int, every: int, h: float, p, acc,
                     ref, k_ref: int, stride: int, r, jac, boundaries,
                     every_stage: bool = True) -> None:
    """``rollout`` of the whole plan (``store`` on) and, into jac's first rows, the
    derivative of each error sample with respect to z, from each step's A and B
    (``step_jacobian``). Within segment j the steps' product Phi = A_k ... A_1 and
    Bj = d x / d(u_m, u_t of segment j) are carried along; an error sample's row is then
    Phi S (rows psi, phi) for the earlier segments' columns, S = dx/dz at the segment's
    start, Bj for segment j's and zero for later ones, and S moves to Phi S | Bj at the
    segment's end. A diverged sample (see ``rollout``) has a zero row. ``every_stage``:
    as in ``step_jacobian``."""
    x = x_start.copy()
    sens = np.zeros((6, 2 * n_seg))  # dx/dz at the current segment's start
    ab = np.empty((6, 8))
    work = step_work()
    phi = np.empty((6, 6))
    phi_new = np.empty((6, 6))
    bj = np.empty((6, 2))
    bj_new = np.empty((6, 2))
    for j in range(n_seg):
        boundaries[j, :] = x
        phi[:, :] = 0.0
        for i in range(6):
            phi[i, i] = 1.0
        bj[:, :] = 0.0
        for step in range(seg_steps):
            step_jacobian(x, z[j], z[n_seg + j], p, acc, h, ab, work, every_stage)
            for i in range(6):
                for c in range(6):
                    total = 0.0
                    for m in range(6):
                        total += ab[i, m] * phi[m, c]
                    phi_new[i, c] = total
                for a in range(2):
                    total = ab[i, 6 + a]
                    for m in range(6):
                        total += ab[i, m] * bj[m, a]
                    bj_new[i, a] = total
            phi[:, :] = phi_new
            bj[:, :] = bj_new
            i = j * seg_steps + step + 1
            if i % every == 0:
                s = i // every - 1
                k = k_ref + i * stride
                e_psi = x[0] - ref[k, 0]
                e_phi = x[1] - ref[k, 1]
                diverged = not (abs(e_psi) < DIVERGED and abs(e_phi) < DIVERGED)
                if diverged:
                    e_psi = e_phi = DIVERGED
                r[2 * s] = e_psi
                r[2 * s + 1] = e_phi
                for row in range(2):
                    q = 2 * s + row
                    jac[q, :] = 0.0
                    if diverged:
                        continue
                    for a in range(2):
                        for jj in range(j):
                            v = a * n_seg + jj
                            total = 0.0
                            for m in range(6):
                                total += phi[row, m] * sens[m, v]
                            jac[q, v] = total
                        jac[q, a * n_seg + j] = bj[row, a]
        for a in range(2):  # S at the next segment's start
            for jj in range(j):
                v = a * n_seg + jj
                for i in range(6):
                    total = 0.0
                    for m in range(6):
                        total += phi[i, m] * sens[m, v]
                    bj_new[i, 0] = total
                sens[:, v] = bj_new[:, 0]
            sens[:, a * n_seg + j] = bj[:, a]
    boundaries[n_seg, :] = x


@njit(cache=True, error_model="numpy")
def fd_jacobian(x0, z, n_seg: int, seg_steps: int, every: int, h: float, p, acc, ref,
                k_ref: int, stride: int, boundaries, eps: float):
    """The error samples' derivative by forward differences of whole rollouts, the column
    of segment j re-simulated from that segment's start (``boundaries`` from a stored
    rollout of z): the reference ``rollout_jacobian`` is checked against, about 4 times
    dearer on the shipped horizon (a whole re-plan: 3x, benchmarks/bench_plan.py)."""
    n_samples = n_seg * seg_steps // every
    r = np.empty(2 * n_samples)
    rollout(x0, 0, z, n_seg, seg_steps, every, h, p, acc, ref, k_ref, stride, r,
            boundaries, True)
    jac = np.zeros((2 * n_samples, 2 * n_seg))
    r_trial = np.empty(2 * n_samples)
    for v in range(2 * n_seg):
        j = v % n_seg
        z_trial = z.copy()
        z_trial[v] += eps
        r_trial[:] = r
        rollout(boundaries[j], j, z_trial, n_seg, seg_steps, every, h, p, acc, ref, k_ref,
                stride, r_trial, boundaries, False)
        for q in range(2 * (j * seg_steps // every), 2 * n_samples):
            jac[q, v] = (r_trial[q] - r[q]) / eps
    return jac


@njit(cache=True, error_model="numpy")
def plan(z, x0, acc, ref, k_ref: int, stride: int, u_last, p, n_seg: int, seg_steps: int,
         every: int, h: float, weight: float, iterations: int, u_max: float,
         boundaries, fd_eps=None, every_stage: bool = True) -> float:
    """Levenberg-Marquardt on z in place (clipped to +-u_max); returns the final cost.
    The Jacobian of the error samples is ``rollout_jacobian``'s (``every_stage`` as in
    ``step_jacobian``: the controller plans with it off; given ``fd_eps``:
    ``fd_jacobian``'s of that step, the solver as it was before the tangent-linear one,
    kept for benchmarks/bench_plan.py; without it numba prunes that branch, so the
    controller's kernels do not compile it), that of the smoothness rows constant. The
    cost, and so where the solver stops, is always the rollout's own."""
    n_samples = n_seg * seg_steps // every
    n_rows, n_vars = 2 * n_samples + 2 * n_seg, 2 * n_seg
    r = np.empty(n_rows)
    rollout(x0, 0, z, n_seg, seg_steps, every, h, p, acc, ref, k_ref, stride, r,
            boundaries, True)
    smoothness(z, n_seg, u_last, weight, r, 2 * n_samples)
    cost = (r * r).sum()
    jac = np.zeros((n_rows, n_vars))
    for a in range(2):
        for j in range(n_seg):
            jac[2 * n_samples + a * n_seg + j, a * n_seg + j] = weight
            if j > 0:
                jac[2 * n_samples + a * n_seg + j, a * n_seg + j - 1] = -weight
    trial_boundaries = np.empty_like(boundaries)
    damping = 1e-6
    for _ in range(iterations):
        if fd_eps is not None:
            jac[:2 * n_samples, :] = fd_jacobian(x0, z, n_seg, seg_steps, every, h, p, acc,
                                                 ref, k_ref, stride, trial_boundaries, fd_eps)
        else:
            rollout_jacobian(x0, z, n_seg, seg_steps, every, h, p, acc, ref, k_ref, stride,
                             r, jac, trial_boundaries, every_stage)
        normal = jac.T @ jac
        gradient = jac.T @ r
        scale = 0.0
        for i in range(n_vars):
            scale = max(scale, normal[i, i])
        accepted = False
        for _ in range(8):
            damped = normal.copy()
            for i in range(n_vars):
                damped[i, i] += damping * scale + 1e-12
            z_new = np.minimum(np.maximum(z + np.linalg.solve(damped, -gradient), -u_max),
                               u_max)
            r_new = np.empty(n_rows)
            rollout(x0, 0, z_new, n_seg, seg_steps, every, h, p, acc, ref, k_ref, stride,
                    r_new, trial_boundaries, True)
            smoothness(z_new, n_seg, u_last, weight, r_new, 2 * n_samples)
            cost_new = (r_new * r_new).sum()
            if cost_new < cost:
                z[:] = z_new
                r[:] = r_new
                boundaries[:, :] = trial_boundaries
                cost = cost_new
                damping = max(damping / 4.0, 1e-9)
                accepted = True
                break
            damping *= 8.0
        if not accepted:
            break
    return cost


@njit(cache=True, error_model="numpy")
def taylor_reference(sample, n: int, h: float):
    """(n, 2): q* + dq* s + ddq* s^2 / 2 at s = 0, h, ..., from one reference sample
    [psi*, phi*, dpsi*, dphi*, ddpsi*, ddphi*]."""
    out = np.empty((n, 2))
    for i in range(n):
        s = i * h
        for a in range(2):
            out[i, a] = sample[a] + sample[2 + a] * s + 0.5 * sample[4 + a] * s * s
    return out


@njit(cache=True, error_model="numpy")
def replan(x, sample, p, z, acc, predicted, u_last, n_seg: int, seg_steps: int, every: int,
           h: float, weight: float, iterations: int, gain: float, first: bool) -> None:
    """One period of the receding horizon at measured state x and reference sample
    ``sample``: unless ``first``, move the offsets ``acc`` by what the last segment
    mispredicted and shift the plan z by one segment; then re-plan z in place and store
    in ``predicted`` the model's state one segment ahead. The voltages to hold are then
    z[0], z[n_seg]; ``u_last`` holds the pair applied over the segment just ended."""
    segment = seg_steps * h
    if not first:
        for i in range(4):
            acc[i] += gain * (x[2 + i] - predicted[2 + i]) / segment
        for a in range(2):
            for j in range(n_seg - 1):
                z[a * n_seg + j] = z[a * n_seg + j + 1]
    local = taylor_reference(sample, n_seg * seg_steps + 1, h)
    boundaries = np.empty((n_seg + 1, 6))
    plan(z, x, acc, local, 0, 1, u_last, p, n_seg, seg_steps, every, h, weight, iterations,
         p[P.u_max], boundaries, None, False)
    for i in range(6):
        predicted[i] = boundaries[1, i]
