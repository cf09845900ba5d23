"""Identification: lumps and their rule, experiments, recovery, bad data, and the
verdicts: held-out scores, the data checks, the exit code of a poor fit."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import twinrotor as tr
from twinrotor.cli import main
from twinrotor.identify.experiments import EXPERIMENTS, write_experiment
from twinrotor.identify.lumps import LUMPS, apply_lumps, lumps_of
from twinrotor.output import write_result

ROOT = Path(__file__).resolve().parents[1]

#: the four open-loop experiments that determine every lump (the acceptance's setup)
FOUR = ("rotors", "pitch-swing", "pitch-thrust", "yaw")


def synthetic_rig(seed: int) -> tuple[tr.Parameters, dict[str, float]]:
    """The paper preset with every identifiable lump scaled by its own factor in [0.8, 1.2]."""
    rng = np.random.default_rng(seed)
    truth = {k: v * rng.uniform(0.8, 1.2) for k, v in lumps_of(tr.Parameters()).items()}
    return apply_lumps(tr.Parameters(), truth), truth


def record(name: str, rig: tr.Parameters, folder, seed: int = 1, *, program=None,
           drive=None, duration: float | None = None):
    """A rig's log of experiment ``name`` on plant ``rig``: folder/log/trajectory.csv.

    ``program``: a function of the program (a DataFrame t, u_m, u_t) giving the one played
    and logged; ``drive``: one giving the voltages that reach the motors while the log
    keeps the programmed ones (a drive the model does not have); ``duration``: a shorter
    log (s)."""
    exp = folder / name
    exp.mkdir(parents=True)
    write_experiment(name, exp)
    programmed = pd.read_csv(exp / "program.csv") if program or drive else None
    if program is not None:
        programmed = program(programmed)
        programmed.to_csv(exp / "program.csv", index=False)
    if drive is not None:
        drive(programmed.copy()).to_csv(exp / "program.csv", index=False)
    cfg = tr.load_config(exp / "run.toml")
    cfg = dataclasses.replace(cfg, params=rig, options=dataclasses.replace(cfg.options, seed=seed),
                              duration=cfg.duration if duration is None else duration)
    log = exp / "log"
    log.mkdir()
    write_result(tr.simulate(cfg), log, formats=("csv",))
    path = log / "trajectory.csv"
    if drive is not None:  # the log holds the programmed voltages (zero-order hold)
        frame = pd.read_csv(path)
        row = np.searchsorted(programmed["t"], frame["t"] + 1e-9, side="right") - 1
        for u in ("u_m", "u_t"):
            frame[u] = programmed[u].to_numpy()[row]
        frame.to_csv(path, index=False)
    return path


def test_lump_rule_gives_back_the_lumps_and_a_physical_set():
    base = tr.Parameters()
    _, truth = synthetic_rig(11)
    p = apply_lumps(base, truth)
    got = lumps_of(p)
    for name in LUMPS:
        assert got[name] == pytest.approx(truth[name], rel=1e-12)
    # rotor rule by hand: k_um = n_m I_m R_m / k_tm, the rest of the motor kept
    assert p.k_um == pytest.approx(truth["n_m"] * base.I_m * base.R_m / base.k_tm, rel=1e-14)
    assert (p.k_tm, p.R_m, p.I_m, p.l_m, p.m_ms) == (base.k_tm, base.R_m, base.I_m, base.l_m,
                                                     base.m_ms)
    # the gravity lump by hand from Eqs. 18-19, 23-24
    main_side, tail_side = p.m_m / 2 + p.m_mr + p.m_ms, p.m_t / 2 + p.m_tr + p.m_ts
    j1 = ((p.m_t / 3 + p.m_tr + p.m_ts) * p.l_t**2 + (p.m_m / 3 + p.m_mr + p.m_ms) * p.l_m**2
          + p.m_ts * p.r_ts**2 + 0.5 * p.m_ms * p.r_ms**2)
    j2 = p.m_b * p.l_b**2 / 3 + p.m_cb * p.l_cb**2
    assert p.g * (main_side * p.l_m - tail_side * p.l_t) / (j1 + j2) == pytest.approx(
        truth["g_c"], rel=1e-12)
    assert apply_lumps(base, {}).to_vector() == pytest.approx(base.to_vector(), rel=1e-13)


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_experiment_programs_stay_within_limits_and_off_the_stops(tmp_path, name):
    files = write_experiment(name, tmp_path)
    cfg = tr.load_config(tmp_path / "run.toml")
    if EXPERIMENTS[name].program is not None:
        program = pd.read_csv(tmp_path / "program.csv")
        assert np.abs(program[["u_m", "u_t"]].to_numpy()).max() <= 2.5
    else:  # closed loop (coupled): no program, the controller's own voltages
        assert [f.name for f in files] == ["run.toml"] and cfg.controller.name == "pid"
    assert cfg.options.record == "measured" and cfg.options.lock == EXPERIMENTS[name].lock
    assert cfg.options.resolution_psi == pytest.approx(2 * math.pi / 4096)
    r = tr.simulate(dataclasses.replace(cfg, options=dataclasses.replace(cfg.options,
                                                                         record="true")))
    p = cfg.params
    assert max(np.abs(r["u_m"]).max(), np.abs(r["u_t"]).max()) <= p.u_max
    margin = 0.02
    assert p.psi_min + margin < r["psi"].min() and r["psi"].max() < p.psi_max - margin
    assert p.phi_min + margin < r["phi"].min() and r["phi"].max() < p.phi_max - margin


@pytest.fixture(scope="module")
def recovered(tmp_path_factory):
    """Three synthetic rigs, each identified from its four experiments."""
    out = []
    for seed in (101, 102, 103):
        folder = tmp_path_factory.mktemp(f"rig{seed}")
        rig, truth = synthetic_rig(seed)
        logs = [record(name, rig, folder, seed) for name in FOUR]
        out.append((truth, tr.identify(logs)))
    return out


@pytest.mark.slow
def test_recovery_of_every_lump_within_3_percent_rotors_within_1(recovered):
    for truth, result in recovered:
        for name, lump in LUMPS.items():
            tol = 0.01 if lump.experiment == "rotors" else 0.03
            assert result.lumps[name] == pytest.approx(truth[name], rel=tol), name
        assert result.table.loc["n_m", "status"] == "fitted"


def _closed_loop(plant: tr.Parameters, tmp_path) -> tr.Result:
    """The coupled experiment (the PID on a multisine, both axes free) on ``plant``."""
    tmp_path.mkdir()
    write_experiment("coupled", tmp_path)
    cfg = tr.load_config(tmp_path / "run.toml")
    return tr.simulate(dataclasses.replace(cfg, params=plant, options=dataclasses.replace(
        cfg.options, record="true")))


@pytest.mark.slow
def test_identified_set_reproduces_the_rig(recovered, tmp_path):
    """The identified Table 1-5 set has the rig's lumps, and moves like the rig: under
    the PID on the coupled experiment's set point (a run no fit saw) its angles stay
    within 0.01 rad of the rig's, where the paper preset's leave by more."""
    truth, result = recovered[0]
    got = lumps_of(result.params)
    for name, lump in LUMPS.items():
        assert got[name] == pytest.approx(truth[name], rel=0.01 if lump.experiment == "rotors"
                                          else 0.03), name
    rig = apply_lumps(tr.Parameters(), truth)
    runs = {name: _closed_loop(p, tmp_path / name) for name, p in
            (("rig", rig), ("identified", result.params), ("paper", tr.Parameters()))}
    def gap(name):
        return max(np.abs(runs[name][c] - runs["rig"][c]).max() for c in ("psi", "phi"))
    assert gap("identified") < 0.01 < gap("paper")


@pytest.fixture(scope="module")
def rotor_log(tmp_path_factory):
    rig, _ = synthetic_rig(7)
    return record("rotors", rig, tmp_path_factory.mktemp("rotors"))


@pytest.fixture(scope="module")
def rotor_result(rotor_log):
    return tr.identify([rotor_log])


def _run(argv) -> int:
    return main([str(a) for a in argv])


@pytest.mark.slow  # a whole identification through the CLI
def test_cli_identify_writes_the_report(tmp_path, rotor_log, capsys):
    out = tmp_path / "id"
    assert _run(["identify", "--data", rotor_log, "--out", out]) == 0
    for name in ("identified.toml", "summary.txt", "table.csv", "correlation.csv",
                 "quality.csv", "verdicts.csv", "fit-1-rotors.png"):
        assert (out / name).is_file(), name
    text = (out / "summary.txt").read_text()
    assert "g_c" in text and "no pitch-swing" in text  # undetermined lumps are named
    assert "rotors       good" in capsys.readouterr().out
    cfg = tr.load_config(out / "identified.toml")
    # the rig's k_um (n_m = k_tm k_um / (I_m R_m) scaled by its factor; k_tm, I_m, R_m kept)
    rig, truth = synthetic_rig(7)
    assert rig.k_um == pytest.approx(truth["n_m"] * rig.I_m * rig.R_m / rig.k_tm, rel=1e-12)
    assert cfg.params.k_um == pytest.approx(rig.k_um, rel=0.01)
    assert abs(rig.k_um / tr.Parameters().k_um - 1) > 0.02  # the rig differs from the base
    assert cfg.controller.params == cfg.params


def _bad(tmp_path, rotor_log, edit):
    frame = pd.read_csv(rotor_log)
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "config.toml").write_text((rotor_log.parent / "config.toml").read_text())
    edit(frame).to_csv(folder / "trajectory.csv", index=False)
    return folder / "trajectory.csv"


def _nan_row(f):
    f.loc[100, "psi"] = np.nan
    return f


def _reverse(f):
    f.loc[50, "t"] = f.loc[48, "t"]
    return f


def _irregular(f):
    f.loc[50, "t"] += 3e-4
    return f


def _constant(f):
    f["u_m"] = 1.0
    f["u_t"] = 0.5
    return f


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda f: f.drop(columns=["omega_t"]), "no column 'omega_t'"),
        (_nan_row, "NaN"),
        (_reverse, "time does not increase"),
        (_irregular, "irregular time grid"),
        (_constant, "no excitation"),
    ],
)
def test_bad_logs_are_one_line_errors_with_no_folder(tmp_path, rotor_log, capsys, edit, message):
    log = _bad(tmp_path, rotor_log, edit)
    out = tmp_path / "id"
    assert _run(["identify", "--data", log, "--out", out]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


@pytest.mark.parametrize(("free", "message"), [("n_m,bogus", "unknown coefficient 'bogus'"),
                                               ("g_c", "no given log determines it"),
                                               ("q_m_neg", "do not excite it")])
def test_bad_free_names_are_errors(tmp_path, rotor_log, capsys, free, message):
    log = rotor_log
    if free == "q_m_neg":  # a rotor log that never turns backwards
        log = _bad(tmp_path, rotor_log, lambda f: f.assign(u_m=f["u_m"].abs()))
    out = tmp_path / "id"
    assert _run(["identify", "--data", log, "--out", out, "--free", free]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_experiment_cli_lists_and_writes(tmp_path, capsys):
    assert _run(["experiment", "--list"]) == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in EXPERIMENTS)
    for name, exp in EXPERIMENTS.items():  # a rotor the program never drives determines
        if exp.program is None:            # none of that rotor's lumps
            continue
        program = exp.program()
        for column, lumps in ((1, ("r_m_pos", "r_m_neg", "k_m")), (2, ("r_t", "k_t"))):
            if not program[:, column].any():
                assert not set(lumps) & set(exp.lumps), (name, lumps)
    assert _run(["experiment", "yaw", "--out", tmp_path / "yaw"]) == 0
    assert (tmp_path / "yaw" / "program.csv").is_file()
    assert _run(["experiment", "nope", "--out", tmp_path / "x"]) == 2
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("hang", [-0.55, -0.72])
def test_experiments_written_for_another_hanging_angle_stay_inside_the_soft_limit(
        tmp_path, capsys, hang):
    """``experiment --hang``: the hanging experiments start at the given angle, and the
    pitch-swing released from where it says swings, on a rig that is not this model (the
    Feedback-form plant of foreign_rigs, its beam hanging at ``hang``), no lower than
    0.05 rad inside the default soft limit and by at least 0.1 rad."""
    from dataclasses import replace

    from foreign_rigs import VARIANTS, ForeignPlant
    from twinrotor.config import load_config

    for name in ("pitch-thrust", "yaw-free", "coupled"):
        assert _run(["experiment", name, "--hang", hang, "--out", tmp_path / name]) == 0
        assert load_config(tmp_path / name / "run.toml").initial_state[0] == hang
    assert _run(["experiment", "pitch-swing", "--hang", hang, "--out", tmp_path / "s"]) == 0
    assert "starting at psi" in capsys.readouterr().out
    release = load_config(tmp_path / "s" / "run.toml").initial_state[0]
    plant = ForeignPlant(replace(VARIANTS["heavy-slow"], psi_h=hang), psi0=release,
                         lock="phi", dt=0.005)
    low = release
    for _ in range(2000):  # 10 s, rotors off
        plant.step(0.0, 0.0)
        low = min(low, plant.x[0])
    soft = tr.Parameters().psi_min + 0.05
    assert release - hang >= 0.1 and low > soft + 0.05, (release, low)
    assert _run(["experiment", "pitch-swing", "--hang", -0.98, "--out", tmp_path / "x"]) == 2
    assert "no room for pitch-swing" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_hac_meat_is_the_bartlett_weighted_double_sum():
    """hac_meat (FFT) against the double sum sum_t sum_s w(|t - s|) g_t g_s^T by hand."""
    from twinrotor.identify import fit

    rng = np.random.default_rng(5)
    lengths = [120, 80]
    jac = rng.normal(size=(sum(lengths), 3))
    e = rng.normal(size=sum(lengths))
    resid = np.convolve(e, np.ones(6) / 6, mode="same")  # correlated residuals
    expected = np.zeros((3, 3))
    at = 0
    for n in lengths:
        g = jac[at:at + n] * resid[at:at + n, None]
        lag = fit.bandwidth(resid[at:at + n] - resid[at:at + n].mean())
        assert 1 <= lag < n
        at += n
        for t in range(n):
            for s in range(n):
                if abs(t - s) <= lag:
                    expected += (1 - abs(t - s) / (lag + 1)) * np.outer(g[t], g[s])
    assert fit.hac_meat(jac, resid, lengths) == pytest.approx(expected, rel=1e-10, abs=1e-10)


def _true_lumps_but(truth: dict[str, float], experiment: str) -> tr.Parameters:
    return apply_lumps(tr.Parameters(), {n: v for n, v in truth.items()
                                         if LUMPS[n].experiment != experiment})


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "name"), [(1004, "pitch-swing"), (1029, "pitch-thrust"),
                                            (1024, "yaw")])
def test_stages_that_once_ended_in_a_far_minimum_recover(tmp_path, seed, name):
    """Seed 1004's swing (v_psi was -79 %) from the base values, before the
    equation-error start; seed 1029's pitch thrust (r_t was -82 %) and seed 1024's yaw
    (c_phi -68 %) from the equation-error start, before the multiple-shooting pass: now
    within 3 %. The other lumps are the rig's, so that the stage is tested alone."""
    rig, truth = synthetic_rig(seed)
    log = record(name, rig, tmp_path, seed)
    result = tr.identify([log], base=_true_lumps_but(truth, name))
    for lump in EXPERIMENTS[name].lumps:
        assert result.lumps[lump] == pytest.approx(truth[lump], rel=0.03), lump


@pytest.mark.slow
@pytest.mark.parametrize("name", ["yaw-free", "coupled"])
def test_unlocked_experiments_recover_their_lumps(tmp_path, name):
    """Both axes free: the yaw lumps from tail-rotor steps with the pitch hanging (the
    main rotor is off, so r_m+- and k_m are named as undetermined), and k_t, k_m from
    the closed loop under the PID; every other lump at the rig's, within 3 %."""
    seed = 1003
    rig, truth = synthetic_rig(seed)
    log = record(name, rig, tmp_path, seed)
    lumps = EXPERIMENTS[name].lumps
    base = apply_lumps(tr.Parameters(), {n: v for n, v in truth.items() if n not in lumps})
    result = tr.identify([log], base=base)
    assert result.logs[0].experiment.name == name  # told from config.toml's lock, controller
    fitted = [s for stage in result.stages for s in stage.names]
    for lump in fitted:
        assert result.lumps[lump] == pytest.approx(truth[lump], rel=0.03), lump
    if name == "yaw-free":
        assert sorted(fitted) == ["c_phi", "k_c", "t_t_neg", "t_t_pos", "v_phi"]
        assert any("do not determine r_m_pos, r_m_neg, k_m" in w for w in result.warnings)
    else:
        assert fitted == ["k_t", "k_m"]


def test_equation_error_start_is_near_the_truth(tmp_path):
    """The linear pre-fit of the pitch-thrust lumps (Eq. 45, first row) from one log with
    quantized encoders lands within 10 % of the rig's lumps (the base values are up to
    20 % off)."""
    from twinrotor.identify import fit
    from twinrotor.identify.data import read_log
    from twinrotor.identify.prefit import equation_error

    rig, truth = synthetic_rig(1004)
    log = read_log(record("pitch-thrust", rig, tmp_path, 1004))
    base = _true_lumps_but(truth, "pitch-thrust")
    record_ = fit.simulate_log(log, base.to_vector()[None, :],
                               fit._initial_state(log, {})[None, :])[0]
    speeds = record_[:, [fit.CHANNEL_COLUMN["omega_m"], fit.CHANNEL_COLUMN["omega_t"]]]
    names = list(EXPERIMENTS["pitch-thrust"].lumps)
    got = equation_error([log], base, lumps_of(base), names, [speeds])
    for n in names:
        assert got[n] == pytest.approx(truth[n], rel=0.10), n


def test_the_figures_leave_the_callers_matplotlib_backend_alone(tmp_path, rotor_result):
    """``IdentificationResult.plot`` in a notebook must not switch its inline backend."""
    import matplotlib
    from PIL import Image

    result = rotor_result
    previous = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        written = result.plot(tmp_path, formats=("png",))
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use(previous)
    assert [p.name for p in written] == ["fit-1-rotors.png"]
    assert Image.open(written[0]).size == (6 * 2 * 110, round(5.5 * 110))  # 2 channels, dpi 110


# -- honest identification: held-out scores, data checks, verdicts, the exit code -------


def test_the_95_percent_interval_is_the_normal_quantile_times_the_std(rotor_result):
    """Half width of every fitted lump's interval / its std = the 97.5 % point of the
    standard normal (scipy.stats, not the module's constant); with some 10^4 residuals
    Student's t gives the same to 3 decimals (the 90 % point is 1.645)."""
    from scipy import stats

    table = rotor_result.table
    (stage,) = rotor_result.stages
    z = stats.norm.ppf(0.975)
    assert stats.t.ppf(0.975, stage.n_residuals - len(stage.names)) == pytest.approx(z, rel=5e-4)
    for i, name in enumerate(stage.names):
        half = (table.loc[name, "ci_high"] - table.loc[name, "ci_low"]) / 2
        assert half / stage.std[i] == pytest.approx(z, rel=1e-9), name


def _row(vaf: float, nrmse: float) -> dict:
    return {"stage": "yaw", "role": "held-out", "phi_vaf": vaf, "phi_nrmse": nrmse}


@pytest.mark.parametrize(("vaf", "nrmse", "verdict"), [
    (99.9, 0.03, "good"), (95.5, 0.2, "good"), (94.5, 0.2, "poor"), (99.0, 0.3, "poor"),
    (50.5, 0.7, "poor"), (49.5, 0.7, "failed"), (float("nan"), float("nan"), "failed")])
def test_verdict_thresholds_are_the_documented_ones(vaf, nrmse, verdict):
    """docs/identification.md: good needs held-out VAF >= 95 % and NRMSE <= 0.25 on every
    channel; below 50 % (or a diverged simulation) the stage failed; else poor. A poor
    channel is named, with what the stage's model most likely lacks."""
    from twinrotor.identify.validation import judge

    v = judge("yaw", [_row(99.9, 0.01), _row(vaf, nrmse)], [], {}, {}, 10.0)
    assert v.verdict == verdict
    assert v.scores["phi"][0] == pytest.approx(min(vaf, 99.9), nan_ok=True)
    if verdict != "good":
        assert v.reasons[0].startswith("phi: ") and "cable" in v.missing[0]
    else:
        assert not v.reasons and not v.missing


def test_a_lump_on_its_bound_or_not_excited_makes_a_stage_poor():
    from twinrotor.identify.validation import judge

    ok = [_row(99.9, 0.01)]
    assert judge("yaw", ok, [], {}, {}, 10.0).verdict == "good"
    v = judge("yaw", ok, [], {"k_c": "upper"}, {"c_phi": 0.4}, 10.0)
    assert v.verdict == "poor"
    assert "k_c is on the upper bound" in v.reasons[0] and "no interval" in v.reasons[0]
    assert "c_phi is not excited" in v.reasons[1] and "40%" in v.reasons[1]
    assert judge("yaw", ok, ["the yaw moved"], {}, {}, 10.0).verdict == "failed"


def test_a_lump_on_its_bound_names_what_it_scales_and_the_likely_form():
    # a rotor drag lump on its lower bound points at the rotor's form (a first-order lag of
    # a static voltage curve has no quadratic drag); any other lump at its formula and base
    from twinrotor.identify.validation import judge

    v = judge("rotors", [_row(99.9, 0.01)], [], {"q_m_pos": "lower"}, {}, 10.0)
    assert v.verdict == "poor"
    assert "C_Qm_pos / I_m" in v.missing[0] and "static curve" in v.missing[0]
    v = judge("yaw", [_row(99.9, 0.01)], [], {"k_c": "upper"}, {}, 10.0)
    assert "C_c / M22" in v.missing[0] and "closer --base" in v.missing[0]
    assert "static curve" not in v.missing[0]
    v = judge("pitch-swing", [_row(99.9, 0.01)], [], {"s_psi": "upper"}, {}, 10.0)
    assert "s_psi = f_spsi / M11" in v.missing[0]  # a structural term's lump too


@pytest.mark.parametrize(("moved", "verdict"), [(0.001, "good"), (0.019, "good"),
                                               (0.021, "poor"), (0.5, "poor")])
def test_a_free_axis_that_stood_still_is_judged_by_how_far_the_model_moves_it(moved, verdict):
    """A still channel has no variance for a VAF (60 000 equal readings gave 'VAF -4.8e28 %'
    from a spread of rounding error): it is scored by the model's excursion instead."""
    from twinrotor.identify.validation import LOCK_TOLERANCE, judge

    rows = [_row(99.9, 0.01) | {"psi_still": 0.0005}, _row(99.9, 0.01) | {"psi_still": moved}]
    v = judge("yaw", rows, [], {}, {}, 10.0)
    assert v.verdict == verdict and (moved > LOCK_TOLERANCE) == (verdict == "poor")
    assert "psi" not in v.scores
    if verdict == "poor":
        assert v.reasons[0].startswith("psi: the rig's psi stood still") and f"{moved:.3g}" \
            in v.reasons[0]


def test_fit_quality_scores_a_still_axis_by_the_models_excursion(tmp_path):
    from twinrotor.identify import core
    from twinrotor.identify.data import read_log

    log = read_log(record("yaw-free", tr.Parameters(), tmp_path, 1, duration=10.0))
    log.data["psi"] = log.data["psi"][0] + 1e-15 * (np.arange(log.n_steps + 1) % 3)
    row, rec = core.fit_quality(tr.Parameters(), log, "fit")
    assert "psi_vaf" not in row and "phi_vaf" in row
    assert row["psi_still"] == pytest.approx(np.max(np.abs(rec[:, core.CHANNEL_COLUMN["psi"]]
                                                           - log.data["psi"])))


def test_holdout_windows_are_one_in_five_and_the_fit_never_sees_them():
    """20 % of a log held out, in 3 s windows from t = 6 s; the fit's residuals there are
    zero (the held-out samples do not enter the cost)."""
    from twinrotor.identify.validation import holdout_mask

    dt = 1e-3
    mask = holdout_mask(60001, dt)
    t = dt * np.arange(mask.size)
    assert mask.mean() == pytest.approx(0.2, abs=1e-3)
    assert mask[(t >= 6.0) & (t < 9.0 - dt / 2)].all() and not mask[t < 6.0 - dt / 2].any()
    assert mask[(t >= 21.0) & (t < 24.0 - dt / 2)].all() and not mask[(t > 9.0) & (t < 21)].any()
    short = holdout_mask(501, 0.01)  # a 5 s log: its last fifth
    assert short[-100:].all() and not short[:-101].any()


def test_held_out_samples_do_not_enter_the_fit(tmp_path):
    """Garbage in every column of the held-out samples of a 20 s pitch-swing log leaves
    the fit's residuals, free run and multiple shooting (whose start states are filtered
    from the angles), exactly as they were; and it does move them when the samples are
    not held out."""
    from twinrotor.identify import fit
    from twinrotor.identify.data import read_log
    from twinrotor.identify.validation import holdout_mask

    log = read_log(record("pitch-swing", synthetic_rig(7)[0], tmp_path, duration=20.0))
    held = holdout_mask(log.n_steps + 1, log.dt)
    garbage = dataclasses.replace(log, data={k: np.where(held, v + 10.0, v) if k in (
        "psi", "phi", "omega_m", "omega_t") else v for k, v in log.data.items()})
    names = list(EXPERIMENTS["pitch-swing"].lumps)
    theta = np.full(len(names), 1.05)

    def residuals(log, shoot, holdout=True):
        problem = fit._Problem([log], tr.Parameters(), lumps_of(tr.Parameters()), names, [],
                               holdout)
        problem.shoot = shoot
        return problem.fun(theta), problem
    for shoot in (False, True):
        clean, problem = residuals(log, shoot)
        assert np.array_equal(residuals(garbage, shoot)[0], clean), shoot
        assert not np.array_equal(residuals(garbage, shoot, False)[0],
                                  residuals(log, shoot, False)[0])
    q = round(problem.logs[0].dt / log.dt)
    assert problem.used() == int((~held[::q]).sum())  # one channel, psi


def test_nominal_rig_stages_are_good_on_held_out_data(rotor_result):
    (v,) = rotor_result.verdicts
    assert (v.stage, v.verdict) == ("rotors", "good")
    held = [q for q in rotor_result.quality if q["role"] == "held-out"]
    assert len(held) == 1 and held[0]["samples"] == pytest.approx(0.2 * 60001, abs=2)
    assert min(held[0]["omega_m_vaf"], held[0]["omega_t_vaf"]) >= 95.0
    assert rotor_result.good and "# POOR FIT" not in rotor_result.to_toml()


@pytest.mark.slow
def test_every_stage_of_the_synthetic_rigs_is_good(recovered):
    for _, result in recovered:
        assert [(v.stage, v.verdict) for v in result.verdicts] == [(n, "good") for n in FOUR]


def _unlocked_pitch_thrust(tmp_path) -> Path:
    """A pitch-thrust log recorded with the yaw free, labelled lock = "phi" (a rig whose
    yaw was not pinned): the yaw swings under the tail rotor."""
    rig, _ = synthetic_rig(7)
    exp = tmp_path / "pitch-thrust"
    exp.mkdir()
    write_experiment("pitch-thrust", exp)
    cfg = tr.load_config(exp / "run.toml")
    cfg = dataclasses.replace(cfg, params=rig, duration=20.0,
                              options=dataclasses.replace(cfg.options, lock="none"))
    (exp / "log").mkdir()
    write_result(tr.simulate(cfg), exp / "log", formats=("csv",))
    toml = exp / "log" / "config.toml"
    toml.write_text(toml.read_text().replace('lock = "none"', 'lock = "phi"'))
    return exp / "log" / "trajectory.csv"


def test_a_locked_axis_that_moved_fails_its_stage_with_exit_3(tmp_path, capsys):
    log = _unlocked_pitch_thrust(tmp_path)
    phi = pd.read_csv(log)["phi"]
    assert phi.max() - phi.min() > 0.1  # the "locked" yaw swung
    out = tmp_path / "id"
    assert _run(["identify", "--data", log, "--out", out, "--no-plots"]) == 3
    err = capsys.readouterr().err
    assert "stage 'pitch-thrust' failed: the yaw (phi) is locked in this experiment but " \
           "moved by" in err
    assert "identified.toml not written" in err
    assert not (out / "identified.toml").exists()
    assert "FAILED" in (out / "summary.txt").read_text()
    assert pd.read_csv(out / "verdicts.csv")["verdict"].tolist() == ["failed"]


def _dead_zone(width: float):
    def drive(program: pd.DataFrame) -> pd.DataFrame:
        for u in ("u_m", "u_t"):
            program[u] = np.sign(program[u]) * np.maximum(np.abs(program[u]) - width, 0.0)
        return program
    return drive


@pytest.fixture(scope="module")
def dead_zone_result(tmp_path_factory):
    """A rig whose drives have a +-1.2 V dead zone (the model has none): its rotors log
    (the staircases, 25.5 s)."""
    rig, _ = synthetic_rig(7)
    log = record("rotors", rig, tmp_path_factory.mktemp("dead"), drive=_dead_zone(1.2),
                 duration=25.5)
    return tr.identify([log])


def test_a_rig_outside_the_model_is_a_poor_rotor_stage(dead_zone_result):
    (v,) = dead_zone_result.verdicts
    assert v.stage == "rotors" and v.verdict in ("poor", "failed")
    assert [r.split(":")[0] for r in v.reasons[:2]] == ["omega_m", "omega_t"]
    assert "held-out VAF" in v.reasons[0] and "dead zone" in v.missing[0]
    assert "# POOR FIT: stage 'rotors'" in dead_zone_result.to_toml()


def test_cli_exit_code_and_accept_poor_fit(tmp_path, dead_zone_result, monkeypatch, capsys):
    """Exit 3 with no identified.toml; with --accept-poor-fit exit 0 and a marked file
    whose loading warns."""
    import importlib

    from twinrotor.config import PoorFitWarning

    core = importlib.import_module("twinrotor.identify.core")  # tr.identify is the function
    monkeypatch.setattr(core, "identify", lambda *a, **k: dead_zone_result)
    log = dead_zone_result.logs[0].path
    assert _run(["identify", "--data", log, "--out", tmp_path / "a", "--no-plots"]) == 3
    out, err = capsys.readouterr()
    assert "stage 'rotors' " in err and "likely missing: the rotor model" in err
    assert not (tmp_path / "a" / "identified.toml").exists()
    assert "next, the law on the rig" not in out  # no model written, no next step
    assert (tmp_path / "a" / "summary.txt").is_file()
    assert _run(["identify", "--data", log, "--out", tmp_path / "b", "--no-plots",
                 "--accept-poor-fit"]) == 0
    out = capsys.readouterr().out
    assert f"--config {tmp_path / 'b'}/identified.toml" in out
    assert "configs/cascade-robust-rig.toml" in out and (ROOT / "configs" /
                                                         "cascade-robust-rig.toml").is_file()
    with pytest.warns(PoorFitWarning, match="identified with a poor fit .*stage 'rotors'"):
        tr.load_config(tmp_path / "b" / "identified.toml")
    # on the command line: one line, as an error is, not the source line that warned
    capsys.readouterr()
    assert _run(["simulate", "--config", tmp_path / "b" / "identified.toml", "--duration",
                 "0.05", "--no-plots", "--out", tmp_path / "c"]) == 0
    err = capsys.readouterr().err
    assert "twinrotor: warning: " in err and "identified with a poor fit" in err
    assert "PoorFitWarning" not in err and "load_config" not in err


def test_an_unexcited_lump_is_named(tmp_path):
    """A rotors log whose main rotor turns backwards only at a crawl (its negative levels
    scaled by 0.01): the backward drag q_m_neg is not excited, and the stage says so."""
    def crawl_backwards(program):
        program["u_m"] = np.where(program["u_m"] < 0, 0.01 * program["u_m"], program["u_m"])
        return program
    rig, _ = synthetic_rig(7)
    log = record("rotors", rig, tmp_path, program=crawl_backwards, duration=25.5)
    result = tr.identify([log])
    (v,) = result.verdicts
    assert v.verdict == "poor"
    assert [r.split(" ")[0] for r in v.reasons if "not excited" in r] == ["q_m_neg"]


def test_a_run_stopped_early_fails_its_stage_with_exit_3(tmp_path, capsys):
    """A pitch-swing played with a soft limit inside the swing stops at the limit: its log
    is the first second of a 60 s experiment, and identify names it instead of fitting it."""
    exp, log = tmp_path / "exp", tmp_path / "log"
    assert _run(["experiment", "pitch-swing", "--out", exp]) == 0
    rig = tmp_path / "rig.toml"
    rig.write_text("[rig]\npsi_min = -0.5\n")
    assert _run(["run", "--experiment", exp, "--config", rig, "--rig", "sim", "--out",
                 log]) != 0
    assert "soft limit" in json.loads((log / "timing.json").read_text())["reason"]
    capsys.readouterr()
    out = tmp_path / "id"
    assert _run(["identify", "--data", log / "trajectory.csv", "--out", out,
                 "--no-plots"]) == 3
    err = capsys.readouterr().err
    assert "stage 'pitch-swing' failed: the run of" in err and "stopped after" in err
    assert "soft limit" in err and not (out / "identified.toml").exists()
