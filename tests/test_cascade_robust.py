"""cascade-robust: its observers against closed forms, its anti-windup under saturation,
the kind in ``compare`` and ``montecarlo``, and no one-sample voltage jumps."""

from __future__ import annotations

import importlib.util
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from twinrotor import simulate
from twinrotor.cli import main
from twinrotor.compare import compare, default_scenarios
from twinrotor.config import SimulationConfig, SimulationOptions
from twinrotor.control import cascade_robust as R
from twinrotor.control import cascade_robust_stages
from twinrotor.control.designs import CONTROLLERS, CascadeRobustController
from twinrotor.model import layout as P
from twinrotor.model.electrical import gamma_terms
from twinrotor.parameters import Parameters
from twinrotor.references import ConstantReference, PaperReference
from twinrotor.trim import trim

ROOT = Path(__file__).resolve().parents[1]
SCEN = {s.name: s for s in default_scenarios()}


def _hold(design, plant, tau, duration, q=(0.3, 0.0)):
    """Hold q from the trim of ``plant`` through the sampled (Python) controller, so its
    internal state can be read at the end. Returns (result, cstate)."""
    ref = ConstantReference(*q)
    ctrl = design.sampled(ref, 1e-3)
    cfg = SimulationConfig(
        params=plant, controller=design, reference=ref,
        initial_state=tuple(trim(q[0], q[1], plant).state), duration=duration,
        options=SimulationOptions(torque_psi=tau[0], torque_phi=tau[1]),
    )  # fmt: skip
    res = simulate(cfg, controller=ctrl)
    return res, ctrl._cstate


def test_torque_observer_converges_to_the_injected_torque() -> None:
    # On the nominal plant at rest, M q_ddot + D + T_r - E Omega = tau, so the steady
    # state of the lumped-torque observer is the injected torque, up to the Coulomb term,
    # whose value at q_dot ~ 0 (stick-slip) lies anywhere in [-f_c, f_c]; the law
    # (Eq. 61 with d_hat) then holds q* with no offset (the paper's law keeps
    # e = (K_P^m)^-1 M^-1 tau = (0.0233, 0.0773) rad here).
    nom = Parameters()
    tau = (0.02, 0.01)
    res, cstate = _hold(CascadeRobustController(), nom, tau, 20.0)
    assert abs(cstate[R.D_PSI] - tau[0]) < nom.f_cpsi
    assert abs(cstate[R.D_PHI] - tau[1]) < nom.f_cphi
    # what is left is that stick-slip (about 1e-4 rad on yaw): under 1 % of Eq. 63's offset
    assert abs(res["psi"][-1] - 0.3) < 0.01 * 0.0233 and abs(res["phi"][-1]) < 0.01 * 0.0773


def test_rotor_observer_converges_to_the_electrical_mismatch() -> None:
    # A plant whose motor gains k_um, k_ut are 10 % above nominal: at rest the rotor
    # observer's estimate equals omega_dot - N_nom u - Gamma_nom(omega) with omega_dot = 0,
    # i.e. (N_true - N_nom) u + Gamma_true - Gamma_nom, computed here from the final state.
    # Coulomb friction is removed from both models so that the rest is exact (no stick-slip).
    nom = Parameters().with_overrides(f_cpsi=0.0, f_cphi=0.0)
    plant = nom.with_overrides(k_um=1.1 * nom.k_um, k_ut=1.1 * nom.k_ut)
    res, cstate = _hold(CascadeRobustController(params=nom), plant, (0.0, 0.0), 20.0)
    pn, pt = nom.to_vector(), plant.to_vector()
    w_m, w_t, u_m, u_t = res["omega_m"][-1], res["omega_t"][-1], res["u_m"][-1], res["u_t"][-1]
    gn, gt = gamma_terms(w_m, w_t, pn), gamma_terms(w_m, w_t, pt)
    expect_m = (pt[P.n_m] - pn[P.n_m]) * u_m + gt[0] - gn[0]
    expect_t = (pt[P.n_t] - pn[P.n_t]) * u_t + gt[1] - gn[1]
    assert abs(expect_m) > 1.0  # the mismatch is not negligible
    assert cstate[R.DE_M] == pytest.approx(expect_m, rel=1e-5)
    assert cstate[R.DE_T] == pytest.approx(expect_t, rel=1e-5, abs=1e-6)
    assert res["omega_m"][-1] == pytest.approx(res["omega_m_ref"][-1], rel=1e-6)


def test_disturbance_scenario_has_no_steady_state_error() -> None:
    df = compare([CascadeRobustController()], [SCEN["disturbance"]])
    assert abs(df.ss_psi[0]) < 1e-4 and abs(df.ss_phi[0]) < 1e-4


def test_saturation_winds_up_no_estimate_and_the_rotor_observer_reads_the_applied_voltage(
) -> None:
    # 1 N m on pitch is beyond what the main rotor can give at 2.5 V: u_m saturates for
    # the whole run. The observer reads the measured rotor speeds, so it does not wind
    # up past its clamp; the integral (switched on here) is held by back-calculation
    # well inside its clamp, where e_q + (u - sat u) / aw_gain = 0.
    design = CascadeRobustController(ki_m=(2.0, 0.3), integral_limit=10.0)
    plant = Parameters()
    res, cstate = _hold(design, plant, (1.0, 0.0), 10.0)
    saturated = np.abs(res["u_m"]) >= 2.5 - 1e-12
    assert saturated.mean() > 0.6 and saturated[-1000:].all()
    assert abs(cstate[R.D_PSI]) <= design.torque_limit
    assert 0.0 < abs(cstate[R.Z_PSI]) < 0.5 * design.integral_limit
    assert np.all(np.isfinite(cstate))
    # The plant is the controller's model, so Eq. 9 holds with the voltage the rotor got:
    # omega_dot - N sat(u) - Gamma(omega) = 0, and at the end (omega settled) the rotor
    # observers hold nothing but the sample's Euler error. A read of the law's unsaturated
    # voltage would leave N (u - sat u) in the estimate (hundreds of rad/s^2).
    n_u_max = plant.to_vector()[P.n_m] * plant.u_max
    assert abs(res["omega_m"][-1] - res["omega_m"][-100]) < 1e-6 * abs(res["omega_m"][-1])
    assert abs(cstate[R.DE_M]) < 1e-4 * n_u_max and abs(cstate[R.DE_T]) < 1e-4 * n_u_max


def _voltage_jumps():
    spec = importlib.util.spec_from_file_location("vj", ROOT / "studies" / "voltage_jumps.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", ["cascade-robust", "cascade-plus"])
def test_no_one_sample_voltage_jumps_on_the_paper_run(name: str) -> None:
    # 60 s of the paper run contain reversals of dpsi* (21.2 s) and dphi* (30.7, 49.3 s),
    # where cascade-plus's feed-forward used to jump by up to 3.5 V.
    vj = _voltage_jumps()
    cfg = SimulationConfig(controller=CONTROLLERS[name](), reference=PaperReference(),
                           duration=60.0)  # fmt: skip
    res = simulate(cfg)
    assert len(vj.voltage_jumps(res, 0.3, 20.0)) == 0
    assert vj.largest_jump(res, 20.0) < 0.1


def test_voltage_jump_counter_counts_a_hand_built_record() -> None:
    vj = _voltage_jumps()
    t = np.arange(6) * 10.0
    u_m = np.array([0.0, 1.0, 1.1, 1.5, 1.5, 0.0])
    u_t = np.array([0.0, 0.0, 0.0, 0.0, -0.4, -0.4])

    class Rec:
        def __getitem__(self, k):
            return {"t": t, "u_m": u_m, "u_t": u_t}[k]

    # jumps after t = 20 s: 1.1 -> 1.5 at 30 s (0.4), u_t 0 -> -0.4 at 40 s, 1.5 -> 0 at 50 s
    assert list(vj.voltage_jumps(Rec(), 0.3, 20.0)) == [30.0, 40.0, 50.0]
    assert vj.largest_jump(Rec(), 20.0) == pytest.approx(1.5)


def test_config_file_gives_the_defaults_and_bad_values_are_named() -> None:
    with (ROOT / "configs" / "cascade-robust.toml").open("rb") as fh:
        section, moved = cascade_robust_stages.flatten(tomllib.load(fh)["controller"])
    assert moved == []  # every stage's settings in its sub-table
    assert CONTROLLERS[section.pop("kind")](**section) == CascadeRobustController()
    with pytest.raises(ValueError, match="'observer_time'"):
        CascadeRobustController(observer_time=(-0.1, 0.2))
    with pytest.raises(ValueError, match="'torque_limit'"):
        CascadeRobustController(torque_limit=0.0)
    with pytest.raises(ValueError, match="Hurwitz"):
        CascadeRobustController(ki_m=(200.0, 0.0))


def test_compare_cli_accepts_the_kind(tmp_path) -> None:
    out = tmp_path / "cmp"
    code = main(["compare", "--controllers", "cascade,cascade-robust", "--scenarios",
                 "disturbance", "--out", str(out)])  # fmt: skip
    assert code == 0
    rows = pd.read_csv(out / "comparison.csv").set_index("controller")
    assert rows.loc["cascade-robust", "rms_settled_psi"] < 1e-3 * rows.loc["cascade",
                                                                           "rms_settled_psi"]


@pytest.mark.slow  # a Monte Carlo study of cascade-robust in a process
def test_montecarlo_cli_accepts_the_kind(tmp_path) -> None:
    out = tmp_path / "mc"
    code = main(["montecarlo", "--config", str(ROOT / "configs" / "montecarlo-cascade-robust.toml"),
                 "--runs", "2", "--duration", "4", "--after", "2", "--no-progress",
                 "--no-plots", "--out", str(out)])  # fmt: skip
    assert code == 0
    table = pd.read_parquet(out / "runs.parquet")
    assert len(table) == 2 and (table.status == 0).all()


@pytest.mark.parametrize("study", ["montecarlo-cascade-robust.toml",
                                   "montecarlo-cascade-robust-20.toml"])
def test_study_files_use_the_tuning_of_the_controller_config(study) -> None:
    # the studies repeat configs/cascade-robust.toml's [controller] table (TOML has no
    # include); a retune of one file without the others would measure another controller
    tables = []
    for name in ("cascade-robust.toml", study):
        with (ROOT / "configs" / name).open("rb") as fh:
            tables.append(tomllib.load(fh)["controller"])
    assert tables[0] == tables[1]


def test_reaction_zero_is_the_positive_root_of_det_b() -> None:
    # det([E 2|omega| + K s]) built from the parameters by hand (Eqs. 48, 53), its
    # quadratic from three samples, and numpy's roots: the positive one is the kernel's z.
    # A structural reaction linear in omega_m adds its -C_Rm_lin cos psi to B0_21.
    cases = [(0.6, 260.0, 150.0), (0.3, 50.0, 85.0), (0.4, -60.0, -40.0)]
    for p, (psi, om_m, om_t) in [(q, x) for q in (Parameters(),
                                                  Parameters(C_Rm_lin=1.2e-4)) for x in cases]:
        c = np.cos(psi)
        e = np.array([[(p.C_Tm_pos if om_m >= 0 else p.C_Tm_neg) * p.l_m, -p.C_Rt],
                      [-(p.C_Rm_pos if om_m >= 0 else p.C_Rm_neg) * c,
                       (p.C_Tt_pos if om_t >= 0 else p.C_Tt_neg) * p.l_t * c]])  # fmt: skip
        b0 = e @ np.diag([2 * abs(om_m), 2 * abs(om_t)])
        b0[1, 0] -= p.C_Rm_lin * c
        k = np.array([[0.0, p.k_gt], [p.k_gm * c, 0.0]])
        s = np.array([0.0, 1.0, 2.0])
        dets = [np.linalg.det(b0 + k * si) for si in s]
        roots = np.roots(np.polyfit(s, dets, 2))
        expect = roots[roots.real > 0].real
        assert len(expect) == 1
        assert R.reaction_zero(psi, om_m, om_t, p.to_vector()) == pytest.approx(expect[0],
                                                                                rel=1e-6)
    # without reaction torques there is no such zero
    free = Parameters(k_gm=0.0).to_vector()
    assert R.reaction_zero(0.3, 50.0, 85.0, free) == np.inf


def test_schedule_factor_is_the_clamped_ratio() -> None:
    p = Parameters().to_vector()
    x = np.array([0.3, 0.0, 0.0, 0.0, 50.0, 85.0])
    z = R.reaction_zero(0.3, 50.0, 85.0, p)
    assert 2.0 < z < 6.0  # a weak-gravity plant's low-speed regime
    for z_ref, floor, expect in [(0.0, 0.4, 1.0), (z / 0.7, 0.4, 0.7), (z / 0.1, 0.4, 0.4),
                                 (0.5 * z, 0.4, 1.0)]:
        g = CascadeRobustController(reaction_zero=z_ref, zero_floor=floor).gains_vector()
        assert R.schedule_factor(x, g, p) == pytest.approx(expect, rel=1e-12)


def test_observer_removes_a_constant_torque_with_the_schedule_at_its_floor() -> None:
    # reaction_zero far above any z: lambda = zero_floor = 0.4 throughout, the loop 2.5 x
    # slower; the observer (time constants 1.25 / 0.5 s) still ends on the injected torque
    # and the law holds q* within 1 % of the paper's offset (as in the first test).
    nom = Parameters()
    tau = (0.02, 0.01)
    design = CascadeRobustController(reaction_zero=1e6)
    res, cstate = _hold(design, nom, tau, 30.0)
    assert abs(cstate[R.D_PSI] - tau[0]) < nom.f_cpsi
    assert abs(cstate[R.D_PHI] - tau[1]) < nom.f_cphi
    assert abs(res["psi"][-1] - 0.3) < 0.01 * 0.0233 and abs(res["phi"][-1]) < 0.01 * 0.0773


def test_new_keys_reject_bad_values_by_name() -> None:
    with pytest.raises(ValueError, match="'zero_floor'"):
        CascadeRobustController(zero_floor=0.0)
    with pytest.raises(ValueError, match="'reaction_zero'"):
        CascadeRobustController(reaction_zero=-1.0)
    with pytest.raises(ValueError, match="'reaction_limit'"):
        CascadeRobustController(reaction_limit=0.0)


def test_the_schedule_scales_the_outer_loops_poles_by_lambda() -> None:
    # the lambda schedule:
    # gamma_m = q_ddot* - lambda K_D (q_dot - q_dot*) - lambda^2 K_P clamp(q - q*),
    # read from the law's diagnostics at its first sample (no observer state yet), with
    # the reference zero set so that lambda = 0.7 at this state
    p = Parameters().to_vector()
    x = np.array([0.3, 0.1, 0.2, -0.1, 50.0, 85.0])
    ref = np.array([0.32, 0.0, 0.1, 0.05, 0.5, -0.3])
    z = R.reaction_zero(x[0], x[4], x[5], p)
    design = CascadeRobustController(reaction_zero=z / 0.7, zero_floor=0.4, horizon=0.0,
                                     error_limit=(0.05, 0.05))
    gains = design.gains_vector()
    lam = 0.7
    diag = np.empty(4)
    R.cascade_robust_law(0.0, x, ref, gains, p, np.zeros(R.STATE_SLOTS), 1e-3, diag)
    e = np.clip(x[:2] - ref[:2], -0.05, 0.05)  # the yaw error (0.1 rad) is clamped
    kd, kp = np.array(design.kd_m), np.array(design.kp_m)
    expect = ref[4:6] - lam * kd * (x[2:4] - ref[2:4]) - lam ** 2 * kp * e
    np.testing.assert_allclose(diag[2:4], expect, rtol=1e-12)


def test_reaction_feedforward_is_the_reaction_torque_of_each_rotors_acceleration() -> None:
    # the reaction feed-forward:
    # Eq. 61 gets T(q, omega_dot*) of Eq. 53, the tail rotor's k_gt omega_dot_t on
    # pitch and the main rotor's k_gm cos(psi) omega_dot_m on yaw. The law takes a torque
    # estimate d_hat the same way (Omega* from M gamma + D - d), so the feed-forward's
    # Omega* is the plain law's with d_hat set to those two torques.
    p = Parameters().to_vector()
    x = np.array([0.4, 0.2, 0.1, -0.05, 180.0, 60.0])
    ref = np.array([0.42, 0.18, 0.05, -0.02, 0.3, -0.2])
    kw = {"feedforward": True, "observer_time": (0.0, 0.0), "rotor_observer_time": (0.0, 0.0),
          "horizon": 0.0}
    with_ff = CascadeRobustController(reaction_feedforward=True, **kw).gains_vector()
    plain = CascadeRobustController(reaction_feedforward=False, **kw).gains_vector()
    dt, diag = 1e-3, np.empty(4)
    first = np.zeros(R.STATE_SLOTS)
    R.cascade_robust_law(0.0, x, ref, with_ff, p, first, dt, diag)  # omega* along ref
    cstate = first.copy()
    cstate[R.WRM_PREV] -= 0.004  # omega_dot* = 4 and -3 rad/s^2 over the period
    cstate[R.WRT_PREV] += 0.003
    dom_m, dom_t = 4.0, -3.0
    diag_ff, diag_plain = np.empty(4), np.empty(4)
    R.cascade_robust_law(dt, x, ref, with_ff, p, cstate.copy(), dt, diag_ff)
    torques = cstate.copy()
    torques[R.D_PSI] = p[P.k_gt] * dom_t
    torques[R.D_PHI] = p[P.k_gm] * np.cos(x[0]) * dom_m
    R.cascade_robust_law(dt, x, ref, plain, p, torques, dt, diag_plain)
    assert abs(torques[R.D_PSI]) > 1e-5 and abs(torques[R.D_PHI]) > 1e-5
    np.testing.assert_allclose(diag_ff[:2], diag_plain[:2], rtol=1e-9)


def test_observer_low_pass_converges_geometrically_with_its_time_constant() -> None:
    # the torque observers: d_hat <- d_hat + a (d_raw - d_hat), a = dt / (T + dt): from 0 under a
    # constant raw sample, d_hat_n = raw (1 - (T / (T + dt))^n), clamped to the limit;
    # T = 0 switches the observer off
    tc, dt, raw = 0.25, 1e-3, 0.3
    cstate = np.zeros(R.STATE_SLOTS)
    for n in range(1, 501):
        R._lowpass(cstate, R.D_PSI, raw, tc, 1.0, dt)
        if n in (1, 100, 500):
            assert cstate[R.D_PSI] == pytest.approx(raw * (1.0 - (tc / (tc + dt)) ** n),
                                                    rel=1e-12)
    R._lowpass(cstate, R.D_PHI, 5.0, 0.0, 1.0, dt)
    assert cstate[R.D_PHI] == 0.0
    for _ in range(5000):
        R._lowpass(cstate, R.DE_M, 5.0, tc, 1.0, dt)
    assert cstate[R.DE_M] == 1.0  # the clamp


def test_first_order_observer_lags_a_ramp_by_its_time_constant() -> None:
    # d_k = d_{k-1} + a (rho k dt - d_{k-1}), a = dt / (T + dt): in steady state the
    # estimate runs rho (1 - a) dt / a = rho T behind the ramp (closed form); this lag is
    # what observer_ramp removes
    tc, dt, rho = 0.5, 1e-3, 0.02
    cstate = np.zeros(R.STATE_SLOTS)
    for k in range(1, 20001):
        R._lowpass(cstate, R.D_PHI, rho * k * dt, tc, 1.0, dt)
    assert rho * 20000 * dt - cstate[R.D_PHI] == pytest.approx(rho * tc, rel=1e-6)


def test_ramp_observer_follows_a_ramp_without_lag_and_estimates_its_rate() -> None:
    # the alpha-beta tracker d_pred = d + dt r, e = raw - d_pred, d = d_pred + 2 w dt e,
    # r += w^2 dt e (w = 1 / T): a ramp rho t is a fixed point with e = 0 (d on the ramp,
    # r = rho)
    tc, dt, rho, offset = 0.5, 1e-3, 0.02, 0.01
    cstate = np.zeros(R.STATE_SLOTS)
    for k in range(1, 20001):
        R._track_ramp(cstate, R.D_PHI, R.TORQUE_RATE + 1, offset + rho * k * dt, tc, 1.0, dt)
    assert cstate[R.D_PHI] == pytest.approx(offset + rho * 20000 * dt, abs=1e-12)
    assert cstate[R.TORQUE_RATE + 1] == pytest.approx(rho, rel=1e-9)
    # a constant is followed too (r -> 0), T = 0 switches it off, and both clamp
    cstate = np.zeros(R.STATE_SLOTS)
    for _ in range(20000):
        R._track_ramp(cstate, R.D_PSI, R.TORQUE_RATE, 0.3, tc, 1.0, dt)
    assert cstate[R.D_PSI] == pytest.approx(0.3, abs=1e-12)
    assert abs(cstate[R.TORQUE_RATE]) < 1e-12
    R._track_ramp(cstate, R.D_PHI, R.TORQUE_RATE + 1, 5.0, 0.0, 1.0, dt)
    assert cstate[R.D_PHI] == 0.0
    for _ in range(20000):
        R._track_ramp(cstate, R.D_PHI, R.TORQUE_RATE + 1, 5.0, tc, 1.0, dt)
    assert cstate[R.D_PHI] == 1.0 and cstate[R.TORQUE_RATE + 1] <= 1.0 / tc


def test_observer_ramp_selects_the_axis_and_is_off_by_default() -> None:
    design = CascadeRobustController(observer_ramp=(False, True), plan_latency=0.01)
    g = design.gains_vector()
    assert len(g) == R.GAINS_SIZE
    assert (g[R.RAMP_PSI], g[R.RAMP_PHI]) == (0.0, 1.0) and g[R.PLAN_LATENCY] == 0.01
    assert CascadeRobustController().observer_ramp == (False, False)
    # the yaw observer tracks the ramp, the pitch one keeps its first-order lag
    cstate = np.zeros(R.STATE_SLOTS)
    for k in range(1, 20001):
        R._torque_observer(cstate, 0, 0.02 * k * 1e-3, g, 1.0, 1e-3)
        R._torque_observer(cstate, 1, 0.02 * k * 1e-3, g, 1.0, 1e-3)
    assert 0.4 - cstate[R.D_PSI] == pytest.approx(0.02 * g[R.T_OBS_PSI], rel=1e-6)
    assert cstate[R.D_PHI] == pytest.approx(0.4, abs=1e-12)
    for bad in ((True,), (1, 0), "yes"):
        with pytest.raises(ValueError, match="observer_ramp"):
            CascadeRobustController(observer_ramp=bad)


def test_rig_config_is_the_robust_config_with_its_rig_settings() -> None:
    # configs/cascade-robust-rig.toml differs from configs/cascade-robust.toml only where
    # docs/choose-a-controller.md says a rig needs it
    def design(name):
        with (ROOT / "configs" / name).open("rb") as fh:
            section, moved = cascade_robust_stages.flatten(tomllib.load(fh)["controller"])
        assert moved == []
        return CONTROLLERS[section.pop("kind")](**section)

    rig, base = design("cascade-robust-rig.toml"), design("cascade-robust.toml")
    assert (rig.observer_ramp, rig.observer_time, rig.horizon) == ((False, True), (0.5, 0.5),
                                                                   0.0)
    from dataclasses import replace
    assert replace(base, observer_ramp=(False, True), observer_time=(0.5, 0.5),
                   horizon=0.0) == rig


def test_ramp_observer_step_is_the_continuous_second_order_response() -> None:
    # d_hat / d = (2 w s + w^2) / (s + w)^2, w = 1 / T: a unit step gives
    # 1 - exp(-w t) + w t exp(-w t) (partial fractions); the discrete tracker at dt = 1e-4
    # follows it to O(w dt)
    tc, dt = 0.5, 1e-4
    w = 1.0 / tc
    cstate = np.zeros(R.STATE_SLOTS)
    worst = 0.0
    for k in range(1, 30001):
        R._track_ramp(cstate, R.D_PHI, R.TORQUE_RATE + 1, 1.0, tc, 10.0, dt)
        t = k * dt
        worst = max(worst, abs(cstate[R.D_PHI] - (1.0 - np.exp(-w * t) + w * t * np.exp(-w * t))))
    assert worst < 5 * w * dt
