"""Identification (issue 12): lumps and their rule, experiments, recovery, bad data."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

import twinrotor as tr
from twinrotor.cli import main
from twinrotor.identify.experiments import EXPERIMENTS, write_experiment
from twinrotor.identify.lumps import LUMPS, apply_lumps, lumps_of
from twinrotor.output import write_result

#: the four open-loop experiments that determine every lump (the acceptance's setup)
FOUR = ("rotors", "pitch-swing", "pitch-thrust", "yaw")


def synthetic_rig(seed: int) -> tuple[tr.Parameters, dict[str, float]]:
    """The paper preset with every identifiable lump scaled by its own factor in [0.8, 1.2]."""
    rng = np.random.default_rng(seed)
    truth = {k: v * rng.uniform(0.8, 1.2) for k, v in lumps_of(tr.Parameters()).items()}
    return apply_lumps(tr.Parameters(), truth), truth


def record(name: str, rig: tr.Parameters, folder, seed: int = 1):
    """A rig's log of experiment ``name`` on plant ``rig``: folder/log/trajectory.csv."""
    exp = folder / name
    exp.mkdir(parents=True)
    write_experiment(name, exp)
    cfg = tr.load_config(exp / "run.toml")
    cfg = dataclasses.replace(cfg, params=rig, options=dataclasses.replace(cfg.options, seed=seed))
    log = exp / "log"
    log.mkdir()
    write_result(tr.simulate(cfg), log, formats=("csv",))
    return log / "trajectory.csv"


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


@pytest.mark.slow
def test_identified_set_reproduces_the_rig(recovered):
    _, result = recovered[0]
    got = lumps_of(result.params)
    for name in LUMPS:
        assert got[name] == pytest.approx(result.lumps[name], rel=1e-10)


@pytest.fixture(scope="module")
def rotor_log(tmp_path_factory):
    rig, _ = synthetic_rig(7)
    return record("rotors", rig, tmp_path_factory.mktemp("rotors"))


def _run(argv) -> int:
    return main([str(a) for a in argv])


def test_cli_identify_writes_the_report(tmp_path, rotor_log, capsys):
    out = tmp_path / "id"
    assert _run(["identify", "--data", rotor_log, "--out", out]) == 0
    for name in ("identified.toml", "summary.txt", "table.csv", "correlation.csv",
                 "quality.csv", "fit-1-rotors.png"):
        assert (out / name).is_file(), name
    text = (out / "summary.txt").read_text()
    assert "g_c" in text and "no pitch-swing" in text  # undetermined lumps are named
    cfg = tr.load_config(out / "identified.toml")
    assert cfg.params.k_um != tr.Parameters().k_um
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


def test_the_figures_leave_the_callers_matplotlib_backend_alone(tmp_path, rotor_log):
    """``IdentificationResult.plot`` in a notebook must not switch its inline backend."""
    import matplotlib
    from PIL import Image

    result = tr.identify([rotor_log])
    previous = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        written = result.plot(tmp_path, formats=("png",))
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use(previous)
    assert [p.name for p in written] == ["fit-1-rotors.png"]
    assert Image.open(written[0]).size == (6 * 2 * 110, round(5.5 * 110))  # 2 channels, dpi 110
