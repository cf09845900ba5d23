"""The config's declared schema: derived documents in sync, and the JSON Schema checked
by an independent validator (``jsonschema``) against the parser."""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest

import twinrotor as tr
from twinrotor.config import ConfigError, from_dict
from twinrotor.config_tables import TABLES, json_schema, keys_of

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import config_docs  # noqa: E402

VALIDATOR = jsonschema.Draft202012Validator(json_schema())


def test_docs_key_table_and_schema_file_are_generated_from_the_declarations():
    assert config_docs.main(["--check"]) == 0, "run python tools/config_docs.py"
    committed = json.loads((ROOT / "docs" / "twinrotor-config.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(committed)


@pytest.mark.parametrize("path", sorted((ROOT / "configs").glob("*.toml")), ids=lambda p: p.name)
def test_shipped_configs_satisfy_both_the_schema_and_the_parser(path):
    data = tomllib.loads(path.read_text())
    VALIDATOR.validate(data)
    from_dict(data)


def test_tables_without_a_kind_are_the_default_kinds():
    data = {"controller": {"kp_e": [9.0, 5.0]}, "reference": {}}
    VALIDATOR.validate(data)
    assert from_dict(data).controller.kp_e == (9.0, 5.0)


def test_a_resolved_config_satisfies_the_schema_and_reads_back():
    cfg = tr.SimulationConfig().replace(duration=3.0, dt=0.002, noise_psi=1e-3, delay=0.004)
    data = tomllib.loads(cfg.to_toml())
    VALIDATOR.validate(data)
    again = from_dict(data)
    assert again == cfg
    assert (again.options.noise_psi, again.options.delay_steps) == (1e-3, 2)


BAD = [
    {"simulation": {"dt": -1.0}},
    {"simulation": {"substeps": 0}},
    {"simulation": {"duraton": 5.0}},
    {"sensors": {"noise_psi": -1e-3}},
    {"model": {"preset": "papr"}},
    {"controller": {"kind": "mpc"}},
    {"controller": {"kind": "pid", "kp_e": [1.0, 2.0]}},
    {"controller": {"kp_e": [1.0, 2.0, 3.0]}},
    {"reference": {"kind": "step", "psi_rise": 0.0}},
    {"reference": {"kind": "constant", "psi_end": 0.3}},
    {"initial": {"psi": "up"}},
    {"simulaton": {}},
]


@pytest.mark.parametrize("data", BAD, ids=[json.dumps(d) for d in BAD])
def test_schema_and_parser_reject_the_same_bad_tables(data):
    assert not VALIDATOR.is_valid(data)
    with pytest.raises(ConfigError):
        from_dict(data)


def test_every_declared_key_has_a_doc_string():
    for name, table in TABLES.items():
        props = json_schema()["properties"][name]["properties"]
        for f in keys_of(table):
            assert props[f.name].get("description"), f"[{name}] {f.name} has no doc"
    for variant in json_schema()["properties"]["controller"]["oneOf"]:
        for key, prop in variant["properties"].items():
            assert key == "kind" or prop.get("description"), f"[controller] {key}"


def test_replace_validates_like_a_file():
    cfg = tr.SimulationConfig()
    with pytest.raises(ConfigError, match=r"\[simulation\] dt = -0.001: expected a number > 0"):
        cfg.replace(dt=-0.001)
    with pytest.raises(ConfigError, match="not a whole number"):
        cfg.replace(duration=1.0005)
    with pytest.raises(ConfigError, match="cannot replace colour"):
        cfg.replace(colour="red")
    printed = cfg.replace(preset="paper-as-printed")
    assert printed.params.l_T1_sign == -1.0 and printed.controller.params == printed.params


def test_numpy_numbers_in_a_dict_config_are_plain_numbers():
    import numpy as np

    from twinrotor.config import from_dict

    plain = from_dict({"simulation": {"duration": 2.0, "dt": 0.001},
                       "disturbance": {"torque_psi": 0.01},
                       "controller": {"kind": "cascade", "kp_e": [10.5, 6.2]}})
    numpy = from_dict({"simulation": {"duration": np.float64(2.0), "dt": np.float64(0.001)},
                       "disturbance": {"torque_psi": np.float64(0.01)},
                       "controller": {"kind": "cascade", "kp_e": np.array([10.5, 6.2])}})
    assert numpy.duration == plain.duration and numpy.options == plain.options
    assert numpy.controller == plain.controller and numpy.dt == plain.dt
