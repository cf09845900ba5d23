"""cascade-robust's settings by stage: ``[controller.<stage>]`` sub-tables, and the flat
keys of earlier configs still loading, each stage's with a warning that names its
sub-table (``twinrotor.control.cascade_robust_stages``)."""

from __future__ import annotations

import dataclasses
import tomllib
import warnings
from pathlib import Path

import jsonschema
import pytest

from twinrotor.config import ConfigError, from_dict, load_config
from twinrotor.config_tables import json_schema
from twinrotor.control import cascade_robust_stages as stages
from twinrotor.control.designs import CascadeRobustController

ROOT = Path(__file__).resolve().parents[1]
PAPER_GAINS = {"kp_e", "kd_m", "kp_m"}

# configs/cascade-robust.toml written as before the stages had sub-tables (its values)
FLAT = """
[controller]
kind = "cascade-robust"
kp_e = [10.5, 6.2]
kd_m = [8.2, 3.85]
kp_m = [13.2, 2.205]
observer_time = [0.5, 0.2]
rotor_observer_time = [0.05, 0.05]
ki_m = [0.0, 0.0]
aw_gain = [1.0, 1.0]
torque_limit = 1.0
rotor_limit = 2000.0
integral_limit = 0.5
feedforward = true
error_limit = [0.1, 0.2]
coulomb_band = 0.0
reaction_feedforward = true
reaction_limit = 0.002
reaction_zero = 6.0
zero_floor = 0.4
horizon = 3.0
segment = 0.05
model_step = 0.01
error_every = 2
smooth_weight = 0.03
iterations = 3
offset_gain = 0.2
supervise_after = 15.0
switch_error = 0.003
saturation_hold = 1.0
fallback_error = 0.5
fit_gravity = true
"""


def _load(data: dict) -> tuple[object, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cfg = from_dict(data)
    return cfg, [str(w.message) for w in caught if issubclass(w.category, FutureWarning)]


def test_every_setting_but_the_papers_gains_has_exactly_one_stage():
    fields = {f.name for f in dataclasses.fields(CascadeRobustController)} - {"params"}
    staged = [k for keys in stages.STAGES.values() for k in keys]
    assert len(staged) == len(set(staged))
    assert set(staged) == fields - PAPER_GAINS
    assert not set(stages.STAGES) & fields  # a sub-table is never mistaken for a key


def test_the_earlier_flat_config_loads_with_a_warning_naming_each_new_sub_table():
    old, messages = _load(tomllib.loads(FLAT))
    new = load_config(ROOT / "configs" / "cascade-robust.toml")
    assert old.controller == new.controller == CascadeRobustController(
        params=new.controller.params)
    assert len(messages) == len(stages.STAGES)
    flat = tomllib.loads(FLAT)["controller"]
    for stage, keys in stages.STAGES.items():
        (line,) = [m for m in messages if f"[controller.{stage}]" in m]
        assert all(k in line for k in keys if k in flat), line  # later keys were never flat
        assert "deprecated" in line


def test_the_shipped_configs_use_the_sub_tables():
    for path in sorted((ROOT / "configs").glob("*.toml")):
        data = tomllib.loads(path.read_text())
        if data.get("controller", {}).get("kind") == stages.KIND:
            assert not set(data["controller"]) & set(stages.STAGE_OF), path.name
            assert _load(data)[1] == [], path.name


def test_a_resolved_config_is_written_by_stage_and_reads_back():
    cfg = load_config(ROOT / "configs" / "cascade-robust.toml")
    written = tomllib.loads(cfg.to_toml())["controller"]
    assert written["predictive"]["horizon"] == 3.0
    assert written["observers"]["observer_time"] == [0.5, 0.2]
    assert not set(written) & set(stages.STAGE_OF)
    again, messages = _load(tomllib.loads(cfg.to_toml()))
    assert again == cfg and messages == []


@pytest.mark.parametrize(("controller", "match"), [
    ({"horizon": 0.0, "predictive": {"horizon": 3.0}},
     r"\[controller\] horizon is given twice: directly and in \[controller.predictive\]"),
    ({"observers": {"horizon": 3.0}},
     r"\[controller.observers\] horizon is not a setting of this stage \(its settings: "
     r"observer_time, observer_ramp, torque_limit"),
    ({"predictive": 3.0}, r"\[controller.predictive\] must be a table, got 3.0"),
    ({"predictive": {"horizon": -1.0}}, r"^\[controller.predictive\] horizon = -1.0: expected"),
    ({"observers": {"observer_time": [-1.0, 0.2]}},
     r"^\[controller.observers\]: 'observer_time' must be non-negative"),
])
def test_bad_stage_tables_are_named(controller, match):
    with pytest.raises(ConfigError, match=match):
        from_dict({"controller": {"kind": "cascade-robust", **controller}})


def test_a_stage_table_of_another_kind_is_an_unknown_key():
    with pytest.raises(ConfigError, match="predictive"):
        from_dict({"controller": {"kind": "lqr", "predictive": {"horizon": 3.0}}})


def test_the_schema_knows_the_sub_tables_and_still_accepts_flat_keys():
    validator = jsonschema.Draft202012Validator(json_schema())
    validator.validate(tomllib.loads(FLAT))
    validator.validate(tomllib.loads((ROOT / "configs" / "cascade-robust.toml").read_text()))
    with pytest.raises(jsonschema.ValidationError):
        validator.validate({"controller": {"kind": "cascade-robust",
                                           "observers": {"horizon": 3.0}}})
