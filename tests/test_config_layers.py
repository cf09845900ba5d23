"""Config files laid over each other: ``--config A --config B`` (a later file's keys win).

The rule is checked on the loaded objects (which controller, which model, which [rig]),
and through the command line, where a shipped controller file, an identified model and a
rig's description are combined without editing any of them.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import twinrotor as tr
from twinrotor.cli import main
from twinrotor.config import ConfigError, load_config, merge_tables
from twinrotor.rig.settings import load_rig_settings

ROBUST = str(Path(__file__).resolve().parents[1] / "configs" / "cascade-robust.toml")


def _write(path, text: str):
    path.write_text(text)
    return path


def test_a_later_table_merges_into_an_earlier_one_key_by_key() -> None:
    base = {"controller": {"kind": "lqr", "q": [1.0], "parameters": {"C_c": 1.0, "J1": 2.0}},
            "simulation": {"dt": 0.001}}
    layer = {"controller": {"parameters": {"C_c": 3.0}}, "simulation": {"duration": 5.0}}
    merged = merge_tables(base, layer)
    assert merged["controller"] == {"kind": "lqr", "q": [1.0],
                                    "parameters": {"C_c": 3.0, "J1": 2.0}}
    assert merged["simulation"] == {"dt": 0.001, "duration": 5.0}
    assert base["controller"]["parameters"]["C_c"] == 1.0  # the inputs are not changed


def test_a_table_of_another_kind_replaces_the_earlier_one_whole() -> None:
    base = {"controller": {"kind": "lqr", "q": [1.0]}}
    assert merge_tables(base, {"controller": {"kind": "pid"}}) == {"controller": {"kind": "pid"}}
    same = merge_tables(base, {"controller": {"kind": "lqr", "r": [2.0]}})
    assert same == {"controller": {"kind": "lqr", "q": [1.0], "r": [2.0]}}
    model = {"controller": {"preset": "paper", "parameters": {"C_c": 0.02}}}  # no kind
    assert merge_tables(model, base) == {"controller": {"preset": "paper", "kind": "lqr",
                                                        "parameters": {"C_c": 0.02},
                                                        "q": [1.0]}}


def test_a_shipped_controller_takes_the_identified_model_of_a_later_file(tmp_path) -> None:
    ident = _write(tmp_path / "identified.toml",
                   '[model]\npreset = "paper"\n[model.parameters]\nC_c = 0.02\n'
                   '[controller]\npreset = "paper"\n[controller.parameters]\nC_c = 0.021\n')
    rig = _write(tmp_path / "rig.toml", "[simulation]\ndt = 0.002\n[rig]\n"
                 "encoder_counts_psi = 2048\nencoder_counts_phi = 4096\n")
    alone = load_config(ROBUST)
    cfg = load_config([ROBUST, ident, rig])
    assert type(cfg.controller).__name__ == "CascadeRobustController"
    assert cfg.params.C_c == 0.02 and cfg.controller.params.C_c == 0.021
    assert alone.controller.params.C_c == tr.Parameters().C_c
    assert cfg.dt == 0.002
    assert cfg.controller.horizon == alone.controller.horizon > 0  # its own keys kept
    assert load_rig_settings([ROBUST, ident, rig], cfg.params).encoder_counts_psi == 2048
    # the order decides: the last file's horizon wins
    off = _write(tmp_path / "off.toml", "[controller.predictive]\nhorizon = 0.0\n")
    assert load_config([ROBUST, off]).controller.horizon == 0.0
    # a table without a kind merges into a later one of any kind: a key the later kind
    # does not have is an error, not silently dropped
    with pytest.raises(ConfigError, match="predictive"):
        load_config([off, ROBUST.replace("cascade-robust", "lqr")])


def test_an_error_names_the_files_and_the_key(tmp_path) -> None:
    good = _write(tmp_path / "a.toml", "[simulation]\ndt = 0.002\n")
    bad = _write(tmp_path / "b.toml", '[controller]\nkind = "cascade"\nbogus = 1\n')
    with pytest.raises(ConfigError, match=r"a\.toml \+ .*b\.toml: unknown key 'bogus'"):
        load_config([good, bad])
    with pytest.raises(ConfigError, match=r"c\.toml' not found"):
        load_config([good, tmp_path / "c.toml"])


def test_a_program_file_is_read_from_its_own_files_folder(tmp_path) -> None:
    (tmp_path / "exp").mkdir()
    program = _write(tmp_path / "exp" / "program.csv", "t,u_m,u_t\n0,1.0,0.0\n3,0.5,0.0\n")
    run = _write(tmp_path / "exp" / "run.toml", '[simulation]\nduration = 2.0\n'
                 '[controller]\nkind = "program"\nfile = "program.csv"\n')
    rig = _write(tmp_path / "rig.toml", "[rig]\nencoder_counts_psi = 4096\n")
    cfg = load_config([run, rig])
    assert cfg.controller.file == str(program.resolve())


def test_simulate_lays_the_files_over_each_other(tmp_path, capsys) -> None:
    ident = _write(tmp_path / "identified.toml",
                   '[controller]\npreset = "paper"\n[controller.parameters]\nC_c = 0.03\n')
    out = tmp_path / "out"
    code = main(["simulate", "--config", ROBUST, "--config", str(ident), "--duration", "0.2",
                 "--out", str(out), "--no-plots"])
    assert code == 0
    written = load_config(out / "config.toml")
    assert type(written.controller).__name__ == "CascadeRobustController"
    assert written.controller.params.C_c == 0.03 and written.params.C_c == tr.Parameters().C_c


def test_run_plays_an_experiment_with_the_rigs_own_file_laid_over_it(tmp_path,
                                                                      capsys) -> None:
    exp = tmp_path / "exp"
    assert main(["experiment", "pitch-swing", "--out", str(exp)]) == 0
    rig = _write(tmp_path / "rig.toml", "[rig]\nlock_tolerance = 0.03\n")
    out = tmp_path / "log"
    code = main(["run", "--experiment", str(exp), "--config", str(rig), "--rig", "sim",
                 "--duration", "0.2", "--out", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "experiment 'pitch-swing'" in text and "more than 0.03 rad stops" in text
    assert load_rig_settings(out / "config.toml", tr.Parameters()).lock_tolerance == 0.03
