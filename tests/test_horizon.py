"""twinrotor.control.horizon (cascade-robust's predictive stage, also used by
studies/compiled_horizon.py): its planning model against the package's plant, its
offsets on the rows they belong to, and its solver lowering its cost."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from twinrotor.control import horizon
from twinrotor.model import layout as P
from twinrotor.model.plant import rk4_step
from twinrotor.parameters import Parameters

X0 = np.array([0.3, 0.2, 0.1, -0.2, 150.0, -80.0])  # away from the stops


def test_model_step_without_offsets_is_the_plants_rk4_step() -> None:
    p = Parameters().to_vector()
    expected, got = X0.copy(), X0.copy()
    rk4_step(expected, 1.2, -0.7, p, 0.0, 0.0, 0.005, np.empty((4, 6)), 0)
    horizon.model_step(got, 1.2, -0.7, p, np.zeros(4), 0.005)
    np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-15)


def test_offsets_add_to_the_four_accelerations() -> None:
    # one short step: each velocity moves by h a_i more, each angle by h^2 a / 2 more
    p, h, acc = Parameters().to_vector(), 1e-4, np.array([1.0, 2.0, 3.0, 4.0])
    free, pushed = X0.copy(), X0.copy()
    horizon.model_step(free, 1.2, -0.7, p, np.zeros(4), h)
    horizon.model_step(pushed, 1.2, -0.7, p, acc, h)
    np.testing.assert_allclose((pushed - free)[2:] / h, acc, rtol=1e-3)
    np.testing.assert_allclose((pushed - free)[:2] / (0.5 * h * h), acc[:2], rtol=1e-3)


def test_plan_lowers_the_cost_and_keeps_the_voltage_limit() -> None:
    p = Parameters().to_vector()
    u_max = p[P.u_max]
    n_seg, seg_steps, every, h, weight = 10, 10, 2, 0.01, 0.03  # 1 s in 0.1 s segments
    x0 = np.array([0.2, 0.0, 0.0, 0.0, 200.0, 0.0])
    ref = np.tile([0.4, 0.1], (n_seg * seg_steps + 1, 1))  # one row per model step
    z = np.zeros(2 * n_seg)
    boundaries = np.empty((n_seg + 1, 6))
    n_samples = n_seg * seg_steps // every
    r = np.empty(2 * n_samples + 2 * n_seg)
    horizon.rollout(x0, 0, z, n_seg, seg_steps, every, h, p, np.zeros(4), ref, 0, 1, r,
                    boundaries, True)
    horizon.smoothness(z, n_seg, np.zeros(2), weight, r, 2 * n_samples)
    start = (r * r).sum()
    cost = horizon.plan(z, x0, np.zeros(4), ref, 0, 1, np.zeros(2), p, n_seg, seg_steps,
                        every, h, weight, 3, u_max, boundaries)
    assert cost < 0.5 * start
    assert np.all(np.abs(z) <= u_max) and np.any(z != 0.0)
    # the returned cost is the plan's own
    horizon.rollout(x0, 0, z, n_seg, seg_steps, every, h, p, np.zeros(4), ref, 0, 1, r,
                    boundaries, True)
    horizon.smoothness(z, n_seg, np.zeros(2), weight, r, 2 * n_samples)
    assert (r * r).sum() == pytest.approx(cost, rel=1e-12)


# -- closed forms of the pieces of one re-plan --------------------------------------------
def test_taylor_reference_is_the_second_order_extrapolation() -> None:
    sample = np.array([0.3, -0.2, 0.5, 0.1, -2.0, 4.0])
    h = 0.01
    out = horizon.taylor_reference(sample, 7, h)
    s = np.arange(7) * h
    np.testing.assert_allclose(out[:, 0], 0.3 + 0.5 * s - 1.0 * s * s, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(out[:, 1], -0.2 + 0.1 * s + 2.0 * s * s, rtol=1e-15, atol=1e-15)


def test_smoothness_rows_are_the_weighted_voltage_changes_from_the_last_applied() -> None:
    n_seg, weight = 3, 0.5
    z = np.array([1.0, 2.0, 4.0, -1.0, 0.0, 0.5])  # u_m of 3 segments, then u_t
    r = np.full(2 + 2 * n_seg, np.nan)
    horizon.smoothness(z, n_seg, np.array([0.2, -0.4]), weight, r, 2)
    expect = weight * np.array([1.0 - 0.2, 2.0 - 1.0, 4.0 - 2.0,
                                -1.0 + 0.4, 0.0 + 1.0, 0.5 - 0.0])
    np.testing.assert_allclose(r[2:], expect, rtol=1e-15)
    assert np.isnan(r[:2]).all()  # rows before the offset are left alone


def test_replan_shifts_the_plan_by_one_segment_and_predicts_one_segment_ahead() -> None:
    # With no solver step (0 iterations) a re-plan is the warm start alone: the previous
    # plan shifted by one segment (its last pair repeated), the offsets moved by gain x
    # the misprediction over one segment, and the prediction the model's state after the
    # first segment's pair held for one segment.
    p = Parameters().to_vector()
    n_seg, seg_steps, every, h, gain = 4, 5, 1, 0.004, 0.3
    x = X0.copy()
    sample = np.array([0.3, 0.2, 0.0, 0.0, 0.0, 0.0])
    z = np.array([0.5, 0.6, 0.7, 0.8, -0.1, -0.2, -0.3, -0.4])
    acc = np.array([0.1, -0.2, 3.0, -4.0])
    miss = np.array([0.01, -0.02, 2.0, -1.0])  # what the last segment said, less x
    predicted = X0 + np.concatenate([np.zeros(2), miss])
    horizon.replan(x, sample, p, z, acc, predicted, np.zeros(2), n_seg, seg_steps, every, h,
                   0.03, 0, gain, False)
    np.testing.assert_array_equal(z, [0.6, 0.7, 0.8, 0.8, -0.2, -0.3, -0.4, -0.4])
    segment = seg_steps * h
    moved = np.array([0.1, -0.2, 3.0, -4.0]) - gain * miss / segment
    np.testing.assert_allclose(acc, moved, rtol=1e-13)
    ahead = X0.copy()
    for _ in range(seg_steps):
        horizon.model_step(ahead, 0.6, -0.2, p, moved, h)
    np.testing.assert_allclose(predicted, ahead, rtol=1e-13, atol=1e-15)
    # the first re-plan of a run takes the plan and the offsets as they are
    z_first, acc_first = np.array([0.5, 0.6, 0.7, 0.8, -0.1, -0.2, -0.3, -0.4]), acc.copy()
    horizon.replan(X0.copy(), sample, p, z_first, acc_first, np.zeros(6), np.zeros(2), n_seg,
                   seg_steps, every, h, 0.03, 0, gain, True)
    np.testing.assert_array_equal(z_first, [0.5, 0.6, 0.7, 0.8, -0.1, -0.2, -0.3, -0.4])
    np.testing.assert_array_equal(acc_first, acc)


def test_one_solver_step_is_the_damped_gauss_newton_step() -> None:
    # An independent Jacobian: forward differences of whole rollouts from the start (the
    # solver re-simulates each column from its segment's start only), the smoothness rows
    # by hand; the first Levenberg-Marquardt step is then
    # z + solve(J^T J + (1e-6 max diag J^T J + 1e-12) I, -J^T r).
    p = Parameters().to_vector()
    n_seg, seg_steps, every, h, weight, eps = 3, 4, 2, 0.01, 0.05, 1e-4
    x0 = np.array([0.2, 0.05, 0.0, 0.0, 250.0, -40.0])
    ref = np.tile([0.21, 0.04], (n_seg * seg_steps + 1, 1))
    u_last = np.array([1.0, -0.3])
    z0 = np.array([1.0, 1.0, 1.0, -0.3, -0.3, -0.3])
    n_samples = n_seg * seg_steps // every
    rows = 2 * n_samples + 2 * n_seg
    acc = np.zeros(4)
    boundaries = np.empty((n_seg + 1, 6))

    def residuals(z):
        r = np.empty(rows)
        horizon.rollout(x0, 0, z, n_seg, seg_steps, every, h, p, acc, ref, 0, 1, r,
                        boundaries, True)
        horizon.smoothness(z, n_seg, u_last, weight, r, 2 * n_samples)
        return r

    r0 = residuals(z0)
    jac = np.empty((rows, 2 * n_seg))
    for v in range(2 * n_seg):
        dz = z0.copy()
        dz[v] += eps
        jac[:, v] = (residuals(dz) - r0) / eps
    jac[2 * n_samples:] = 0.0  # the smoothness rows are linear: exact entries
    for a in range(2):
        for j in range(n_seg):
            jac[2 * n_samples + a * n_seg + j, a * n_seg + j] = weight
            if j > 0:
                jac[2 * n_samples + a * n_seg + j, a * n_seg + j - 1] = -weight
    normal = jac.T @ jac
    damped = normal + (1e-6 * normal.diagonal().max() + 1e-12) * np.eye(2 * n_seg)
    expect = z0 + np.linalg.solve(damped, -jac.T @ r0)
    assert np.abs(expect).max() < p[P.u_max]  # no clipping in this example
    assert (residuals(expect) ** 2).sum() < (r0 ** 2).sum()  # the step is accepted
    z = z0.copy()
    horizon.plan(z, x0, acc, ref, 0, 1, u_last, p, n_seg, seg_steps, every, h, weight, 1,
                 p[P.u_max], boundaries)
    np.testing.assert_allclose(z, expect, rtol=1e-6, atol=1e-9)


# -- the tangent-linear Jacobian of a rollout ---------------------------------------------
# States on and off the kinks of the rhs: at rest with both rotors stopped, both rotors
# turning either way, a velocity just below zero.
KINK_STATES = (
    np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0]),
    X0,
    np.array([-0.2, -0.6, -1e-3, 0.4, -120.0, 260.0]),
)


def central_step_jacobian(x, u_m, u_t, p, acc, h, eps=1e-6):
    """d model_step / d(x, u_m, u_t) by central differences of model_step alone."""
    out = np.empty((6, 8))
    base = np.concatenate([x, [u_m, u_t]])
    for v in range(8):
        ends = []
        for sign in (1.0, -1.0):
            arg = base.copy()
            arg[v] += sign * eps * max(1.0, abs(base[v]))
            y = arg[:6].copy()
            horizon.model_step(y, arg[6], arg[7], p, acc, h)
            ends.append(y)
        out[:, v] = (ends[0] - ends[1]) / (2.0 * eps * max(1.0, abs(base[v])))
    return out


@pytest.mark.parametrize("x", KINK_STATES[1:], ids=["rotors-both-ways", "rotors-reversed"])
def test_step_jacobian_advances_as_model_step_and_matches_central_differences(x) -> None:
    # off the kinks: the chain rule through the RK4 stages against central differences
    # of the step itself (no code shared with step_jacobian but the model)
    p, acc, h = Parameters().to_vector(), np.array([0.3, -0.1, 20.0, -5.0]), 0.005
    expected = x.copy()
    horizon.model_step(expected, 1.1, -0.6, p, acc, h)
    got, ab = x.copy(), np.empty((6, 8))
    horizon.step_jacobian(got, 1.1, -0.6, p, acc, h, ab, horizon.step_work())
    np.testing.assert_array_equal(got, expected)  # the same arithmetic, bit for bit
    reference = central_step_jacobian(x, 1.1, -0.6, p, acc, h)
    np.testing.assert_allclose(ab, reference, rtol=1e-5, atol=1e-7 * np.abs(reference).max())


def test_a_saturated_voltage_has_a_zero_column() -> None:
    p, h = Parameters().to_vector(), 0.005
    ab = np.empty((6, 8))
    horizon.step_jacobian(X0.copy(), p[P.u_max], -p[P.u_max] - 1.0, p, np.zeros(4), h, ab,
                          horizon.step_work())
    assert np.all(ab[:, 6] == 0.0) and np.all(ab[:, 7] == 0.0)
    horizon.step_jacobian(X0.copy(), 0.5 * p[P.u_max], 0.0, p, np.zeros(4), h, ab,
                          horizon.step_work())
    assert np.abs(ab[4, 6]) > 0.0 and np.abs(ab[5, 7]) > 0.0  # inside the limit: not zero


@pytest.mark.parametrize("x", KINK_STATES, ids=["at-rest", "rotors-both-ways",
                                                 "rotors-reversed"])
def test_rollout_jacobian_is_the_rollouts_and_matches_its_forward_differences(x) -> None:
    # the shipped horizon's shape (60 segments of 10 steps of 5 ms, a sample every 4),
    # a plan inside the voltage limit that reverses both rotors
    p = Parameters().to_vector()
    n_seg, seg_steps, every, h = 60, 10, 4, 0.005
    rng = np.random.default_rng(3)
    z = rng.uniform(-0.9, 0.9, 2 * n_seg) * p[P.u_max]
    acc = np.array([0.2, -0.1, 5.0, -3.0])
    ref = horizon.taylor_reference(np.array([0.3, 0.1, 0.05, -0.1, 0.0, 0.01]),
                                   n_seg * seg_steps + 1, h)
    n_samples = n_seg * seg_steps // every
    r_roll, r_jac = np.empty(2 * n_samples), np.empty(2 * n_samples)
    b_roll, b_jac = np.empty((n_seg + 1, 6)), np.empty((n_seg + 1, 6))
    horizon.rollout(x, 0, z, n_seg, seg_steps, every, h, p, acc, ref, 0, 1, r_roll, b_roll,
                    True)
    jac = np.zeros((2 * n_samples, 2 * n_seg))
    horizon.rollout_jacobian(x, z, n_seg, seg_steps, every, h, p, acc, ref, 0, 1, r_jac, jac,
                             b_jac)
    np.testing.assert_array_equal(r_jac, r_roll)
    np.testing.assert_array_equal(b_jac, b_roll)
    fd = horizon.fd_jacobian(x, z, n_seg, seg_steps, every, h, p, acc, ref, 0, 1, b_roll,
                             1e-6)
    assert np.abs(jac - fd).max() < 1e-5 * np.abs(fd).max()
    # a sample does not depend on the voltages of later segments
    for s in range(0, n_samples, 17):
        later = (s + 1) * every // seg_steps + 1
        assert np.all(jac[2 * s:2 * s + 2, later:n_seg] == 0.0)


def _cold_start_cost(seg_steps: int, every: int, h: float, iterations: int,
                     fd_eps: float | None = None, every_stage: bool = True) -> float:
    """``plan``'s final cost on 60 segments of ``seg_steps`` RK4 steps of h, from every
    voltage at 0.5 V, the beam at 0.2 rad, the main rotor at 200 rad/s."""
    p = Parameters().to_vector()
    n_seg = 60
    x0 = np.array([0.2, 0.0, 0.0, 0.0, 200.0, 0.0])
    ref = horizon.taylor_reference(np.array([0.35, 0.2, 0.0, 0.05, 0.0, 0.0]),
                                   n_seg * seg_steps + 1, h)
    z = np.full(2 * n_seg, 0.5)
    return horizon.plan(z, x0, np.zeros(4), ref, 0, 1, np.array([0.5, 0.5]), p, n_seg,
                        seg_steps, every, h, 0.03, iterations, p[P.u_max],
                        np.empty((n_seg + 1, 6)), fd_eps, every_stage)


def test_plan_with_the_tangent_jacobian_ends_where_forward_differences_do() -> None:
    # the solver as it was (forward-difference Jacobian, 1e-4 V) and with the exact
    # tangent, from the same start on the 5 ms horizon: the same cost to 1 %
    tangent, fd = (_cold_start_cost(10, 4, 0.005, 3, fd_eps) for fd_eps in (None, 1e-4))
    assert tangent == pytest.approx(fd, rel=0.01)


def _once_per_step_error(x, h) -> tuple[float, float]:
    """Largest |A_once - A_exact| of one model step of h from x, and largest |A_exact|,
    where A_once is step_jacobian's derivative with the model's derivative taken at the
    step's start only (the planner's) and A_exact that of central differences of
    model_step."""
    p, acc = Parameters().to_vector(), np.array([0.3, -0.1, 20.0, -5.0])
    ab = np.empty((6, 8))
    got = x.copy()
    horizon.step_jacobian(got, 1.1, -0.6, p, acc, h, ab, horizon.step_work(), False)
    expected = x.copy()
    horizon.model_step(expected, 1.1, -0.6, p, acc, h)
    np.testing.assert_array_equal(got, expected)  # the step itself is unchanged
    exact = central_step_jacobian(x, 1.1, -0.6, p, acc, h)
    return float(np.abs(ab - exact).max()), float(np.abs(exact).max())


@pytest.mark.parametrize("x", KINK_STATES[1:], ids=["rotors-both-ways", "rotors-reversed"])
def test_the_planners_step_derivative_is_the_exact_one_to_second_order_in_h(x) -> None:
    # f' frozen at the step's start: A = I + h f' + O(h^2) as the exact tangent, so the
    # two differ by O(h^2) or less: at most a quarter when h halves (a first-order error
    # would halve); at the shipped 10 ms, by less than 0.1 % of the derivative's scale
    (errors, scales) = zip(*(_once_per_step_error(x, h) for h in (0.01, 0.005, 0.0025)),
                           strict=True)
    assert 0.0 < errors[0] < 1e-3 * scales[0]
    for coarse, fine in itertools.pairwise(errors):
        assert coarse / fine > 3.5


def test_the_planners_derivative_reaches_the_exact_derivatives_minimum() -> None:
    # the shipped horizon (60 segments of 5 steps of 10 ms, a sample every 2 steps) from a
    # cold start far from the plan (the cost falls from 47 to 1.2): the cost is the
    # rollout's whichever derivative guides the solver, so given the iterations to get
    # there, the planner's derivative ends at the exact one's minimum (and the forward
    # differences'), or lower
    costs = {name: _cold_start_cost(5, 2, 0.01, 20, fd_eps, every_stage)
             for name, fd_eps, every_stage in (("exact", None, True),
                                               ("planner", None, False),
                                               ("fd", 1e-4, True))}
    assert costs["exact"] < 0.05 * 47.0  # converged, not stopped early
    assert costs["planner"] <= 1.01 * min(costs["exact"], costs["fd"])
