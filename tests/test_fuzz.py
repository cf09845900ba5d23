"""Hypothesis fuzz of the config loader and the ``twinrotor simulate`` options.

Every outcome must be a result, or a one-line error (exit code 2; 1 for a diverged run):
never a traceback, never a half-written folder. The numbers of examples are fixed
(:data:`CONFIG_EXAMPLES`, :data:`CLI_EXAMPLES`: the README quotes them) and so are the
examples themselves (``derandomize=True``: every run tries the same ones), each example is
bounded by a deadline and runs are kept short (durations of at most 0.05 s, or ones the
size check refuses).
"""

from __future__ import annotations

import contextlib
import io
import os
from datetime import timedelta
from pathlib import Path

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twinrotor.cli import main
from twinrotor.config import ConfigError, SimulationConfig, load_config
from twinrotor.control.designs import CONTROLLERS
from twinrotor.folders import MANIFEST, read_manifest

# 2400 examples, about a minute: `.ci/run` runs them (`-m slow`)
pytestmark = pytest.mark.slow

CONFIG_EXAMPLES = 2000
CLI_EXAMPLES = 400

KEYS = {
    "model": ["preset", "parameters", "lock"],
    "simulation": ["duration", "dt", "substeps", "settle_time", "band", "seed"],
    "initial": ["psi", "phi", "dpsi", "dphi", "omega_m", "omega_t"],
    "controller": ["kind", "kp_e", "kd_e", "kp", "ki", "kd", "tf", "tt", "feedforward", "q",
                   "r", "gains", "lambda_", "observer_time", "rotor_observer_time",
                   "torque_limit", "horizon", "segment", "fit_gravity", "file"],
    "reference": ["kind", "psi", "phi", "psi_start", "psi_end", "psi_time", "psi_rise",
                  "psi_offset", "phi_sines", "psi_sines"],
    "sensors": ["noise_psi", "noise_phi", "noise_omega", "resolution_psi", "resolution_phi"],
    "actuators": ["delay"],
    "disturbance": ["torque_psi", "torque_phi", "torque_std"],
    "estimator": ["kind", "cutoff", "accel_std", "use_gamma"],
    "rig": ["u_max", "max_slew", "psi_min", "psi_max", "phi_min", "lost_after",
            "watchdog_after", "timeout"],
    "output": ["record"],
    "montecarlo": ["runs", "seed"],
}  # fmt: skip
NAMES = ["paper", "measured", "cascade", "pid", "lqr", "cascade-plus", "cascade-robust",
         "program", "constant", "step", "multisine", "mpc", "exact", "derivative", "kalman",
         "true", "none", "psi", "both", "program.csv", ""]  # fmt: skip

scalars = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-3.0, max_value=3.0),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.integers(min_value=-3, max_value=20),
    st.booleans(),
    st.sampled_from(NAMES),
    st.text(max_size=6),
)
values = st.one_of(
    scalars,
    st.lists(scalars, max_size=4),
    st.lists(st.lists(st.floats(min_value=-2, max_value=2), max_size=4), max_size=3),
    st.dictionaries(st.text(max_size=5), scalars, max_size=3),
)


@st.composite
def configs(draw) -> dict:
    doc = {}
    for table in draw(st.lists(st.sampled_from([*KEYS, "bogus"]), unique=True, max_size=5)):
        known = KEYS.get(table, ["x"])
        keys = draw(st.lists(st.one_of(st.sampled_from(known), st.text(max_size=5)),
                             unique=True, max_size=4))
        doc[table] = {k: draw(values) for k in keys}
    if draw(st.booleans()):
        doc["not_a_table"] = draw(scalars)
    return doc


def _write(path: Path, doc: dict) -> None:
    path.write_text(tomli_w.dumps(doc))


@settings(max_examples=CONFIG_EXAMPLES, deadline=timedelta(seconds=5), derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(doc=configs())
def test_config_loader_returns_a_config_or_one_line_error(tmp_path, doc):
    path = tmp_path / "fuzz.toml"
    _write(path, doc)
    try:
        cfg = load_config(path)
    except ConfigError as exc:  # (a ValueError too)
        message = str(exc)
        assert message and "\n" not in message, message
        return
    assert isinstance(cfg, SimulationConfig)
    again = tmp_path / "again.toml"
    again.write_text(cfg.to_toml())
    assert load_config(again) == cfg  # what it writes, it reads back


def test_config_loader_on_bytes_that_are_not_toml(tmp_path):
    for raw in (b"\xff\xfe\x00", b"[simulation\n", b"duration = = 3", b"\x00" * 10):
        path = tmp_path / "bad.toml"
        path.write_bytes(raw)
        try:
            load_config(path)
        except ConfigError as exc:
            assert "\n" not in str(exc)
        else:
            raise AssertionError(f"{raw!r} was accepted")


NUMBERS = ["-1", "0", "nan", "inf", "-inf", "1e9", "abc", "", "0.01", "0.002", "1e-3",
           "0.0005", "2", "1e6", "3", "0x10"]  # fmt: skip
OPTIONS = {
    "--duration": st.sampled_from(["-1", "0", "nan", "inf", "abc", "", "0.01", "0.05", "1e-4",
                                   "-0", "1e-300"]),
    "--dt": st.sampled_from(NUMBERS),
    "--every": st.sampled_from(["0", "-3", "1", "5", "x", "1e3", "1000000", ""]),
    "--csv-every": st.sampled_from(["0", "-1", "1", "7", "x", ""]),
    "--preset": st.sampled_from(["paper", "measured", "nope", ""]),
    "--config": st.sampled_from(["fuzz.toml", "missing.toml", ".", "afile"]),
    "--out": st.sampled_from(["new", ".", "", "afile", "afile/sub", "..", "existing",
                              "existing-empty"]),
}


@st.composite
def argvs(draw) -> list[str]:
    argv = ["simulate", "--no-plots"]
    for option in draw(st.lists(st.sampled_from(list(OPTIONS)), unique=True, max_size=6)):
        argv += [option, draw(OPTIONS[option])]
    if draw(st.booleans()):
        argv.append("--overwrite")
    if "--duration" not in argv:
        argv += ["--duration", "0.01"]
    return argv


def _snapshot(root: Path) -> dict[str, bytes | None]:
    out = {}
    for dirpath, _, files in os.walk(root):
        for name in files:
            p = Path(dirpath) / name
            out[str(p.relative_to(root))] = p.read_bytes()
    return out


@settings(max_examples=CLI_EXAMPLES, deadline=timedelta(seconds=60), derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(argv=argvs(), doc=configs())
def test_cli_options_give_a_result_or_a_one_line_error(tmp_path_factory, monkeypatch, argv,
                                                       doc):
    work = tmp_path_factory.mktemp("cli")
    monkeypatch.chdir(work)
    _write(work / "fuzz.toml", doc)
    (work / "afile").write_text("user data")
    (work / "existing").mkdir()
    (work / "existing" / "theirs.txt").write_text("user data")
    (work / "existing-empty").mkdir()
    before = _snapshot(work)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: one error line, exit code 2
            code = exc.code
            lines = err.getvalue().strip().splitlines()
            assert code == 2 and len(lines) == 1, lines
            assert lines[0].startswith("twinrotor simulate: error:"), lines
            assert _snapshot(work) == before
            return
    lines = err.getvalue().strip().splitlines()
    lines = [ln for ln in lines if not ln.startswith(("twinrotor: warning:",
                                                      "twinrotor: compiling"))]
    assert not list(work.rglob(".twinrotor-tmp-*")), "staging folder left behind"
    if code == 0:
        out = Path(argv[argv.index("--out") + 1]) if "--out" in argv else None
        folders = [out] if out is not None else list((work / "twinrotor-out").iterdir())
        [folder] = folders
        manifest = read_manifest(work / folder)
        assert manifest is not None
        assert set(manifest["files"]) == {p.name for p in (work / folder).iterdir()} - {
            MANIFEST}
        assert {"trajectory.parquet", "trajectory.csv", "metrics.json"} <= set(
            manifest["files"])
        # nothing of the user's was touched
        assert (work / "afile").read_text() == "user data"
        assert (work / "existing" / "theirs.txt").read_text() == "user data"
        return
    assert code in (1, 2), (argv, code, lines)
    assert len(lines) == 1 and lines[0].startswith("twinrotor: error:"), (argv, lines)
    assert _snapshot(work) == before, "a failed run changed the folder"


def test_the_fuzz_names_every_controller_and_table():
    """A controller kind or a config table the fuzz does not name is never fuzzed."""
    from twinrotor.config_tables import TABLES

    assert set(CONTROLLERS) <= set(NAMES)
    assert set(TABLES) | {"controller", "reference", "montecarlo"} <= set(KEYS)
