"""The model's structural terms beyond the paper (docs/model.md, "Structural terms").

Each term is checked against a closed form typed here from its equation (not from the
kernels), so a term whose sign or form is changed fails: the torque it adds at random
states, a free axis decelerated by it, the cable's equilibrium angle, the energy the
cubic cable stores. With every term zero, the paper's runs are those recorded from the
code before the terms existed, bit for bit. The cascade with the terms in its model
tracks a plant having them as well as the paper's plant is tracked, and the same
cascade without them does not (the inversion cancels them).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import twinrotor as tr
from structure_rigs import RIGS, TERM_VALUES, TERMS_OF, rig
from test_model_physics import integrate, kinetic_energy, mass_matrix, potential_energy
from twinrotor.config import ConfigError
from twinrotor.linearize import jacobians
from twinrotor.model.plant import LOCK_PHI, LOCK_PSI, rk4_step
from twinrotor.parameters import (
    STRUCTURAL_TERMS,
    TERM_PARAMETER_NAMES,
    ParameterError,
    Parameters,
)
from twinrotor.sampling import PERTURBED_NAMES
from twinrotor.simulation.batch import simulate_batch
from twinrotor.trim import trim

PAPER = Parameters()

# Final records (every recorded signal) of the paper's scenario, 5 s at 1 ms, as the code
# computed them before the structural terms existed (float.hex of each column).
PAPER_RUNS_5S = {
    "cascade": [
        "0x1.4000000000000p+2", "0x1.ef0d965eea362p-2", "0x1.7a7e0145b8b87p-1",
        "0x1.205b3d0c83e45p-6", "0x1.74f0dceadf97bp-4", "0x1.fac85c4f79589p+7",
        "0x1.c987e91e96528p+7", "0x1.eff74ea5ba73ep-2", "0x1.68500f8a35938p-1",
        "0x1.074fca554f156p-6", "0x1.d8478f061c807p-4", "0x1.fb1271b1539b8p+7",
        "0x1.cac529682cff2p+7", "0x1.7636aa7cec5c9p+0", "0x1.8dc1b4b366073p-1",
        "-0x1.44d98cbf76eb8p-10", "0x1.c1f965a2c5900p-12"],
    "cascade-robust": [
        "0x1.4000000000000p+2", "0x1.b35bca07a3ce4p-2", "0x1.78323367cca3cp-1",
        "0x1.24915769d0c7fp-3", "0x1.4c6c77752d60ap-4", "0x1.e2281c3a536b2p+7",
        "0x1.b6f5bcaee46abp+7", "0x1.eff74ea5ba73ep-2", "0x1.68500f8a35938p-1",
        "0x1.074fca554f156p-6", "0x1.d8478f061c807p-4", "0x1.e1269e2436ca5p+7",
        "0x1.c097fac5d1d86p+7", "0x1.5362dacbb9d9fp+0", "0x1.910257a6b3871p-1",
        "-0x1.090bda8e8c1dap-2", "0x1.8c812193e82bap-5"],
    "cascade-plus": [
        "0x1.4000000000000p+2", "0x1.fadec177d2f12p-2", "0x1.7f22b9ab6fe8ap-1",
        "0x1.3a14a85f63034p-6", "0x1.39e84bf7d9353p-4", "0x1.fb8087e64c4cap+7",
        "0x1.c7f9230860afap+7", "0x1.eff74ea5ba73ep-2", "0x1.68500f8a35938p-1",
        "0x1.074fca554f156p-6", "0x1.d8478f061c807p-4", "0x1.fbaa3cdb768f8p+7",
        "0x1.c85ab396c10a2p+7", "0x1.778ab2b5de88dp+0", "0x1.8d8f9b5e65865p-1",
        "-0x1.3a43703cd0b70p-7", "-0x1.7acb54f2d1d90p-8"],
    "pid": [
        "0x1.4000000000000p+2", "0x1.5fbf2bcda1b4ap-4", "0x1.4a9c6d0d50b17p-1",
        "0x1.69277e3a9c4d4p-5", "0x1.39bd0a5260af1p-2", "0x1.0a79da42a5bfep+8",
        "0x1.688546549bf46p+7", "0x1.eff74ea5ba73ep-2", "0x1.68500f8a35938p-1",
        "0x1.074fca554f156p-6", "0x1.d8478f061c807p-4", "nan", "nan",
        "0x1.9837b6a932ba6p+0", "0x1.e5865aec90a4ap-2", "0x1.269ea0672aeacp-3",
        "-0x1.0ecf9312ea770p-2"],
}  # fmt: skip


# -- the paper's model is untouched ------------------------------------------------------------
@pytest.mark.parametrize("controller", sorted(PAPER_RUNS_5S))
def test_every_term_zero_is_the_paper_run_bit_for_bit(controller: str) -> None:
    final = np.asarray(tr.simulate(duration=5.0, controller=controller).record)[-1]
    expected = np.array([float.fromhex(v) for v in PAPER_RUNS_5S[controller]])
    np.testing.assert_array_equal(final, expected)


def test_the_default_parameters_have_no_term_on_and_the_sampler_leaves_terms_alone() -> None:
    assert PAPER.active_terms == ()
    assert {t for t in STRUCTURAL_TERMS} == set(TERM_VALUES)
    assert not set(TERM_PARAMETER_NAMES) & set(PERTURBED_NAMES)
    for name in RIGS:
        assert set(rig(name).active_terms) == set(TERMS_OF[name]), name


# -- each term against its equation ------------------------------------------------------------
def _qddot(p: Parameters, x: np.ndarray) -> np.ndarray:
    return tr.dynamics(x, np.array([0.7, -0.4]), p)[2:4]


def _typed_term_torque(name: str, p: Parameters, x: np.ndarray) -> np.ndarray:
    """The torque the term adds to the right-hand side of Eq. 45 (docs/model.md), N m."""
    psi, phi, dpsi, dphi, w_m, w_t = x
    c = math.cos(psi)
    if name == "stribeck_friction":
        return -np.array([p.f_spsi * np.sign(dpsi) / (1 + (dpsi / p.v_spsi) ** 2),
                          p.f_sphi * np.sign(dphi) / (1 + (dphi / p.v_sphi) ** 2)])
    if name == "quadratic_drag":
        return -np.array([p.f_qpsi * dpsi * abs(dpsi), p.f_qphi * dphi * abs(dphi)])
    if name == "cubic_cable":
        return np.array([0.0, -p.C_c3 * (phi - p.phi_0) ** 3])
    if name == "asymmetric_cable":
        return np.array([0.0, -p.C_c2 * (phi - p.phi_0) ** 2])
    if name == "linear_reaction":  # the Feedback manual's Kc omega_m, here with cos psi
        return np.array([0.0, -p.C_Rm_lin * w_m * c])
    c_tm = p.C_Tm_pos if w_m >= 0 else p.C_Tm_neg
    if name == "gyroscopic":  # the Feedback manual's k_gy M_1 dphi cos psi, M_1 = C_Tm l_m Omega_m
        return np.array([-p.k_gy * c_tm * p.l_m * w_m * abs(w_m) * dphi * c, 0.0])
    assert name == "linear_thrust"
    c_rm = p.C_Rm_pos if w_m >= 0 else p.C_Rm_neg
    c_tt = p.C_Tt_pos if w_t >= 0 else p.C_Tt_neg
    e = np.array([[c_tm * p.l_m, -p.C_Rt], [-c_rm * c, c_tt * p.l_t * c]])  # Eq. 48
    b_m = p.b_m_pos if w_m >= 0 else p.b_m_neg
    b_t = p.b_t_pos if w_t >= 0 else p.b_t_neg
    return e @ np.array([b_m * w_m, b_t * w_t])


@pytest.mark.parametrize("name", sorted(TERM_VALUES))
def test_each_term_adds_the_torque_of_its_equation(name: str) -> None:
    """M(q) (q_ddot with the term - q_ddot without) equals the term's torque, at random
    states inside the stops, both rotor directions and both signs of the rates."""
    p = rig(name)
    rng = np.random.default_rng(7)
    for _ in range(40):
        x = np.array([rng.uniform(-0.9, 1.0), rng.uniform(-2.0, 2.0), rng.uniform(-1.5, 1.5),
                      rng.uniform(-1.5, 1.5), rng.uniform(-400, 400), rng.uniform(-600, 600)])
        diff = mass_matrix(p, x[0]) @ (_qddot(p, x) - _qddot(PAPER, x))
        expected = _typed_term_torque(name, p, x)
        np.testing.assert_allclose(diff, expected, rtol=1e-9, atol=1e-14)
        assert np.any(np.abs(expected) > 1e-6), "the term must be visible at these states"


def _run_locked(p: Parameters, x0, lock: int, seconds: float, h: float = 1e-3,
                tau_phi: float = 0.0) -> np.ndarray:
    x = np.asarray(x0, dtype=float).copy()
    work = np.empty((5, 6))
    rows = [x.copy()]
    for _ in range(round(seconds / h)):
        rk4_step(x, 0.0, 0.0, p.to_vector(), 0.0, tau_phi, h, work, lock)
        rows.append(x.copy())
    return np.array(rows)


def test_stribeck_friction_alone_stops_a_free_axis_at_its_closed_form_time() -> None:
    """Yaw free (pitch pinned at 0, rotors at rest), only the Stribeck term: M22 dv/dt =
    -f_s / (1 + (v/v_s)^2), so I(v) = v + v^3 / (3 v_s^2) falls linearly at f_s / M22 and
    the axis slows to v at t = (I(v0) - I(v)) M22 / f_s, then stays at rest."""
    p = PAPER.with_overrides(f_vphi=0.0, f_cphi=0.0, C_c=0.0, f_sphi=0.05, v_sphi=0.05)
    m22 = mass_matrix(p, 0.0)[1, 1]
    v0 = 0.1
    rows = _run_locked(p, [0.0, 0.0, 0.0, v0, 0.0, 0.0], LOCK_PSI, 0.6)
    t = np.arange(rows.shape[0]) * 1e-3
    v = rows[:, 3]
    def invariant(w):
        return w + w**3 / (3 * p.v_sphi**2)

    moving = v > 1e-3
    k = int(np.argmin(moving))  # the first step below 1 mrad/s
    assert k > 100 and not moving[k]
    expected = invariant(v0) - p.f_sphi / m22 * t[:k]
    np.testing.assert_allclose(invariant(v[:k]), expected, atol=1e-9)
    t_slow = (invariant(v0) - invariant(1e-3)) * m22 / p.f_sphi
    assert abs(t[k] - t_slow) <= 1e-3
    assert np.all(np.abs(v[k + 5:]) < 2e-4)  # then at rest (sgn chatter only)


def test_quadratic_drag_alone_decelerates_the_pitch_as_one_over_t() -> None:
    """Pitch free without gravity (g = 0), yaw pinned, only the drag: M11 dv/dt = -f_q v|v|,
    v(t) = v0 / (1 + f_q v0 t / M11)."""
    p = PAPER.with_overrides(g=0.0, f_vpsi=0.0, f_cpsi=0.0, f_qpsi=0.02)
    m11 = mass_matrix(p, 0.0)[0, 0]
    rows = _run_locked(p, [-0.6, 0.0, 1.5, 0.0, 0.0, 0.0], LOCK_PHI, 0.8)
    t = np.arange(rows.shape[0]) * 1e-3
    np.testing.assert_allclose(rows[:, 2], 1.5 / (1 + p.f_qpsi * 1.5 * t / m11), rtol=1e-9)


@pytest.mark.parametrize("phi_0", [0.0, 0.3])
def test_cubic_cable_holds_a_constant_torque_at_the_real_root_of_its_cubic(phi_0) -> None:
    """A constant yaw torque tau held by the cable alone: C_c d + C_c3 d^3 = tau with
    d = phi - phi_0 (Cardano's real root), reached by the damped yaw axis."""
    p = PAPER.with_overrides(f_cphi=0.0, f_vphi=0.1, C_c=0.016, C_c3=0.03, phi_0=phi_0)
    tau = 0.02
    a, b = p.C_c / p.C_c3, -tau / p.C_c3  # d^3 + a d + b = 0, one real root (a > 0)
    disc = math.sqrt(b * b / 4 + a**3 / 27)
    d = math.copysign(abs(-b / 2 + disc) ** (1 / 3), -b / 2 + disc) + math.copysign(
        abs(-b / 2 - disc) ** (1 / 3), -b / 2 - disc)
    rows = _run_locked(p, [0.0, phi_0, 0.0, 0.0, 0.0, 0.0], LOCK_PSI, 20.0, h=2e-3,
                       tau_phi=tau)
    assert rows[-1, 1] == pytest.approx(phi_0 + d, abs=1e-6)
    assert abs(rows[-1, 1] - phi_0 - tau / p.C_c) > 0.1  # the linear cable would sit elsewhere


@pytest.mark.parametrize("tau", [0.01, -0.01])
def test_asymmetric_cable_holds_a_constant_torque_at_the_root_of_its_quadratic(tau) -> None:
    """A constant yaw torque tau held by the cable alone: C_c d + C_c2 d^2 = tau, d = phi -
    phi_0, at the root nearest rest, d = 2 tau / (C_c + sqrt(C_c^2 + 4 C_c2 tau)): the
    same torque either way turns the beam by different angles."""
    p = PAPER.with_overrides(f_cphi=0.0, f_vphi=0.05, C_c=0.016, C_c2=0.004, phi_0=0.3)
    d = 2 * tau / (p.C_c + math.sqrt(p.C_c**2 + 4 * p.C_c2 * tau))
    rows = _run_locked(p, [0.0, p.phi_0, 0.0, 0.0, 0.0, 0.0], LOCK_PSI, 80.0, h=2e-3,
                       tau_phi=tau)
    assert rows[-1, 1] == pytest.approx(p.phi_0 + d, abs=1e-6)
    assert abs(rows[-1, 1] - p.phi_0 - tau / p.C_c) > 0.05  # the linear cable: elsewhere


@pytest.mark.parametrize(("cable", "potential"), [
    ({"C_c3": 0.05}, lambda p, d: 0.25 * p.C_c3 * d**4),
    ({"C_c2": 0.02}, lambda p, d: p.C_c2 * d**3 / 3),
], ids=["cubic", "asymmetric"])
def test_a_nonlinear_cable_stores_the_energy_of_its_potential(cable, potential) -> None:
    """No friction, input or reaction torques (rotors at rest): T + V + C_c d^2/2 plus the
    term's potential (C_c3 d^4/4 for the cubic cable, C_c2 d^3/3 for the one-sided one) is
    conserved (Eqs. 27-28 with the cable's potential, d = phi - phi_0); with the term's
    potential left out it is not."""
    zero = dict.fromkeys(("f_vpsi", "f_cpsi", "f_vphi", "f_cphi", "k_gt", "k_gm"), 0.0)
    p = PAPER.with_overrides(**zero, **cable, phi_0=0.2)
    out, bounds, finite = integrate(p, [-0.6, 0.0, 0.2, 1.0, 0.0, 0.0], duration=5.0)
    assert finite and p.psi_min + 0.05 < bounds[0] and bounds[1] < p.psi_max - 0.05
    assert p.phi_min < bounds[2] and bounds[3] < p.phi_max  # no stop was hit
    psi, phi, dpsi, dphi = out[:, 0], out[:, 1], out[:, 2], out[:, 3]
    d = phi - p.phi_0
    quadratic = (kinetic_energy(p, psi, dpsi, dphi) + potential_energy(p, psi)
                 + 0.5 * p.C_c * d**2)
    total = quadratic + potential(p, d)
    assert np.max(np.abs(total - total[0])) / abs(total[0]) < 1e-8
    assert np.max(np.abs(quadratic - quadratic[0])) / abs(total[0]) > 1e-3


# -- trim, linearization and the inversion use the terms ----------------------------------------
def test_trim_with_every_term_is_a_rest_point_of_the_plant_with_them() -> None:
    p = rig("all_terms")
    for psi, phi in [(0.3, 0.5), (-0.2, -1.0), (0.6, 1.5)]:
        point = trim(psi, phi, p)
        d = tr.dynamics(point.state, point.voltage, p)
        np.testing.assert_allclose(d, 0.0, atol=1e-9)
        paper_point = trim(psi, phi, PAPER)
        assert abs(point.omega[0] - paper_point.omega[0]) > 1.0  # the loads moved the speeds


def test_linearization_sees_the_cubic_cable_stiffness() -> None:
    """d q_ddot / d phi at rest = M^-1 [0, -(C_c + 3 C_c3 (phi - phi_0)^2)] (Eq. 45)."""
    p = rig("cable_offset")
    psi, phi = 0.2, 1.2
    point = trim(psi, phi, p)
    a, _ = jacobians(point.state, point.voltage, p)
    k = p.C_c + 3 * p.C_c3 * (phi - p.phi_0) ** 2
    expected = np.linalg.solve(mass_matrix(p, psi), np.array([0.0, -k]))
    np.testing.assert_allclose(a[2:4, 1], expected, rtol=1e-6)


@pytest.fixture(scope="module")
def tracking():
    """The paper's scenario, 20 s at 1 ms, the cascade on three rigs with the rig's terms
    in its model and without them, and on the paper's plant."""
    names = ["all_terms", "gyroscopic", "cubic_cable"]
    plants = [rig(n) for n in names] * 2 + [PAPER]
    models = [rig(n) for n in names] + [PAPER] * len(names) + [PAPER]
    b = simulate_batch({"simulation": {"duration": 20.0}}, params=plants,
                       controller_params=models)
    m = b.metrics_frame()
    errors = m[["e_psi_max_settled", "e_phi_max_settled"]].to_numpy()
    return names, errors, b


def test_the_cascade_with_the_terms_in_its_model_tracks_a_plant_having_them(tracking) -> None:
    names, errors, b = tracking
    assert np.all(b.ok)
    n = len(names)
    nominal = errors[-1]
    for i, name in enumerate(names):
        known, unknown = errors[i], errors[n + i]
        # as well as the paper's plant is tracked (within a factor 2) ...
        assert np.all(known <= 2.0 * nominal), (name, known, nominal)
        # ... while the same cascade on the paper's model misses by far more
        assert np.max(unknown / nominal) > 5.0, (name, unknown, nominal)


def test_lanes_and_the_serial_batch_agree_bit_for_bit_with_every_term() -> None:
    p = [rig("all_terms"), rig("friction_and_cable")] * 2
    kw = dict(params=p, controller_params=p, duration=1.0)
    a = simulate_batch(None, lanes=True, **kw)
    b = simulate_batch(None, lanes=False, **kw)
    np.testing.assert_array_equal(a.final_states, b.final_states)


# -- configuration -----------------------------------------------------------------------------
def test_terms_are_read_from_model_parameters(tmp_path) -> None:
    path = tmp_path / "run.toml"
    path.write_text("[model.parameters]\nC_c3 = 0.008\nk_gy = 0.2\nb_m_pos = 30.0\n")
    cfg = tr.simulate(path, duration=0.01).config
    assert set(cfg.params.active_terms) == {"cubic_cable", "gyroscopic", "linear_thrust"}


@pytest.mark.parametrize("name, value", [("f_spsi", -1e-3), ("v_sphi", 0.0),
                                         ("b_t_neg", -5.0), ("f_qphi", -0.1)])
def test_an_unphysical_term_is_refused_by_name(name, value, tmp_path) -> None:
    with pytest.raises(ParameterError, match=name):
        PAPER.with_overrides(**{name: value})
    path = tmp_path / "run.toml"
    path.write_text(f"[model.parameters]\n{name} = {value}\n")
    with pytest.raises(ConfigError, match=name):
        tr.simulate(path, duration=0.01)
