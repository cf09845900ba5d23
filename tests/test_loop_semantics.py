"""The closed loop's timing and sensor semantics, and the baselines' laws, against
hand-built expectations.

Each test here pins one documented rule with numbers computed independently of the code
under test (a hand-built sequence, a closed form, sample statistics), so that a slip in
the rule (a delay one sample off, a floor instead of a round, swapped noise axes, a
filter coefficient inverted, a threshold or a sign changed) fails a test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import twinrotor as tr
from twinrotor.control.cascade import cascade_law
from twinrotor.control.cascade_plus import cascade_plus_law
from twinrotor.control.designs import CascadePlusController, LqrController, PidController
from twinrotor.control.dispatch import DIAG_SIZE, STATE_SIZE
from twinrotor.control.lqr import lqr_law
from twinrotor.control.pid import pid_law
from twinrotor.simulation.run import resolve_config
from twinrotor.trim import trim

DT = 1e-3


class Recorder:
    """A Python controller that plays a fixed voltage sequence and keeps what it saw."""

    def __init__(self, volts: np.ndarray) -> None:
        self.volts = volts
        self.seen: list[np.ndarray] = []

    def reset(self) -> None:
        self.seen.clear()

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        k = round(t / DT)
        self.seen.append(x.copy())
        return self.volts[k]


def _run(tables: dict, volts: np.ndarray) -> tuple[tr.Result, np.ndarray]:
    recorder = Recorder(volts)
    result = tr.simulate(tables, controller=recorder)
    return result, np.array(recorder.seen)


def _ramp(n: int) -> np.ndarray:
    k = np.arange(n + 1, dtype=np.float64)
    return np.column_stack([0.01 * (k + 1), -0.005 * (k + 1)])


# -- actuator delay --------------------------------------------------------------------
@pytest.mark.parametrize("delay_steps", [0, 1, 3])
def test_delay_applies_the_command_of_d_periods_earlier(delay_steps):
    n = 200
    volts = _ramp(n)
    tables = {"simulation": {"duration": n * DT, "dt": DT},
              "actuators": {"delay": delay_steps * DT}}
    result, _ = _run(tables, volts)
    expected = np.zeros((n + 1, 2))  # 0 V until the first command comes out
    expected[delay_steps:] = volts[: n + 1 - delay_steps]
    applied = np.column_stack([result["u_m"], result["u_t"]])
    np.testing.assert_array_equal(applied, expected)


def test_compiled_delay_equals_the_python_path_bit_for_bit():
    cfg = resolve_config({"simulation": {"duration": 3.0}, "actuators": {"delay": 0.004},
                          "sensors": {"noise_psi": 1e-3, "resolution_phi": 2 * math.pi / 1024},
                          "disturbance": {"torque_std": 1e-4}})
    compiled = tr.simulate(cfg)
    python = tr.simulate(cfg, controller=cfg.controller.sampled(cfg.reference, cfg.dt))
    np.testing.assert_array_equal(compiled.record, python.record)
    np.testing.assert_array_equal(list(compiled.metrics.values()), list(python.metrics.values()))
    # the delay is there: the first 4 samples apply 0 V although the cascade asks for more
    assert np.all(compiled["u_m"][:4] == 0.0) and compiled["u_m"][4] != 0.0


@pytest.mark.parametrize("tables", [
    {},  # the plant's state and parameters: the law shares the plant's model terms
    {"controller": {"kind": "cascade", "parameters": {"C_c": 0.017, "m_tr": 0.23}}},
    {"sensors": {"noise_psi": 1e-3}},
    {"sensors": {"bias_omega_m": 0.5}},
    {"estimator": {"kind": "kalman"}, "sensors": {"resolution_psi": 2 * math.pi / 4096}},
    {"simulation": {"substeps": 3}},
    {"model": {"parameters": {"f_spsi": 2e-3, "C_c2": 0.004, "k_gy": 0.05, "b_m_pos": 20.0}}},
], ids=["shared", "other parameters", "noisy", "tacho bias", "estimated rates", "substeps",
        "structural terms"])
def test_the_compiled_cascade_equals_the_python_path_whether_or_not_it_shares_terms(tables):
    """The compiled loop hands the cascade the model terms it computed for the plant's
    first RK4 stage when the law sees the plant's state and parameters bit for bit; the
    Python path (``SampledController``) never does. A law that took the plant's terms
    at another state or with other parameters would differ from the Python path here."""
    tables = {**tables, "simulation": {"duration": 3.0, **tables.get("simulation", {})}}
    cfg = resolve_config(tables)
    compiled = tr.simulate(cfg)
    python = tr.simulate(cfg, controller=cfg.controller.sampled(cfg.reference, cfg.dt))
    np.testing.assert_array_equal(compiled.record, python.record)
    assert compiled["u_m"][1] != 0.0  # the law ran


def test_same_value_tells_signed_zeros_and_nan_apart():
    from twinrotor.simulation.step import same_value, same_vector

    assert same_value(1.5, 1.5) and same_value(-0.0, -0.0)
    assert not same_value(0.0, -0.0) and not same_value(-0.0, 0.0)
    assert not same_value(math.nan, math.nan) and not same_value(1.0, np.nextafter(1.0, 2))
    a = np.array([0.0, 1.0, -2.0])
    assert same_vector(a, a.copy())
    assert not same_vector(a, a[:2]) and not same_vector(a, np.array([0.0, 1.0, -2.5]))
    assert not same_vector(a, np.array([-0.0, 1.0, -2.0]))


# -- sensors -------------------------------------------------------------------------
def test_encoder_rounds_to_the_nearest_count():
    r = 2 * math.pi / 256
    n = 3000
    volts = np.tile([1.8, 0.6], (n + 1, 1))  # the beam swings up and the yaw turns
    tables = {"simulation": {"duration": n * DT},
              "sensors": {"resolution_psi": r, "resolution_phi": r}}
    result, seen = _run(tables, volts)
    for axis, name in ((0, "psi"), (1, "phi")):
        true, measured = result[name], seen[:, axis]
        counts = measured / r
        np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-9)
        err = measured - true
        assert np.max(np.abs(err)) <= r / 2 + 1e-12  # nearest count: within half a count
        assert abs(np.mean(err)) < r / 8  # unbiased (a floor is biased by -r/2)
        assert np.ptp(true) > 10 * r  # the signal crossed many counts
    np.testing.assert_array_equal(seen[:, 2:], result.record[:, 3:7])  # rates untouched


def test_noise_goes_to_the_axis_it_is_configured_for():
    n = 20000
    volts = np.zeros((n + 1, 2))
    stds = {"noise_psi": 2e-3, "noise_phi": 2e-5, "noise_omega": 0.5}
    tables = {"simulation": {"duration": n * DT, "seed": 7}, "sensors": stds}
    result, seen = _run(tables, volts)
    true = result.record[:, 1:7]
    err = seen - true
    for col, key in ((0, "noise_psi"), (1, "noise_phi"), (4, "noise_omega"),
                     (5, "noise_omega")):
        assert np.std(err[:, col]) == pytest.approx(stds[key], rel=0.03), key
        assert abs(np.mean(err[:, col])) < 4 * stds[key] / math.sqrt(n)
    np.testing.assert_array_equal(err[:, 2:4], 0.0)
    assert abs(np.corrcoef(err[:, 0], err[:, 1])[0, 1]) < 0.05  # independent draws


def test_tacho_bias_is_a_constant_offset_on_each_rotor_speed():
    n = 500
    volts = np.tile([1.5, 0.8], (n + 1, 1))
    tables = {"simulation": {"duration": n * DT},
              "sensors": {"bias_omega_m": 3.0, "bias_omega_t": -2.0}}
    result, seen = _run(tables, volts)
    np.testing.assert_allclose(seen[:, 4] - result["omega_m"], 3.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(seen[:, 5] - result["omega_t"], -2.0, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(seen[:, :4], result.record[:, 1:5])


# -- PID derivative filter -------------------------------------------------------------
def test_pid_derivative_filter_closed_form():
    """y_k = v k dt (a ramp): d_k = v (1 - a^k), a = T_f / (T_f + dt)."""
    tf, v = 0.02, 0.3
    design = PidController(kp=(0.0, 0.0), ki=(0.0, 0.0), kd=(1.0, 1.0), tf=(tf, tf),
                           feedforward=False)
    gains, p = design.gains_vector(), design.params_vector()
    cstate = np.zeros(STATE_SIZE)
    diag = np.empty(DIAG_SIZE)
    a = tf / (tf + DT)
    for k in range(50):
        x = np.array([v * k * DT, -v * k * DT, 0.0, 0.0, 0.0, 0.0])
        ref = np.zeros(6)
        pid_law(x, ref, gains, p, cstate, DT, diag)
        d_expected = v * (1.0 - a**k)
        assert diag[2] == pytest.approx(-d_expected, rel=1e-12, abs=1e-15)
        assert diag[3] == pytest.approx(d_expected, rel=1e-12, abs=1e-15)


# -- cascade-plus: anti-windup and feed-forward ------------------------------------------
def _hover(psi: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    op = trim(psi, 0.0)
    x = np.array(op.state, dtype=np.float64)
    ref = np.zeros(6)
    ref[0] = psi
    return x, ref


@pytest.mark.parametrize("ratio, integrates", [(0.9, True), (1.1, False)])
def test_cascade_plus_integrates_only_inside_its_band(ratio, integrates):
    band = 0.02
    design = CascadePlusController(integral_band=(band, band), feedforward=False,
                                   reaction=(False, False))
    gains, p = design.gains_vector(), design.params_vector()
    x, ref = _hover()
    e = ratio * band
    x[0] += e
    cstate = np.zeros(STATE_SIZE)
    u_m, u_t, status = cascade_plus_law(x, ref, gains, p, cstate, DT, np.empty(DIAG_SIZE))
    assert status == 0 and abs(u_m) < 2.5 and abs(u_t) < 2.5  # not saturated
    assert cstate[0] == (DT * (x[0] - ref[0]) if integrates else 0.0)
    assert cstate[1] == 0.0  # no yaw error, nothing stored


def test_cascade_plus_holds_its_integrators_while_saturated():
    design = CascadePlusController(integral_band=(1.0, 1.0), feedforward=False,
                                   reaction=(False, False))
    gains, p = design.gains_vector(), design.params_vector()
    x, ref = _hover()
    x[0] += 0.01
    for omega_error, saturated in ((-5.0, False), (-60.0, True), (-150.0, True)):
        xs = x.copy()
        xs[4] += omega_error  # the inner loop asks for more voltage
        cstate = np.zeros(STATE_SIZE)
        u_m, _, _ = cascade_plus_law(xs, ref, gains, p, cstate, DT, np.empty(DIAG_SIZE))
        assert (abs(u_m) >= 2.5) == saturated, u_m
        assert cstate[0] == (0.0 if saturated else DT * (x[0] - ref[0]))


def test_cascade_plus_feedforward_is_the_difference_of_the_reference_speed():
    """u(ff on) - u(ff off) = [omega*_ref(t_k) - omega*_ref(t_k-1)] / dt / n (Eq. 55), with
    omega*_ref from Eqs. 61 and 64 at the reference state, Coulomb term excluded."""
    on = CascadePlusController(feedforward=True, reaction=(False, False))
    off = CascadePlusController(feedforward=False, reaction=(False, False))
    p = on.params_vector()
    x, _ = _hover(0.2)
    refs = [np.array([0.2, 0.1, 0.0, 0.0, 0.0, 0.0]), np.array([0.25, 0.15, 0.5, 0.4, 0.0, 0.0])]
    u = {}
    for label, design in (("on", on), ("off", off)):
        cstate = np.zeros(STATE_SIZE)
        for ref in refs:
            u[label] = cascade_plus_law(x, ref, design.gains_vector(), p, cstate, DT,
                                        np.empty(DIAG_SIZE))[:2]
    # the reference rotor speeds: the paper's law evaluated at the reference state, with
    # the Coulomb steps left out (a model without Coulomb friction)
    smooth = tr.Parameters().with_overrides(f_cpsi=0.0, f_cphi=0.0).to_vector()
    speeds = []
    for ref in refs:
        xr = np.concatenate([ref[:4], x[4:]])
        diag = np.empty(DIAG_SIZE)
        cascade_law(xr, ref, on.gains_vector()[:6], smooth, diag)
        speeds.append(diag[:2].copy())
    ff = (speeds[1] - speeds[0]) / DT
    n_m = tr.n_matrix(tr.Parameters())
    assert abs(ff[0]) > 100.0  # a real feed-forward, not a rounding residue
    np.testing.assert_allclose(np.subtract(u["on"], u["off"]), ff / np.diag(n_m), rtol=1e-9)


# -- LQR: conditional integration ------------------------------------------------------
def test_lqr_integrates_only_while_neither_voltage_saturates():
    design = LqrController()
    gains, p = design.gains_vector(), design.params_vector()
    x, ref = _hover(0.4)
    for offset, saturated in ((0.002, False), (0.5, True)):
        xs = x.copy()
        xs[0] += offset
        cstate = np.zeros(STATE_SIZE)
        u_m, u_t, status = lqr_law(xs, ref, gains, p, cstate, DT, np.empty(DIAG_SIZE))
        assert status == 0
        assert (max(abs(u_m), abs(u_t)) >= 2.5) == saturated, (u_m, u_t)
        expected = 0.0 if saturated else DT * (xs[0] - ref[0])
        assert cstate[0] == expected and cstate[1] == 0.0
