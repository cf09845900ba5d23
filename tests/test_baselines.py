"""Baseline controllers (PID, LQR) and cascade-plus, checked against closed forms, the
linear design they come from, and the paper's cascade on stated conditions."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from twinrotor.compare import Scenario, compare, default_scenarios, mismatched_plant, run
from twinrotor.config import SimulationConfig, SimulationOptions
from twinrotor.control.designs import (
    CONTROLLERS,
    CascadeController,
    CascadePlusController,
    LqrController,
    PidController,
)
from twinrotor.control.lqr import augment
from twinrotor.control.pid import pid_law
from twinrotor.linearize import smooth_parameters
from twinrotor.model import layout as P
from twinrotor.model.terms import mass_matrix
from twinrotor.parameters import Parameters
from twinrotor.references import ConstantReference, StepReference
from twinrotor.simulation.run import simulate
from twinrotor.trim import trim

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SCEN = {s.name: s for s in default_scenarios()}


@pytest.fixture(scope="module")
def lqr() -> LqrController:
    pytest.importorskip("control")
    return LqrController()


def test_lqr_poles_are_those_of_the_design(lqr: LqrController) -> None:
    d = lqr.design
    Aa, Ba = augment(d.plant.A, d.plant.B)
    eig = np.linalg.eigvals(Aa - Ba @ d.K)
    assert np.allclose(np.sort_complex(eig), np.sort_complex(d.poles), rtol=1e-8)
    assert np.all(eig.real < 0)
    # K is the Riccati gain, solved independently of python-control
    P = scipy.linalg.solve_continuous_are(Aa, Ba, d.Q, d.R)
    assert np.allclose(d.K, np.linalg.solve(d.R, Ba.T @ P), rtol=1e-6, atol=1e-9)


def test_lqr_kernel_matches_the_linear_closed_loop(lqr: LqrController) -> None:
    """Small deviation on the (Coulomb-free) nonlinear plant vs the sampled linear loop."""
    import control

    dt, n = 1e-3, 4000
    op = trim(*lqr.design_point)
    x0 = np.array(op.state)
    x0[0] += 0.01
    x0[1] -= 0.01
    plant = Parameters.from_vector(smooth_parameters())
    scen = Scenario("lin", ConstantReference(*lqr.design_point), n * dt, x0=tuple(x0),
                    plant=plant)  # fmt: skip
    status, _, rec = run(lqr, scen, dt=dt, record_every=1)
    assert status == 0
    sd = control.sample_system(lqr.design.plant, dt)
    z = np.zeros(8)
    z[:6] = x0 - op.state
    traj = [z[:2].copy()]
    for _ in range(n):
        u = -lqr.design.K @ z
        x_next = sd.A @ z[:6] + sd.B @ u
        z[6:] += dt * z[:2]
        z[:6] = x_next
        traj.append(z[:2].copy())
    lin = np.array(traj)
    nl = rec[:, 1:3] - op.state[:2]
    assert np.max(np.abs(nl - lin)) < 0.03 * 0.01


def test_lqr_holds_a_set_point_on_the_nonlinear_plant(lqr: LqrController) -> None:
    scen = Scenario("hold", ConstantReference(0.3, 0.5), 30.0,
                    x0=tuple(trim(0.1, 0.0).state))  # fmt: skip
    status, _, rec = run(lqr, scen)
    assert status == 0
    assert np.abs(rec[-1, 1:3] - [0.3, 0.5]).max() < 1e-3


def test_pid_holds_a_set_point() -> None:
    scen = Scenario("hold", ConstantReference(0.3, 0.2), 60.0,
                    x0=tuple(trim(0.2, 0.0).state))  # fmt: skip
    status, _, rec = run(PidController(), scen)
    assert status == 0
    assert np.abs(rec[-1, 1:3] - [0.3, 0.2]).max() < 2e-3


def test_pid_back_calculation_settles_at_its_closed_form() -> None:
    """Under a constant error that saturates u: v -> u_max + T_t K_I e (and not beyond)."""
    pid = PidController(feedforward=False)
    g, p = pid.gains_vector(), pid.params_vector()
    x = np.zeros(6)
    ref = np.array([1.0, 3.0, 0, 0, 0, 0])  # kp e beyond u_max on both axes
    cstate, diag = np.zeros(8), np.zeros(4)
    for _ in range(20000):
        v = pid_law(x, ref, g, p, cstate, 1e-3, diag)
    e = ref[:2]
    expected = p[P.u_max] + np.array(pid.tt) * np.array(pid.ki) * e
    assert np.allclose(v[:2], expected, rtol=1e-6)


def test_cascade_plus_without_additions_is_the_paper_law() -> None:
    plain = CascadePlusController(ki_m=(0.0, 0.0), feedforward=False, reaction=(False, False))
    scen = Scenario("short", SCEN["paper"].reference, 5.0, x0=(0.0,) * 6)
    r0 = run(CascadeController(), scen)[2]
    r1 = run(plain, scen)[2]
    assert np.array_equal(r0, r1)


def test_paper_cascade_offset_under_disturbance_is_the_closed_form() -> None:
    """Eq. 63 with a torque tau: e_ss = K_P^-1 M(q)^-1 tau; integral action removes it."""
    scen = SCEN["disturbance"]
    df = compare([CascadeController(), CascadePlusController()], [scen])
    q = scen.reference.evaluate(0.0)[:2]
    e_ss = np.linalg.solve(mass_matrix(q), scen.tau) / np.array(CascadeController().kp_m)
    paper = df.set_index("controller").loc["cascade"]
    plus = df.set_index("controller").loc["cascade-plus"]
    assert [paper.ss_psi, paper.ss_phi] == pytest.approx(e_ss, rel=0.02)
    assert abs(plus.ss_psi) < 0.01 * abs(e_ss[0])
    assert abs(plus.ss_phi) < 0.02 * abs(e_ss[1])


def test_cascade_plus_beats_the_paper_under_thrust_error() -> None:
    """True thrust coefficients 15 % low, controllers on nominal parameters, paper reference."""
    scen = Scenario("thrust", SCEN["paper"].reference, 120.0, x0=(0.0,) * 6,
                    plant=mismatched_plant(0.85), settle_time=60.0)  # fmt: skip
    df = compare([CascadeController(), CascadePlusController()], [scen]).set_index("controller")
    paper, plus = df.loc["cascade"], df.loc["cascade-plus"]
    assert paper.rms_settled_psi > 0.02  # the paper's PD leaves an offset...
    assert plus.rms_settled_psi < 0.1 * paper.rms_settled_psi  # ...integral action removes it
    assert plus.rms_settled_phi < 0.5 * paper.rms_settled_phi


def test_compare_frame_shape() -> None:
    scen = [Scenario("s", ConstantReference(0.2, 0.0), 2.0, steps=((0.0, 0.2), None))]
    df = compare({"a": CascadeController(), "b": PidController()}, scen)
    assert list(df.controller) == ["a", "b"]
    for col in ("rms_psi", "max_phi", "settling_psi", "overshoot_psi", "energy", "saturated"):
        assert col in df
    assert np.isnan(df.overshoot_phi).all()
    assert (df.status == 0).all()


@pytest.mark.parametrize("name", ["pid", "lqr", "cascade-plus"])
def test_config_keys_are_dataclass_fields(name: str) -> None:
    pytest.importorskip("control")
    with (CONFIGS / f"{name}.toml").open("rb") as fh:
        section = dict(tomllib.load(fh)["controller"])
    cls = CONTROLLERS[section.pop("kind")]
    assert cls.name == name
    design = cls(**section)
    assert np.all(np.isfinite(design.gains_vector()))


def test_invalid_gains_are_rejected() -> None:
    with pytest.raises(ValueError, match="Hurwitz"):
        CascadePlusController(ki_m=(200.0, 0.5))
    with pytest.raises(ValueError, match="'kp'"):
        PidController(kp=(1.0,))


# -- compare's step and effort figures, recomputed by hand from a full-rate record -------
def test_compare_figures_match_a_hand_computation():
    step = StepReference(0.0, 0.4, 1.0, 0.3, 0.0, 0.0)
    scen = Scenario("step", step, 12.0, event_time=1.0, steps=((0.0, 0.4), None),
                    settle_time=8.0, band=0.01)
    design = CONTROLLERS["lqr"]()
    row = compare({"lqr": design}, [scen]).iloc[0]

    x0 = tuple(trim(0.0, 0.0).state)
    cfg = SimulationConfig(controller=design, reference=step, initial_state=x0, duration=12.0,
                           options=SimulationOptions(settle_time=8.0, band=0.01))
    rec = simulate(cfg).record
    t, psi, psi_ref = rec[:, 0], rec[:, 1], rec[:, 7]
    u = rec[:-1, 13:15]  # the voltage held over each of the n periods
    overshoot = 100 * max(0.0, (psi.max() - 0.4) / 0.4)
    outside = np.flatnonzero(np.abs(psi[:-1] - psi_ref[:-1]) >= 0.01)
    settling = t[outside[-1] + 1] - 1.0
    energy = float(np.sum(u**2) * 1e-3)
    saturated = max(np.count_nonzero(np.abs(u[:, j]) >= 2.5) for j in range(2)) * 1e-3
    tail = t >= 0.9 * 12.0
    offset = float(np.mean(psi[tail] - psi_ref[tail]))

    assert overshoot > 5.0 and saturated > 0.0  # LQR overshoots and saturates on this step
    assert row["overshoot_psi"] == pytest.approx(overshoot, rel=1e-12)
    assert row["settling_psi"] == pytest.approx(settling, rel=1e-12)
    assert row["energy"] == pytest.approx(energy, rel=1e-12)
    assert row["saturated"] == pytest.approx(saturated, rel=1e-12)
    assert row["ss_psi"] == pytest.approx(offset, rel=1e-9, abs=1e-15)
    assert np.isnan(row["overshoot_phi"])
