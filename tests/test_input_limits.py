"""Hostile sizes and types: each ends in one line naming the value, before anything of
that size is allocated, and the API refuses what the config loader refuses, through the
same rules (``Parameters``' rules, the designs' own checks, ``_checks``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from twinrotor import limits
from twinrotor._checks import MAX_DELAY_STEPS, MAX_STEPS
from twinrotor.cli import main
from twinrotor.config import ConfigError, SimulationConfig, from_dict, load_config
from twinrotor.control.designs import CONTROLLERS
from twinrotor.gym.config import EnvConfig
from twinrotor.identify import identify
from twinrotor.parameters import ParameterError, Parameters
from twinrotor.simulation.batch import check_gain_rows, simulate_batch
from twinrotor.simulation.run import simulate

SHORT = SimulationConfig().replace(duration=0.01)


def _cli_error(argv, capsys) -> str:
    """The one error line ``twinrotor ARGV`` prints on stderr (its last, after any notice),
    having exited with code 2."""
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    errors = [line for line in err.splitlines() if not line.endswith("...")]
    assert len(errors) == 1 and errors[0].startswith("twinrotor: error: "), err
    return errors[0]


# -- durations: the most periods a run takes -----------------------------------------
def test_simulate_duration_beyond_any_run_is_one_line(tmp_path, capsys):
    err = _cli_error(["simulate", "--duration", "1e306", "--no-plots", "--out",
                      str(tmp_path / "out")], capsys)
    assert "duration = 1e+306 s" in err and "periods" in err
    assert not (tmp_path / "out").exists()


def test_a_toml_duration_beyond_any_run_names_the_key(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text("[simulation]\nduration = 1e306\n")
    with pytest.raises(ConfigError, match=r"\[simulation\] duration = 1e\+306 s"):
        load_config(path)


@pytest.mark.parametrize(("tables", "key"), [
    ({"simulation": {"duration": 1.0, "dt": 5e-324}}, "[simulation] duration"),
    ({"simulation": {"duration": 1.0}, "actuators": {"delay": 1e306}}, "[actuators] delay"),
    ({"simulation": {"duration": 2e6}, "actuators": {"delay": 1e6}}, "[actuators] delay"),
    ({"simulation": {"duration": 1.0}, "controller": {"kind": "cascade-robust",
                                                       "model_step": 5e-324}}, "model_step"),
])
def test_period_counts_beyond_their_bound_are_config_errors(tables, key):
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        from_dict(tables)


def test_the_bounds_are_where_they_say():
    at = from_dict({"simulation": {"duration": MAX_STEPS * 1e-3}})  # exactly the most
    assert at.n_steps == MAX_STEPS
    with pytest.raises(ConfigError, match="more than the 1e\\+12"):
        from_dict({"simulation": {"duration": 1.001 * MAX_STEPS * 1e-3}})
    delay = MAX_DELAY_STEPS * 1e-3
    ok = from_dict({"simulation": {"duration": 2000.0}, "actuators": {"delay": delay}})
    assert ok.options.delay_steps == MAX_DELAY_STEPS
    with pytest.raises(ConfigError, match="an input delay may span"):
        from_dict({"simulation": {"duration": 2000.0}, "actuators": {"delay": delay + 1e-3}})


def test_montecarlo_duration_beyond_any_run_is_one_line(tmp_path, capsys):
    err = _cli_error(["montecarlo", "--runs", "2", "--duration", "1e306", "--no-plots",
                      "--no-progress", "--out", str(tmp_path / "mc")], capsys)
    assert "duration = 1e+306 s" in err


def test_simulate_record_every_beyond_any_run(capsys, tmp_path):
    err = _cli_error(["simulate", "--duration", "0.01", "--every", "99999999999999999999",
                      "--no-plots", "--out", str(tmp_path / "o")], capsys)
    assert "99999999999999999999" in err


# -- sizes: memory and disk estimated before anything is allocated ----------------------
def test_a_study_too_big_for_memory_is_refused_with_its_estimate(tmp_path, capsys):
    out = tmp_path / "mc"
    err = _cli_error(["montecarlo", "--runs", "100000000", "--no-plots", "--no-progress",
                      "--out", str(out)], capsys)
    assert "100000000 runs" in err and "of memory" in err and "runs fit" in err
    assert not out.exists()


@pytest.mark.parametrize("runs", [10**6, 10**8, 10**10])
def test_the_runs_a_refusal_says_fit_do_fit(runs):
    """The advice is a study that passes: that many runs, chunked in the same share, fit
    the same memory; 10 % more do not."""
    import re

    from twinrotor.montecarlo import engine

    memory, rows = 4 * 2**30, 601
    chunk = engine.default_chunk(runs, 2, local=True)
    with pytest.raises(ValueError, match="runs fit") as exc:
        limits.check_study(runs, rows, chunk, 400.0, None, memory=memory)
    fit = int(re.search(r"about (\d+) runs fit", str(exc.value)).group(1))
    assert fit >= 1000
    limits.check_study(fit, rows, engine.default_chunk(fit, 2, local=True), 400.0, None,
                       memory=memory)  # the advice keeps half of it free
    with pytest.raises(ValueError):
        more = 3 * fit
        limits.check_study(more, rows, engine.default_chunk(more, 2, local=True), 400.0,
                           None, memory=memory)


def test_study_estimate_against_its_parts():
    # 1000 runs of 601 samples: the float32 errors alone are 1000 * 601 * 2 * 4 bytes
    needs = limits.study_needs(1000, 601, 100, plots=False)
    errors = 1000 * 601 * 2 * 4
    assert needs.memory > limits.BASE_MEMORY + errors and needs.disk > errors
    study = (1000, 601, 100, 400.0, Path("."))
    with pytest.raises(ValueError, match="of memory"):
        limits.check_study(*study, plots=False, memory=needs.memory - 1)
    with pytest.raises(ValueError, match="on disk"):
        limits.check_study(*study, plots=False, memory=needs.memory, disk=needs.disk - 1)
    assert limits.check_study(*study, plots=False, memory=needs.memory,
                              disk=needs.disk) == needs


def test_a_rig_run_whose_log_cannot_fit_is_refused_before_the_rig_opens(tmp_path, capsys):
    out = tmp_path / "run"
    err = _cli_error(["run", "--rig", "sim", "--duration", "1e8", "--out", str(out)], capsys)
    assert "1e+11 periods" in err.replace("100000000001 periods", "1e+11 periods")
    assert "trajectory.csv" in err and not out.exists()


def test_rig_log_estimate():
    need = limits.check_run(999, 1e-3, Path("."), disk=10**12)
    assert need == 1000 * limits.RUN_CSV_ROW_BYTES
    with pytest.raises(ValueError, match="shorten --duration"):
        limits.check_run(999, 1e-3, Path("."), disk=need - 1)


# -- files that are not a config --------------------------------------------------------
def test_simulate_config_dev_zero_is_one_line(tmp_path, capsys):
    err = _cli_error(["simulate", "--config", "/dev/zero", "--no-plots", "--out",
                      str(tmp_path / "o")], capsys)
    assert "/dev/zero" in err and "more than 16 MB" in err


def test_a_huge_config_file_is_refused_unread(tmp_path):
    path = tmp_path / "huge.toml"
    with path.open("wb") as fh:  # sparse: 20 MB that take no disk
        fh.truncate(20 * 2**20)
    with pytest.raises(ConfigError, match=r"huge\.toml.*more than 16 MB"):
        load_config(path)


def test_a_config_nested_too_deeply_is_one_line(tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ConfigError, match="nested too deeply"):
        load_config(path)


# -- wrong types at the public entries ------------------------------------------------------
@pytest.mark.parametrize("config", [123, 1.5, object()])
def test_simulate_of_a_wrong_type_names_it(config):
    with pytest.raises(ConfigError, match="config must be a SimulationConfig"):
        simulate(config)


def test_simulate_of_a_list_holding_no_path_names_the_item():
    with pytest.raises(ConfigError, match="named by a path, got 123"):
        simulate(["run.toml", 123])


def test_load_config_of_a_number():
    with pytest.raises(ConfigError, match="named by a path, got 7"):
        load_config(7)


def test_identify_of_one_path_says_to_pass_a_list():
    with pytest.raises(ValueError, match=r"data must be a list of logs.*pass \['x.parquet'\]"):
        identify("x.parquet")
    with pytest.raises(ValueError, match="validate must be a list"):
        identify(["x.parquet"], validate="y.parquet")
    with pytest.raises(ValueError, match="a log is a path or a Log object, got 3"):
        identify([3])


# -- the batch validates as the config loader does ----------------------------------------
def _loader_message(tables) -> str:
    with pytest.raises(ConfigError) as info:
        from_dict(tables)
    return str(info.value)


def test_all_zero_parameter_vectors_are_refused():
    zeros = np.zeros((2, Parameters().to_vector().size))
    with pytest.raises(ParameterError, match=r"params\[0\]: parameter 'k_vm' must be positive"):
        simulate_batch(SHORT, params=zeros)
    with pytest.raises(ParameterError, match=r"controller_params\[0\]"):
        simulate_batch(SHORT, controller_params=zeros)


def test_a_parameter_row_breaks_the_rule_a_config_breaks():
    rows = np.tile(Parameters().to_vector(), (3, 1))
    rows[1, list(Parameters().to_dict()).index("R_m")] = -1.0
    with pytest.raises(ParameterError) as info:
        simulate_batch(SHORT, params=rows)
    rule = "parameter 'R_m' must be positive, got -1.0 ohm"
    assert str(info.value) == f"params[1]: {rule}"
    assert rule in _loader_message({"model": {"parameters": {"R_m": -1.0}}})


def test_a_row_whose_derived_entries_disagree_is_refused():
    rows = np.tile(Parameters().to_vector(), (2, 1))
    rows[1, list(Parameters().to_dict()).index("l_t")] *= 2.0  # its J1, l_T1 not redone
    with pytest.raises(ParameterError, match=r"params\[1\]: derived entry m_T1|l_T1"):
        simulate_batch(SHORT, params=rows)
    again = np.array([Parameters(l_t=2 * 0.282).to_vector(), Parameters().to_vector()])
    assert simulate_batch(SHORT, params=again).n_runs == 2  # packed as it should be


def test_a_parameter_whose_derived_quantity_overflows():
    with pytest.raises(ParameterError, match="J1 is not finite: l_t = 1e\\+306 m"):
        Parameters(l_t=1e306)
    assert "R_m = 5e-324 ohm" in _loader_message({"model": {"parameters": {"R_m": 5e-324}}})


def test_negative_gains_are_refused_as_the_loader_refuses_them():
    design = SHORT.controller
    gains = np.tile(design.gains_vector(), (2, 1))
    gains[1, 0] = -1.0
    with pytest.raises(ValueError) as info:
        simulate_batch(SHORT, gains=gains)
    rule = "gain 'kp_e' must be positive and finite, got (-1.0, 6.2)"
    assert str(info.value) == f"gains[1] (cascade): {rule}"
    assert rule in _loader_message({"controller": {"kp_e": (-1.0, 6.2)}})


@pytest.mark.parametrize("name", [n for n in CONTROLLERS if n not in ("lqr", "program")])
def test_every_design_with_a_vector_of_its_keys_is_read_back(name):
    design = CONTROLLERS[name]()
    check_gain_rows(design, design.gains_vector()[None, :])
    bad = np.tile(design.gains_vector(), (2, 1))
    bad[1, :2] = np.nan if name == "pid" else -1.0  # first pair: a gain of every design
    with pytest.raises(ValueError, match=rf"gains\[1\] \({name}\)"):
        check_gain_rows(design, np.where(np.isnan(bad), -1.0, bad))


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"threads": 0}, "threads = 0"),
    ({"threads": math.inf}, "threads = inf"),
    ({"threads": 10**6}, "threads = 1000000"),
    ({"chunk_size": 0}, "chunk_size must be an integer >= 1, got 0"),
    ({"chunk_size": -3}, "chunk_size must be an integer >= 1, got -3"),
    ({"chunk_size": math.nan}, "chunk_size must be an integer >= 1, got nan"),
    ({"record_every": 10**30}, "record_every must be an integer from 0"),
    ({"progress": 5}, "progress must be a callable"),
    ({"references": "paper"}, "references must be one row"),
    ({"references": [1.0, 2.0]}, "references must be Reference objects"),
])
def test_batch_arguments_are_checked(kwargs, match):
    with pytest.raises(ValueError, match=match.replace("(", r"\(")):
        simulate_batch(SHORT, n_runs=2, **kwargs)


def test_batch_threads_and_chunks_are_checked_as_the_study_checks_them():
    from twinrotor.montecarlo import run_montecarlo

    for kwargs in ({"threads": 0}, {"chunk_size": 0}):
        with pytest.raises(ValueError) as batch:
            simulate_batch(SHORT, n_runs=2, **kwargs)
        with pytest.raises(ValueError) as study:
            run_montecarlo(SHORT.replace(duration=2.0), runs=2, after=1.0, progress=False,
                           **kwargs)
        assert str(batch.value) == str(study.value)


# -- the gym env -------------------------------------------------------------------------------
@pytest.mark.parametrize(("kwargs", "match"), [
    ({"tracking_weights": (math.nan, 1.0)}, "tracking_weights must be 2 finite numbers"),
    ({"tracking_weights": (math.inf, 1.0)}, "tracking_weights must be 2 finite numbers"),
    ({"dt": 100.0}, "dt = 100.0 s is longer than episode_time = 20.0 s"),
    ({"episode_time": 1e306}, "episode_time = 1e\\+306 s is 1e\\+308 periods"),
    ({"substeps": 10**9}, "substeps must be an integer from 1 to 10,000"),
    ({"multisine_frequencies": 0.5}, "multisine_frequencies must be 2 finite numbers"),
    ({"reference_mix": (math.inf, 1.0, 1.0)}, "reference_mix must be 3 finite numbers"),
    ({"reference_band": ((0.0, math.inf), (-1.0, 1.0))}, "reference_band must be 4 finite"),
    ({"effort_weight": None}, "effort_weight must be a finite number, got None"),
    ({"stop_penalty": (1.0, 2.0)}, "stop_penalty must be a finite number"),
    ({"normalize_actions": "yes"}, "normalize_actions must be True or False"),
])
def test_env_config_refuses_hostile_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EnvConfig(**kwargs)


def test_env_config_of_a_wrong_type():
    with pytest.raises(ValueError, match="config must be an EnvConfig or None, got 5"):
        EnvConfig.from_kwargs(5)


@pytest.mark.parametrize("value", ["1" * 30, "0", "100", "-5", "1e20"])
def test_rt_priority_outside_linux_range_is_one_line(value, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--rig", "sim", "--duration", "0.01", "--rt-priority", value,
              "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "expected an integer in 1..99" in err
    assert "Traceback" not in err and len(err) < 300 and not (tmp_path / "r").exists()


def test_running_out_of_memory_is_one_line(monkeypatch, capsys):
    import twinrotor.cli.simulate as cli_simulate

    def exhausted(args):
        raise MemoryError

    monkeypatch.setattr(cli_simulate, "_simulate", exhausted)
    code = main(["simulate", "--no-plots"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "out of memory" in err[0]
