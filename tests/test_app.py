"""The browser app (``twinrotor app``): its pure parts, its CLI, and the page in Chromium.

The browser tests start ``twinrotor app`` on a free port in a subprocess, drive Debian's
headless chromium with Playwright and read every number back from the page (the plots'
data sources, the metrics table's ``data-value`` cells). They are skipped, with the
reason, when chromium or Playwright is missing. Screenshots go to a temporary folder, or
to docs/images/app-*.png (the docs' figures) with ``TWINROTOR_UPDATE_SCREENSHOTS=1``: a
test run never rewrites files of the repository.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from twinrotor import Parameters
from twinrotor.app.gains import GAIN_TABLE, controller_fields, feedback_controllers
from twinrotor.app.runs import METRIC_ROWS, Settings, config_tables, minmax_decimate
from twinrotor.config import from_dict, load_config
from twinrotor.control.designs import CONTROLLERS, CascadeController, CascadeRobustController
from twinrotor.sampling import sample_parameters

ROOT = Path(__file__).resolve().parents[1]
IMAGES = (ROOT / "docs" / "images" if os.environ.get("TWINROTOR_UPDATE_SCREENSHOTS") == "1"
          else Path(tempfile.mkdtemp(prefix="twinrotor-app-shots-")))
CHROMIUM = shutil.which("chromium")
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
]  # fmt: skip


# -- pure parts (no browser) ---------------------------------------------------------------
def test_controller_fields_give_each_designs_own_table():
    """Every registered design's fields, at their defaults, are the design's to_table()."""
    assert set(feedback_controllers()) == set(CONTROLLERS) - {"program"}
    for kind in feedback_controllers():
        design = CONTROLLERS[kind]
        table = {"kind": kind}
        for f in controller_fields(kind):
            if f.kind == "scalar":
                table[f.name] = f.default[0]
            else:
                table[f.name] = list(f.default) if isinstance(f.default, tuple) else f.default
        assert table == design().to_table(), kind


def test_a_design_added_later_gets_fallback_sliders(monkeypatch):
    @dataclasses.dataclass(frozen=True)
    class Robust(CascadeController):
        rho: tuple[float, float] = (0.3, 2.0)
        name = "robust-test"

    monkeypatch.setitem(CONTROLLERS, "robust-test", Robust)
    fields = {f.name: f for f in controller_fields("robust-test")}
    assert set(fields) == {"kp_e", "kd_m", "kp_m", "rho"}
    assert fields["kp_e"].spec is GAIN_TABLE["kp_e"]
    rho = fields["rho"].spec
    assert rho.lo <= 0.3 and rho.hi >= 2.0 and rho.unit == "unit not declared"


def test_minmax_decimate_keeps_every_peak():
    t = np.linspace(0.0, 10.0, 100_001)
    y = np.sin(3 * t) + (np.arange(t.size) == 31_337) * 5.0  # one spike
    td, yd = minmax_decimate(t, y, 500)
    assert len(td) == 1001 and np.all(np.diff(td) >= 0)
    assert yd.max() == y.max() and yd.min() == y.min() and td[-1] == t[-1]
    # every kept sample is a sample of the original
    idx = np.searchsorted(t, td)
    np.testing.assert_array_equal(y[idx], yd)
    short = np.arange(5.0)
    assert minmax_decimate(short, short, 500)[1] is short


@pytest.fixture(scope="module")
def app_run():
    """A short run of the page's pipeline with a plant error and noise."""
    pytest.importorskip("bokeh")
    from twinrotor.app.runs import run

    return run(Settings(duration=1.5, errors={"l_t": 0.1}, noise_psi=1e-3,
                        reference="constant", reference_args={"psi": 0.3, "phi": -0.4}))


def test_each_plotted_curve_is_its_legends_signal_of_the_run(app_run):
    """What the time plots draw (the figures' line glyphs on the shared source), sample by
    sample, against the run's record: ψ, φ and their references, the errors q* − q of the
    errors plot's title, the voltages and the rotor speeds. Two plant errors and noise
    make every curve differ from the others. The measured log's lines ("ψ measured", …),
    with the run's own trajectory CSV as the log, draw the same signals from their source."""
    from twinrotor.app.measured import read_measured
    from twinrotor.app.runs import trajectory_csv
    from twinrotor.app.views import TimePlots

    res = app_run.result
    expected = {
        "ψ": res["psi"], "ψ*": res["psi_ref"], "φ": res["phi"], "φ*": res["phi_ref"],
        "e_ψ": res["psi_ref"] - res["psi"], "e_φ": res["phi_ref"] - res["phi"],
        "u_m": res["u_m"], "u_t": res["u_t"], "ω_m": res["omega_m"], "ω_t": res["omega_t"],
    }
    plots = TimePlots(u_max=2.5)
    plots.show(app_run)
    plots.show_measured(read_measured(trajectory_csv(res), "trajectory.csv"))
    seen = set()
    for fig in plots.figures:
        for item in fig.legend[0].items:
            label = item.label["value"]
            [renderer] = item.renderers
            glyph = renderer.glyph
            data = renderer.data_source.data
            signal = label.removesuffix(" measured")
            assert (renderer.data_source is plots.measured) == (signal != label), label
            t, y = np.asarray(data[glyph.x]), np.asarray(data[glyph.y])
            idx = np.searchsorted(res.t, t)
            np.testing.assert_allclose(res.t[idx], t, rtol=1e-15, atol=0)
            np.testing.assert_allclose(y, expected[signal][idx], rtol=1e-15, atol=1e-15,
                                       err_msg=label)  # fmt: skip
            seen.add(label)
    measured = {"ψ", "φ", "e_ψ", "e_φ", "u_m", "u_t", "ω_m", "ω_t"}
    assert seen == set(expected) | {f"{s} measured" for s in measured}
    assert np.ptp(expected["e_φ"]) > 0.1 and np.ptp(expected["e_ψ"]) > 0.1


def test_a_pinned_run_keeps_its_angles_and_errors_curves(app_run):
    from twinrotor.app.views import PINNED, TimePlots

    plots = TimePlots(u_max=2.5)
    plots.pin(0, app_run)
    data = plots.pins[0].data
    assert set(data) == {name for n in ("psi", "phi", "e_psi", "e_phi") for name in (n, "t_" + n)}
    for name in PINNED:
        np.testing.assert_array_equal(data[name], app_run.curves[name])
        np.testing.assert_array_equal(data["t_" + name], app_run.curves["t_" + name])
    plots.pin(0, None)
    assert all(len(v) == 0 for v in plots.pins[0].data.values())


def test_metric_cells_show_the_value_in_the_rows_unit(app_run):
    """A cell holds the raw SI value in data-value and shows it times the row's scale."""
    import re

    from twinrotor.app.views import metrics_html

    page = metrics_html(app_run, [])
    for key, _, _unit, scale in METRIC_ROWS:
        row = re.search(rf'<tr data-metric="{key}">.*?</tr>', page).group(0)
        raw, shown = re.search(r'<td data-value="([^"]*)">([^<]*)</td>', row).groups()
        value = float(raw)
        assert value == app_run.metrics[key] or (np.isnan(value) and np.isnan(
            app_run.metrics[key]))
        if np.isfinite(value):
            assert float(shown) == pytest.approx(value * scale, rel=1e-3), key
    sat = app_run.metrics["u_m_sat_fraction"]
    assert 0.0 < sat < 1.0  # a fraction shown in %, so the scale matters here


def test_encoder_counts_set_the_step_of_a_whole_turn():
    sensors = config_tables(Settings(encoder_counts=4096))["sensors"]
    assert sensors["resolution_psi"] == sensors["resolution_phi"] == 2.0 * math.pi / 4096
    assert "resolution_psi" not in config_tables(Settings())["sensors"]


def test_poles_are_the_linearizations_eigenvalues_by_real_part():
    from twinrotor.app.runs import poles_at
    from twinrotor.linearize import linearize

    poles = poles_at(Parameters(), 0.3, 0.2)
    expect = np.linalg.eigvals(linearize(0.3, 0.2, Parameters()).A)
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(expect), rtol=1e-12)
    assert np.all(np.diff(poles.real) >= 0.0)
    assert len(set(np.round(poles.real, 6))) > 2  # distinct real parts: the order is tested


@pytest.fixture(scope="module")
def saturated_run():
    """The cascade with K_P^m = 60 on both axes: both voltages at their limit and both
    errors swinging by radians until the end (a run that does not diverge)."""
    from twinrotor import simulate

    return simulate({"simulation": {"duration": 60.0},
                     "controller": {"kind": "cascade", "kp_m": [60.0, 60.0]}})  # fmt: skip


def test_a_saturated_limit_cycle_is_warned_about(saturated_run):
    from twinrotor.app.run_checks import run_warnings

    found = {(w.kind, w.signal): w.text for w in run_warnings(saturated_run)}
    assert set(found) == {("saturation", "u_m"), ("saturation", "u_t"),
                          ("limit-cycle", "e_psi"), ("limit-cycle", "e_phi")}  # fmt: skip
    # the metric over the whole run (its own code) agrees: at least the settled 5/6 of it
    assert saturated_run.metrics["u_m_sat_fraction"] > 0.8
    assert "after t = 10 s" in found[("saturation", "u_m")]
    e = saturated_run["psi_ref"] - saturated_run["psi"]
    assert np.ptp(e[saturated_run.t > 35.0]) > 1.0  # radians: the swing is real


@pytest.mark.parametrize("kind", ["cascade", "pid", "lqr", "cascade-plus", "cascade-robust"])
def test_good_runs_of_every_controller_have_no_warning(kind):
    """No false alarm on the paper's reference, with sensor noise and with a plant error
    (PID's settled error is 0.11 rad there: large, but it follows the reference, no cycle)."""
    from twinrotor import simulate
    from twinrotor.app.run_checks import run_warnings

    for extra in ({}, {"sensors": {"noise_psi": 2e-3, "noise_phi": 2e-3}},
                  {"model": {"parameters": {"l_t": 0.3, "C_Tm_pos": 1.7e-5}}}):  # fmt: skip
        result = simulate({"simulation": {"duration": 30.0}, "controller": {"kind": kind}}
                          | extra)  # fmt: skip
        assert run_warnings(result) == [], (kind, extra)


def test_the_page_warns_in_its_banner_and_in_the_plot_titles(short_app):
    short_app.controls.kind.value = "cascade"
    short_app.controls.duration.text.value = "30"
    try:
        for axis in (0, 1):
            short_app.controls.gain_fields["kp_m"][axis].text.value = "60"
        assert short_app.warnings.visible
        assert "u_m is saturated" in short_app.warnings.object
        assert 'data-kind="limit-cycle"' in short_app.warnings.object
        titles = {f.title.text.split("   ")[0]: f.title.text for f in short_app.plots.figures}
        assert "⚠ u_m is saturated" in titles["voltages [V]"]
        assert "⚠" not in titles["rotor speeds [rad/s]"]
    finally:
        short_app.controls.gain_fields["kp_m"][0].text.value = "13.2"
        short_app.controls.gain_fields["kp_m"][1].text.value = "2.205"
        short_app.controls.duration.text.value = "1"
    assert not short_app.warnings.visible
    assert all("⚠" not in f.title.text for f in short_app.plots.figures)


def _closed_loop_rows(app) -> list[str]:
    import re

    table = re.search(r'data-which="closed loop">(.*?)</table>', app.poles.object).group(1)
    return re.findall(r"<tr><td>([^<]*)</td>", table)


def test_the_closed_loop_poles_follow_the_gains(short_app):
    """The page's closed-loop table is closed_loop_poles of the run's own design and plant,
    and a moved gain moves it."""
    import re

    from twinrotor.closed_loop import closed_loop_poles

    short_app.controls.kind.value = "cascade"
    before = _closed_loop_rows(short_app)
    cfg = short_app.current.result.config
    psi, phi = float(short_app.current.frames["psi_ref"][0]), float(
        short_app.current.frames["phi_ref"][0])
    expected = closed_loop_poles(cfg.controller, round(psi, 3), round(phi, 3), cfg.params,
                                 cfg.dt)  # fmt: skip
    assert len(before) == len(expected.s) == 6
    shown = [float(re.match(r"[+-]\d+\.\d+", row).group(0)) for row in before]
    np.testing.assert_allclose(shown, expected.s.real, atol=6e-5)  # 4 decimals shown
    assert 'data-stable="true"' in short_app.poles.object
    short_app.controls.gain_fields["kd_m"][0].text.value = "3"
    try:
        after = _closed_loop_rows(short_app)
        assert after != before
    finally:
        short_app.controls.gain_fields["kd_m"][0].text.value = "8.2"
    assert _closed_loop_rows(short_app) == before


def test_the_pole_map_draws_the_root_locus_of_the_gain_last_moved(short_app):
    """The pole map: the root locus of the gain moved last (a single component), whose
    entry at 1x is the closed-loop table's poles; a change of several gains keeps it."""
    from twinrotor.app import runs
    from twinrotor.app.locus_view import pole_map_png
    from twinrotor.closed_loop import LOCUS_FACTORS

    short_app.controls.kind.value = "cascade"
    assert not short_app.pole_map.visible  # off until asked for: it costs a second a run
    short_app.locus_toggle.value = True
    short_app.controls.gain_fields["kp_m"][1].text.value = "3"
    try:
        assert short_app._locus_gain == ("kp_m", 1) and short_app.pole_map.visible
        png = short_app.pole_map.object
        assert isinstance(png, bytes) and png.startswith(b"\x89PNG")
        run, point = short_app.current, short_app._last_pole_point
        locus = runs.locus_at(run, *point, ("kp_m", 1))
        assert [f for f, _ in locus] == list(LOCUS_FACTORS)
        closed = runs.closed_loop_at(run, *point)
        [at_one] = [poles for f, poles in locus if f == 1.0]
        np.testing.assert_allclose(np.sort_complex(at_one.s), np.sort_complex(closed.s),
                                   atol=1e-9)  # fmt: skip
        assert png != pole_map_png(closed, None, "")  # the locus is in the picture
    finally:
        short_app.controls.gain_fields["kp_m"][1].text.value = "2.205"
        short_app.locus_toggle.value = False
    assert not short_app.pole_map.visible
    a = Settings(gains={"kp_e": [10.5, 6.2], "kp_m": [13.2, 2.205], "feedforward": True})
    b = Settings(gains={"kp_e": [10.5, 7.0], "kp_m": [13.2, 2.205], "feedforward": True})
    c = Settings(gains={"kp_e": [1.0, 7.0], "kp_m": [1.0, 2.205], "feedforward": True})
    assert runs.locus_gain(b, a, None) == ("kp_e", 1)
    assert runs.locus_gain(c, b, ("kp_m", 0)) == ("kp_m", 0)  # two moved at once: kept
    assert runs.locus_gain(a, None, None) == ("kp_e", 0)  # the first numeric gain
    assert runs.locus_gain(Settings(controller="x", gains={"on": True}), a, ("kp_e", 1)) is None


def test_plant_error_goes_to_the_plant_and_the_model_stays_nominal():
    s = Settings(spread=0.1, seed=7, errors={"l_t": 0.1, "C_Tm_pos": -0.2})
    cfg = from_dict(config_tables(s))
    drawn = sample_parameters(np.random.default_rng(7), Parameters(), 0.1)
    assert cfg.params.l_t == pytest.approx(drawn.l_t * 1.1, rel=1e-15)
    assert cfg.params.C_Tm_pos == pytest.approx(drawn.C_Tm_pos * 0.8, rel=1e-15)
    assert cfg.params.k_um == drawn.k_um
    assert cfg.controller.params == Parameters()
    assert from_dict(config_tables(Settings())).controller.params == cfg.controller.params


def test_cli_app_bad_port_missing_panel_and_host_warning(monkeypatch, capsys):
    from twinrotor import app
    from twinrotor.cli import main

    assert main(["app", "--port", "70000"]) == 2
    assert "70000" in capsys.readouterr().err
    calls = []
    monkeypatch.setattr(app, "serve", lambda **kw: calls.append(kw))
    assert main(["app", "--host", "0.0.0.0", "--no-browser", "--port", "5123"]) == 0
    assert "warning: --host 0.0.0.0" in capsys.readouterr().err
    assert calls == [{"port": 5123, "host": "0.0.0.0", "open_browser": False, "log": None}]
    monkeypatch.setitem(sys.modules, "panel", None)  # import panel -> ImportError
    assert main(["app"]) == 2
    assert "pip install '.[app]'" in capsys.readouterr().err


@pytest.fixture(scope="module")
def short_app():
    """A page without a browser (every change runs at once), with 1 s runs."""
    pytest.importorskip("panel")
    from twinrotor.app.page import TuningApp

    app = TuningApp()
    app.controls.duration.text.value = "1"
    assert app.current.settings.duration == 1.0
    return app


def _shown_controller(app) -> str:
    import re

    return re.search(r"data-controller='([^']*)'", app.shown.object).group(1)


def test_every_registered_controller_runs_from_the_page(short_app):
    """Each design of the registry, selected in the dropdown, runs with the settings its
    widgets send: the loader takes them (integer keys as integers) without a warning, and
    the plots' label names the controller they belong to."""
    import warnings

    for kind in feedback_controllers():
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a deprecated layout of the config fails too
            short_app.controls.kind.value = kind
        assert not short_app.status.visible, (kind, short_app.status.object)
        assert short_app.current.settings.controller == kind
        assert type(short_app.current.result.config.controller) is CONTROLLERS[kind]
        assert _shown_controller(short_app) == kind
    short_app.controls.kind.value = "cascade"


def test_a_failed_switch_keeps_naming_the_controller_shown(short_app, monkeypatch):
    from twinrotor import ConfigError
    from twinrotor.app import page

    real = page.runs.run

    def refuse_lqr(settings):
        if settings.controller == "lqr":
            raise ConfigError("[controller] refused for the test")
        return real(settings)

    monkeypatch.setattr(page.runs, "run", refuse_lqr)
    short_app.controls.kind.value = "cascade"
    short_app.controls.kind.value = "pid"
    assert _shown_controller(short_app) == "pid"
    short_app.controls.kind.value = "lqr"
    assert short_app.status.visible and "refused for the test" in short_app.status.object
    assert "worked (pid)" in short_app.status.object
    assert _shown_controller(short_app) == "pid"
    assert short_app.current.settings.controller == "pid"
    short_app.controls.kind.value = "cascade"
    assert not short_app.status.visible and _shown_controller(short_app) == "cascade"


def test_every_gain_shows_its_declared_unit():
    """The unit of each slider is the one the design declares (``config_tables``), for
    every registered controller; none is left "unit not declared"."""
    from twinrotor.config_tables import key_properties

    for kind in feedback_controllers():
        props = key_properties(CONTROLLERS[kind])
        for f in controller_fields(kind):
            if f.spec is None:
                continue
            declared = props[f.name].get("unit", "").replace("^2", "²").replace("^3", "³")
            assert f.spec.unit == declared, (kind, f.name)
            assert f.spec.lo <= min(f.default) and max(f.default) <= f.spec.hi, (kind, f.name)


def test_a_refused_value_goes_back_to_the_one_in_use_and_its_message_clears(short_app):
    short_app.controls.kind.value = "cascade"
    field = short_app.controls.gain_fields["kp_e"][1]
    assert field.text.value == "6.2" and field.value == 6.2
    field.text.value = "75"
    assert field.message.visible and "refused: 75 is not in [0.1, 60] 1/s" in field.message.object
    assert field.text.value == "6.2" and field.value == 6.2  # the box shows what runs
    assert field.message.visible  # the revert itself does not hide the reason
    assert short_app.current.settings.gains["kp_e"][1] == 6.2
    short_app.controls.gain_fields["kp_m"][0].text.value = "12"  # another change runs
    assert not short_app.status.visible and short_app.current.settings.gains["kp_m"][0] == 12
    assert not field.message.visible
    seed = short_app.controls.seed
    seed.text.value = "2.5"  # an integer field refuses a fraction, and reverts
    assert seed.message.visible and seed.text.value == "0" and seed.value == 0
    short_app.controls.gain_fields["kp_m"][0].text.value = "13.2"
    assert not seed.message.visible


def test_failed_run_keeps_the_last_good_one_and_recovers():
    pytest.importorskip("panel")
    from twinrotor.app.page import TuningApp

    app = TuningApp()
    good = app.current.metrics["e_psi_rms"]
    app.controls.dt.value = 500.0  # ms: RK4 at 0.5 s diverges (simulator's message)
    assert app.status.visible and "diverged" in app.status.object
    assert app.current.metrics["e_psi_rms"] == good
    app.controls.dt.value = 1.0
    assert not app.status.visible and app.current.metrics["e_psi_rms"] == good


# -- the page in Chromium ------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server():
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (apt-get install chromium, see .ci/run)")
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    pytest.importorskip("panel", reason="the app extra is not installed")
    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "twinrotor.cli", "app", "--port", str(port), "--no-browser"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=ROOT,
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}/"
    try:
        deadline = time.monotonic() + 120
        while True:
            with contextlib.suppress(OSError):
                urllib.request.urlopen(url, timeout=60).close()  # makes a session: warm-up
                break
            if proc.poll() is not None or time.monotonic() > deadline:
                out = proc.stdout.read().decode() if proc.poll() is not None else ""
                pytest.fail(f"twinrotor app did not come up at {url}: {out}")
            time.sleep(0.5)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@pytest.fixture(scope="module")
def browser(server):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser, server):
    """A fresh session; fails the test on any console error or page error."""
    ctx = browser.new_context(viewport={"width": 1500, "height": 1250}, accept_downloads=True)
    pg = ctx.new_page()
    pg.set_default_timeout(60_000)
    errors: list[str] = []
    pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(server, timeout=120_000)
    pg.wait_for_function(f"() => {_CURVES} && {_CURVES}.data.psi.length > 0")
    pg.locator("tr[data-metric] td[data-value]").first.wait_for()
    yield pg
    ctx.close()
    assert errors == [], errors


_CURVES = (
    "(window.Bokeh && Bokeh.documents.length && "
    "Bokeh.documents[0].get_model_by_name('curves'))"
)
_SUM = (
    "Array.from(Bokeh.documents[0].get_model_by_name('{}').data['{}'])"
    ".reduce((a, b) => a + b, 0)"
)


def _sum(page, source: str = "curves", column: str = "psi") -> float:
    return page.evaluate(f"() => {_SUM.format(source, column)}")


def _metrics(page, column: int = 0) -> dict[str, float]:
    out = {}
    for key, *_ in METRIC_ROWS:
        cell = page.locator(f"tr[data-metric={key}] td[data-value]").nth(column)
        out[key] = float(cell.get_attribute("data-value"))
    return out


def _rms(page) -> str:
    return page.locator("tr[data-metric=e_psi_rms] td[data-value]").first.get_attribute(
        "data-value"
    )


def _wait_for_new_run(page, old_sum: float, old_rms: str) -> float:
    """Seconds until the plotted ψ data differs from ``old_sum``; then waits for the
    metrics table too (it is a separate message) to leave ``old_rms``."""
    start = time.perf_counter()
    page.wait_for_function(f"() => {_SUM.format('curves', 'psi')} !== {old_sum!r}",
                           polling="raf", timeout=30_000)  # fmt: skip
    seconds = time.perf_counter() - start
    deadline = time.monotonic() + 15
    while _rms(page) == old_rms and time.monotonic() < deadline:
        time.sleep(0.05)
    return seconds


def _drag(page, css: str, dx: float) -> float:
    """Drag a slider's handle by dx px; seconds from the release to the new plotted data."""
    before, rms = _sum(page), _rms(page)
    box = page.locator(f"{css} .noUi-handle").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + dx, y, steps=4)
    page.mouse.up()
    return _wait_for_new_run(page, before, rms)


@pytest.mark.slow
def test_slider_reruns_plots_and_metrics_and_pins(page):
    IMAGES.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=IMAGES / "app-overview.png", full_page=True)
    first = _metrics(page)
    psi_sum = _sum(page)
    assert page.locator(".text-kp_e-0 input").input_value() == "10.5"
    # each release re-runs: a new gain in the field, new plotted data (_drag waits for it),
    # new metrics (the latency is measured by benchmarks/bench_app_latency.py)
    for dx in (60, -30, 45, -50, 40):
        gain_before, rms_before = page.locator(".text-kp_e-0 input").input_value(), _rms(page)
        _drag(page, ".slider-kp_e-0", dx)
        assert page.locator(".text-kp_e-0 input").input_value() != gain_before
        assert _rms(page) != rms_before
    gain = float(page.locator(".text-kp_e-0 input").input_value())
    assert gain != 10.5 and 0.1 <= gain <= 60.0
    second = _metrics(page)
    assert _sum(page) != psi_sum
    assert second["e_psi_rms"] != first["e_psi_rms"]
    assert second["u_t_energy"] != first["u_t_energy"] or second["u_m_energy"] != first[
        "u_m_energy"
    ]
    page.locator(".pin-run button").click()
    page.wait_for_function(f"() => {_SUM.format('pin0', 'psi')} === {_sum(page)!r}")
    _drag(page, ".slider-kp_m-0", 80)
    pinned = _metrics(page, column=1)
    assert pinned == second  # the pin column keeps the pinned run's numbers
    assert _metrics(page)["e_psi_rms"] != second["e_psi_rms"]
    page.screenshot(path=IMAGES / "app-pinned.png", full_page=True)


@pytest.mark.slow
def test_animation_plays_and_moves_the_plot_cursor(page):
    frame = page.locator(".rig-readout [data-frame]")
    assert frame.get_attribute("data-frame") == "0"
    buttons = page.locator(".rig-player button")
    buttons.nth(5).click()  # play (buttons: slower, first, back, reverse, pause, play, ...)
    deadline = time.monotonic() + 30
    while int(frame.get_attribute("data-frame")) < 10 and time.monotonic() < deadline:
        time.sleep(0.2)
    buttons.nth(4).click()  # pause
    cursor_js = "() => Bokeh.documents[0].get_model_by_name('cursor0').location"
    side_js = "() => Bokeh.documents[0].get_model_by_name('rig_side').data.ys[0]"

    def shown() -> tuple[int, float, float, float, float]:
        k, t = int(frame.get_attribute("data-frame")), float(frame.get_attribute("data-t"))
        psi = float(page.locator(".rig-readout span").inner_text().split("ψ = ")[1].split()[0])
        side = page.evaluate(side_js)
        # beam from tail (-l_t) to main (+l_m): its rise is (l_m + l_t) sin psi
        return k, t, page.evaluate(cursor_js), side[1] - side[0], psi

    # frames sent before the pause may still arrive, the readout, the cursor and the rig
    # drawing each in their own message: wait until the page has settled on one frame
    deadline = time.monotonic() + 30  # a bound on the wait (a loaded machine is slow)
    k, t, cursor, slope, psi_shown = shown()
    while time.monotonic() < deadline:
        time.sleep(0.3)
        again = shown()
        if again == (k, t, cursor, slope, psi_shown) and cursor == t:
            break
        k, t, cursor, slope, psi_shown = again
    assert k >= 10 and t == pytest.approx(0.05 * k, abs=1e-9)
    assert cursor == pytest.approx(t, abs=1e-12)
    assert slope == pytest.approx((0.246 + 0.282) * math.sin(psi_shown), abs=2e-3)


@pytest.mark.slow
def test_export_reproduces_the_page_with_the_cli(page, tmp_path):
    page.get_by_text("Plant vs the controller's model").click()
    for css, value in ((".text-spread input", "10"), (".text-seed input", "3"),
                       (".text-kp_e-1 input", "7.5")):  # fmt: skip
        before, rms = _sum(page), _rms(page)
        page.locator(css).fill(value)
        page.locator(css).press("Enter")
        _wait_for_new_run(page, before, rms)
    shown = _metrics(page)
    with page.expect_download(timeout=60_000) as info:
        page.locator(".download-config").get_by_role("button").click()
    config = tmp_path / info.value.suggested_filename
    info.value.save_as(config)
    command = page.locator(".command-line input").input_value()
    assert command == f"twinrotor simulate --config {config.name}"
    with page.expect_download(timeout=60_000) as info:
        page.locator(".download-csv").get_by_role("button").click()
    csv = tmp_path / "page.csv"
    info.value.save_as(csv)
    args = [*command.split()[1:], "--no-plots", "--csv-every", "1", "--out", "out"]
    done = subprocess.run([sys.executable, "-m", "twinrotor.cli", *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())["metrics"]
    for key, value in shown.items():
        assert metrics[key] == pytest.approx(value, rel=1e-12, abs=1e-15, nan_ok=True), key
    assert csv.read_bytes() == (tmp_path / "out" / "trajectory.csv").read_bytes()
    # the file holds what the page set: the plant drawn with seed 3 at 10 %, the controller
    # on the nominal model, the gain typed in
    cfg = load_config(config)
    assert cfg.params == sample_parameters(np.random.default_rng(3), Parameters(), 0.1)
    assert cfg.controller.params == Parameters()
    assert cfg.controller.kp_e[1] == 7.5


@pytest.mark.slow
def test_bad_input_is_refused_and_a_diverging_run_is_reported(page):
    before = _metrics(page)
    field = page.locator(".text-kp_e-1 input")
    field.fill("75")
    field.press("Enter")
    message = page.get_by_text("refused: 75 is not in [0.1, 60] 1/s")
    message.wait_for(state="visible")
    deadline = time.monotonic() + 30  # the reverted value is a message of its own
    while field.input_value() != "6.2" and time.monotonic() < deadline:
        time.sleep(0.05)
    assert field.input_value() == "6.2"  # the box shows the value in use
    assert _metrics(page) == before
    psi_sum = _sum(page)
    page.locator(".select-dt select").select_option("500.0")
    alert = page.locator(".run-error")
    page.get_by_text("simulation diverged at t =").wait_for(state="visible")
    page.screenshot(path=IMAGES / "app-errors.png", full_page=False)
    assert _sum(page) == psi_sum and _metrics(page) == before
    page.locator(".select-dt select").select_option("1.0")
    alert.wait_for(state="hidden")
    message.wait_for(state="hidden")  # the run after the refusal succeeded
    assert _metrics(page) == before


@pytest.mark.slow
def test_cascade_robust_runs_in_the_browser_and_the_label_follows(page):
    """The dropdown's staged design runs (no error text), its plots replace the cascade's,
    the label names it, and its stage settings are folded."""
    shown = page.locator(".plots-controller [data-controller]")
    assert shown.get_attribute("data-controller") == "cascade"
    before, rms = _sum(page), _rms(page)
    page.locator(".select-controller select").select_option("cascade-robust")
    page.locator(".plots-controller [data-controller='cascade-robust']").wait_for(timeout=120_000)
    _wait_for_new_run(page, before, rms)
    assert not page.locator(".run-error").is_visible()
    assert page.get_by_text("This run failed").count() == 0
    assert page.get_by_text("unit not declared").count() == 0
    page.get_by_text("Predictive stage (advanced)").wait_for(state="visible")
    assert not page.locator(".text-horizon-0 input").is_visible()  # folded by default
    page.get_by_text("Predictive stage (advanced)").click()
    page.locator(".text-error_every-0 input").wait_for(state="visible")
    shipped = {f.name: f.default for f in dataclasses.fields(CascadeRobustController)}
    assert page.locator(".text-error_every-0 input").input_value() == str(
        shipped["error_every"])  # the design's own setting, shown as an integer
    page.screenshot(path=IMAGES / "app-cascade-robust.png", full_page=True)


def _open(browser, server, width: int, height: int):
    """A fresh session in a window of width × height px, once its first run is drawn."""
    ctx = browser.new_context(viewport={"width": width, "height": height})
    pg = ctx.new_page()
    pg.set_default_timeout(60_000)
    pg.goto(server, timeout=120_000)
    pg.wait_for_function(f"() => {_CURVES} && {_CURVES}.data.psi.length > 0")
    pg.locator("tr[data-metric] td[data-value]").first.wait_for()
    return ctx, pg


@pytest.mark.slow
@pytest.mark.parametrize(("width", "height"), [(1280, 720), (1920, 1080)])
def test_the_page_fits_the_window_without_horizontal_scrolling(browser, server, width, height):
    """The document is no wider than the window, and the poles, the metrics and every
    plot lie inside it."""
    ctx, pg = _open(browser, server, width, height)
    try:
        pg.locator(".poles-pane table").first.wait_for()
        assert pg.evaluate("() => document.documentElement.scrollWidth") <= width
        boxes = [pg.locator(".poles-pane").bounding_box(),
                 pg.locator(".metrics-pane").bounding_box(),
                 *[pg.locator(".bk-Figure, .bk-figure").nth(i).bounding_box()
                   for i in range(pg.locator(".bk-Figure, .bk-figure").count())]]
        assert len(boxes) >= 2 + 5
        for box in boxes:
            assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width, box
    finally:
        ctx.close()


_WATCH_BUSY = """() => {
  const doc = Bokeh.documents[0];
  const busy = [...doc._all_models.values()]
    .find(m => m.css_classes && m.css_classes.includes('run-busy'));
  const sign = Bokeh.index.find_one(busy).el.shadowRoot.querySelector('.busy-box');
  const gains = [...doc._all_models.values()]
    .find(m => m.css_classes && m.css_classes.includes('gains-box'));
  const curves = doc.get_model_by_name('curves');
  const seen = window._busy = {t0: performance.now(), shown: null, hidden: null, data: null,
                               widgets: null, box: null, changed: null, server: null};
  const now = () => performance.now() - seen.t0;
  // the user's change of the select: the window's capture listener hears it first
  window.addEventListener('input', () => {
    if (seen.changed === null) seen.changed = now();
  }, true);
  new MutationObserver(() => {
    const on = sign.hasAttribute('data-shown');
    if (on && seen.shown === null) {
      seen.shown = now();
      const r = sign.getBoundingClientRect();
      seen.box = {x: r.x, y: r.y, width: r.width, height: r.height};
    }
    if (!on && seen.shown !== null && seen.hidden === null) seen.hidden = now();
  }).observe(sign, {attributes: true, attributeFilter: ['data-shown']});
  // the server's own word that a run is under way
  busy.data.property('busy').change.connect(() => {
    if (busy.data.busy && seen.server === null) seen.server = now();
  });
  curves.properties.data.change.connect(() => { if (seen.data === null) seen.data = now(); });
  gains.property('children').change.connect(() => {
    if (seen.widgets === null) seen.widgets = now();
  });
}"""


@pytest.mark.slow
def test_a_controller_switch_shows_the_busy_sign_until_its_run_is_drawn(browser, server):
    """Switching the controller (widgets rebuilt, then a run) shows the busy sign in the
    window's corner, scrolled to the plots or not, from before the new widgets arrive until
    the run has ended; ms from the switch are printed (``-s``)."""
    ctx, pg = _open(browser, server, 1280, 720)
    try:
        pg.mouse.wheel(0, 3000)  # down at the plots
        pg.evaluate(_WATCH_BUSY)
        pg.locator(".select-controller select").select_option("cascade-robust")
        pg.locator(".plots-controller [data-controller='cascade-robust']").wait_for(
            state="attached", timeout=120_000)
        pg.wait_for_function("() => window._busy.hidden !== null && window._busy.data !== null",
                             timeout=120_000)  # fmt: skip
        seen = pg.evaluate("() => window._busy")
        assert seen["shown"] is not None, "the busy sign never appeared"
        # shown by the browser before the server's answer to the switch came back
        assert seen["server"] is not None and seen["shown"] < seen["server"], seen
        box = seen["box"]  # where the sign was drawn when it appeared: in the window
        assert box["width"] > 100 and box["height"] > 10, box
        assert box["y"] >= 0 and box["y"] + box["height"] <= 720, box
        assert box["x"] >= 0 and box["x"] + box["width"] <= 1280, box
        print(f"busy sign: shown {seen['shown'] - seen['changed']:.0f} ms, the server's "
              f"{seen['server'] - seen['changed']:.0f} ms, new widgets "
              f"{seen['widgets'] - seen['changed']:.0f} ms, hidden "
              f"{seen['hidden'] - seen['changed']:.0f} ms, new curves "
              f"{seen['data'] - seen['changed']:.0f} ms after the switch")
        # up before the new controller's widgets are built, the slow part of a switch, and
        # within 0.3 s of it: the browser shows it in the select's own event (a sign sent
        # by the server took 220-520 ms here, 12.7 s when it came after the widgets)
        assert seen["shown"] is not None and seen["shown"] < seen["widgets"] < seen["data"]
        assert seen["changed"] is not None and seen["shown"] - seen["changed"] < 300.0, seen
        assert seen["hidden"] is not None and seen["hidden"] > seen["shown"]
    finally:
        ctx.close()


def test_an_exercise_link_locks_its_fields_and_keeps_them_locked():
    """``lock=`` in the address greys out those fields (slider and box), the controller
    select and the reset of a locked gain; the lock survives the address, a typo is
    dropped, and the other fields stay free."""
    pytest.importorskip("panel")
    from twinrotor.app.controls import Controls

    query = {"controller": "cascade", "kp_m": "20,2.205",
             "lock": "kp_m,controller,duration,no_such_field"}  # fmt: skip
    c = Controls(lambda: None, initial=query)
    assert all(w.slider.disabled and w.text.disabled for w in c.gain_fields["kp_m"])
    assert c.kind.disabled and c.duration.text.disabled and c.reset.disabled
    assert not any(w.text.disabled for w in c.gain_fields["kp_e"])
    assert not c.reference.disabled and not c.seed.text.disabled
    assert c.settings().gains["kp_m"] == [20.0, 2.205]
    state = c.url_state()
    assert state["lock"] == "controller,duration,kp_m"
    again = Controls(lambda: None, initial=state)
    assert again.url_state() == state and again.settings() == c.settings()
    assert all(w.text.disabled for w in again.gain_fields["kp_m"])
    free = Controls(lambda: None, initial={"controller": "cascade"})
    assert "lock" not in free.url_state() and not free.kind.disabled


def test_the_controls_come_back_from_their_query():
    """url_state() read back by a new set of controls gives the same settings, for a
    staged design with a flag, a reference kind and the selects; a bad value is refused."""
    pytest.importorskip("panel")
    from twinrotor.app.controls import Controls

    c = Controls(lambda: None)
    assert c.url_state() == {"controller": "cascade"}
    c.kind.value = "cascade-robust"
    c.gain_fields["kp_e"][1].text.value = "7.5"
    c.gain_fields["feedforward"][0].value = not c.gain_fields["feedforward"][0].value
    c.reference.value = "step"
    c.reference_fields["psi_end"].text.value = "0.3"
    c.spread.text.value, c.dt.value, c.encoder.value = "10", 2.0, 1024
    state = c.url_state()
    assert state["kp_e"] == "10.5,7.5" and state["ref.psi_end"] == "0.3"
    again = Controls(lambda: None, initial=state)
    assert again.settings() == c.settings() and again.url_state() == state
    assert again.settings() != Controls(lambda: None).settings()
    bad = Controls(lambda: None, initial={"controller": "nope", "kp_e": "99,1"})
    assert bad.settings().controller == "cascade" and bad.settings().gains["kp_e"] == [10.5, 1.0]
    assert "refused: 99" in bad.gain_fields["kp_e"][0].message.object


@pytest.mark.slow
def test_the_address_holds_the_state_and_opening_it_reproduces_the_page(browser, server):
    """After a few changes the address bar holds them; the same address in a new tab shows
    the same controls, the same plotted ψ and the same metrics."""
    ctx, pg = _open(browser, server, 1500, 1250)
    try:
        before, rms = _sum(pg), _rms(pg)
        pg.locator(".select-reference select").select_option("constant")
        _wait_for_new_run(pg, before, rms)
        pg.get_by_text("Plant vs the controller's model").click()
        for css, value in ((".text-ref-psi input", "0.3"), (".text-kp_e-1 input", "7.5"),
                           (".text-spread input", "10"), (".text-seed input", "3")):
            before, rms = _sum(pg), _rms(pg)
            pg.locator(css).fill(value)
            pg.locator(css).press("Enter")
            _wait_for_new_run(pg, before, rms)
        pg.wait_for_function("() => location.search.includes('seed=3')")
        url, shown, psi = pg.url, _metrics(pg), _sum(pg)
        for part in ("controller=cascade", "reference=constant", "ref.psi=0.3",
                     "kp_e=10.5,7.5", "spread=10", "seed=3"):
            assert part in url, (part, url)
    finally:
        ctx.close()
    ctx, pg = _open(browser, server, 1500, 1250)
    try:
        pg.goto(url, timeout=120_000)
        pg.wait_for_function(f"() => {_CURVES} && {_CURVES}.data.psi.length > 0")
        pg.locator("tr[data-metric] td[data-value]").first.wait_for()
        assert pg.locator(".select-reference select").input_value() == "constant"
        assert pg.locator(".text-kp_e-1 input").input_value() == "7.5"
        assert pg.locator(".text-ref-psi input").input_value() == "0.3"
        np.testing.assert_equal(_metrics(pg), shown)  # NaN (never settled) equals NaN
        assert _sum(pg) == psi
        assert pg.url == url
    finally:
        ctx.close()


@pytest.mark.slow
def test_estimator_delay_disturbance_and_initial_state_reach_the_exported_config(page, tmp_path):
    """The rate estimator, the input delay, a disturbance torque and an initial angle set
    in their cards are in the config the page exports (read back by the loader)."""
    page.get_by_text("Sensors and rate estimator").click()
    before, rms = _sum(page), _rms(page)
    page.locator(".select-estimator select").select_option(label="kalman (steady-state, per axis)")
    _wait_for_new_run(page, before, rms)
    page.get_by_text("Delay and disturbance").click()
    page.get_by_text("Initial state").click()
    for css, value in ((".text-est-accel_std input", "2.5"), (".text-delay input", "5"),
                       (".text-dist-torque_psi input", "0.01"), (".text-init-psi input", "0.2")):
        before, rms = _sum(page), _rms(page)
        page.locator(css).fill(value)
        page.locator(css).press("Enter")
        _wait_for_new_run(page, before, rms)
    with page.expect_download(timeout=60_000) as info:
        page.locator(".download-config").get_by_role("button").click()
    config = tmp_path / "page.toml"
    info.value.save_as(config)
    cfg = load_config(config)
    o = cfg.options
    assert (o.estimator, o.estimator_accel_std, o.delay_steps) == ("kalman", 2.5, 5)
    assert (o.torque_psi, o.torque_phi, o.torque_std) == (0.01, 0.0, 0.0)
    assert cfg.initial_state == (0.2, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert page.get_by_text("no estimator yet").count() == 0


@pytest.mark.slow
def test_a_gain_spanning_decades_has_a_log_scaled_slider(page):
    """K_P^m yaw (paper 2.205 in [0.05, 60]) sits where a log scale puts it, near the
    middle, not at the far left; after a drag the handle and the box still agree."""
    spec = GAIN_TABLE["kp_m"]

    def handle_at() -> float:  # the handle's centre, as a fraction of the track
        base = page.locator(".slider-kp_m-1 .noUi-base").bounding_box()
        handle = page.locator(".slider-kp_m-1 .noUi-handle").bounding_box()
        return (handle["x"] + handle["width"] / 2 - base["x"]) / base["width"]

    def on_log_scale(value: float) -> float:
        return math.log(value / spec.lo) / math.log(spec.hi / spec.lo)

    box = page.locator(".text-kp_m-1 input")
    assert float(box.input_value()) == 2.205
    assert handle_at() == pytest.approx(on_log_scale(2.205), abs=0.02)
    assert 0.4 < handle_at() < 0.65
    _drag(page, ".slider-kp_m-1", 40)
    value = float(box.input_value())
    assert value > 2.205 and handle_at() == pytest.approx(on_log_scale(value), abs=0.02)


_CLOSED_LOOP = ".poles-pane table[data-which='closed loop']"


@pytest.mark.slow
def test_the_closed_loop_poles_move_with_a_gain_and_a_saturated_run_is_warned(page):
    """In the browser: a dragged gain changes the closed-loop table; K_P^m = 60 typed on
    both axes (a limit cycle at the voltage limits) shows the warning banner and the
    voltage plot's title; the paper's gains typed back clear both."""
    page.locator(_CLOSED_LOOP).wait_for()
    poles = page.locator(_CLOSED_LOOP).inner_text()
    assert page.locator(".loop-verdict").get_attribute("data-stable") == "true"
    assert not page.locator(".run-warnings").is_visible()  # the paper's run: nothing to say
    page.locator(".locus-toggle input").check()
    pole_map = page.locator(".pole-map img")
    pole_map.wait_for(timeout=60_000)
    picture = pole_map.get_attribute("src")
    _drag(page, ".slider-kp_m-0", 20)
    deadline = time.monotonic() + 60  # the panes live in shadow roots: poll the locator
    while page.locator(_CLOSED_LOOP).inner_text() == poles and time.monotonic() < deadline:
        time.sleep(0.1)
    assert page.locator(_CLOSED_LOOP).inner_text() != poles
    deadline = time.monotonic() + 60  # the locus is drawn after the table, in a worker
    while pole_map.get_attribute("src") == picture and time.monotonic() < deadline:
        time.sleep(0.1)
    assert pole_map.get_attribute("src") != picture  # the locus of K_P^m pitch, drawn
    for axis in (0, 1):
        field = page.locator(f".text-kp_m-{axis} input")
        field.fill("60")
        field.press("Enter")
    banner = page.locator(".run-warnings")
    banner.wait_for(state="visible", timeout=60_000)
    saturation = page.locator(".run-warnings [data-kind='saturation']").first
    saturation.wait_for(timeout=60_000)
    assert "u_m is saturated" in saturation.inner_text()
    titles = page.evaluate("() => [...Bokeh.documents[0]._all_models.values()]"
                           ".filter(m => m.type === 'Title').map(m => m.text)")  # fmt: skip
    assert any(t.startswith("voltages [V]") and "saturated" in t for t in titles), titles
    page.screenshot(path=IMAGES / "app-warning.png", full_page=False)
    for axis, value in ((0, "13.2"), (1, "2.205")):
        field = page.locator(f".text-kp_m-{axis} input")
        field.fill(value)
        field.press("Enter")
    banner.wait_for(state="hidden", timeout=60_000)


@pytest.mark.slow
def test_an_exercise_link_opens_with_its_fields_greyed_out(browser, server):
    ctx, pg = _open(browser, server + "?controller=cascade&kp_m=20,2.205&lock=controller,kp_m",
                    1280, 720)  # fmt: skip
    try:
        assert pg.locator(".text-kp_m-0 input").input_value() == "20"
        assert pg.locator(".text-kp_m-0 input").is_disabled()
        assert pg.locator(".select-controller select").is_disabled()
        assert not pg.locator(".text-kp_e-0 input").is_disabled()
        _drag(pg, ".slider-kp_e-0", 30)  # a free gain runs, and the lock stays in the address
        deadline = time.monotonic() + 30
        while "kp_e=" not in pg.url and time.monotonic() < deadline:
            time.sleep(0.1)
        assert "lock=controller,kp_m" in urllib.parse.unquote(pg.url), pg.url
    finally:
        ctx.close()


@pytest.mark.slow
def test_the_animation_plays_at_the_rate_its_label_says(page):
    """At "1× real time" the time shown advances with the wall clock, within 5 % over
    10 s (frames the browser cannot draw in time are skipped, not slowed down). The rate is
    the slope of the shown time against the wall clock over samples every 0.2 s, so that
    one reading the browser was late to update does not decide it."""
    frame = page.locator(".rig-readout [data-frame]")
    buttons = page.locator(".rig-player button")
    buttons.nth(5).click()  # play
    deadline = time.monotonic() + 30
    while int(frame.get_attribute("data-frame")) < 5 and time.monotonic() < deadline:
        time.sleep(0.05)
    wall, shown = [], []
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        before = time.monotonic()
        shown.append(float(frame.get_attribute("data-t")))
        wall.append(0.5 * (before + time.monotonic()))  # the reading's midpoint
        time.sleep(0.2)
    buttons.nth(4).click()  # pause
    rate = float(np.polyfit(wall, shown, 1)[0])
    print(f"played {shown[-1] - shown[0]:.2f} s of simulated time in "
          f"{wall[-1] - wall[0]:.2f} s ({len(wall)} readings): {rate:.3f}x")
    assert rate == pytest.approx(1.0, abs=0.05)


@pytest.mark.slow
def test_a_measured_log_uploaded_in_the_page_lies_over_the_plots(page, tmp_path):
    """A ``twinrotor run`` log (the in-process plant, 4096-count encoders, the Kalman
    filter) uploaded: its curves come into the plots and a column into the metrics."""
    from twinrotor.app.measured import read_measured
    from twinrotor.rig import SimRig
    from twinrotor.rig.runner import run
    from twinrotor.rig.settings import rig_settings

    cfg = from_dict({"simulation": {"duration": 60.0, "dt": 0.01, "substeps": 10},
                     "sensors": {"resolution_psi": 2 * math.pi / 4096,
                                 "resolution_phi": 2 * math.pi / 4096},
                     "estimator": {"kind": "kalman"},
                     "model": {"parameters": {"l_t": 0.27}}})  # fmt: skip
    run(SimRig(cfg), cfg, rig_settings({}, cfg.params), tmp_path / "rig-run")
    log = tmp_path / "rig-run" / "trajectory.csv"
    page.locator(".measured-upload input[type=file]").set_input_files(str(log))
    expected = float(np.sum(read_measured(log).curves["psi"]))
    page.wait_for_function(f"() => Math.abs({_SUM.format('measured', 'psi')} - {expected!r})"
                           " < 1e-9", timeout=30_000)  # fmt: skip
    status = page.locator(".measured-status span[data-rows]")
    assert "6001 rows" in status.inner_text()
    head = page.locator("table.metrics th.measured")
    head.wait_for(timeout=15_000)
    measured_rms = float(page.locator("tr[data-metric=e_psi_rms] td[data-value]").nth(1)
                         .get_attribute("data-value"))  # fmt: skip
    assert measured_rms == pytest.approx(read_measured(log).metrics["e_psi_rms"], rel=1e-12)
    page.screenshot(path=IMAGES / "app-measured.png", full_page=True)
    page.locator(".measured-remove button").click()
    head.wait_for(state="detached", timeout=15_000)
