"""The page: controls on the left; rig, metrics, poles, plots and export on the right.

Every input change reruns the whole compiled simulation (``runs.run``). Widget callbacks
may run outside the Bokeh document's lock, so every change of a Bokeh model (plots, rig)
happens in a next-tick callback of the session (``_soon``), which holds it; changes that
arrive while one is pending are merged into it. Every run shows a busy sign first (in
the window's corner, with the expected time once the last run's speed says it is longer
than :data:`PROGRESS_AFTER`; on a controller switch the browser shows it by itself,
``busy``): the sign is sent to the browser, then the run starts in a
worker thread shared by the server's sessions (:data:`RUNS`; the compiled loop releases
the GIL, so one session's run does not wait for another's), its result comes back to the
session in a next-tick callback, and the sign goes when the newest run has ended. A run
that ends can still be bad: its warnings (``run_checks``:
saturation, a limit cycle, an unstable linearized loop) show above the plots and in the
titles of the plots concerned. A run that fails (a diverging state,
a controller error, a config the library refuses) leaves the last good run on screen and
shows the simulator's message above the plots, naming the controller of the run shown;
a label above the rig always names it (it changes only when a run succeeds). A successful
run also clears the message of a value refused before it.

A measured log (``measured``: a ``twinrotor run`` folder or a CSV, given to
``twinrotor app --log`` or uploaded in the page) is laid over the plots and gets a column
in the metrics table; it stays while the runs change.
"""

from __future__ import annotations

import html
import os
import time
import urllib.parse
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import panel as pn

from twinrotor import Parameters
from twinrotor.app import runs
from twinrotor.app.animation import RigAnimation
from twinrotor.app.busy import BusySign
from twinrotor.app.controls import Controls
from twinrotor.app.export import Export
from twinrotor.app.gains import GAIN_TABLE
from twinrotor.app.locus_view import HEIGHT_PX, WIDTH_PX, pole_map_png
from twinrotor.app.measured import MeasuredLog, read_measured
from twinrotor.app.run_checks import loop_warning
from twinrotor.app.views import MAX_PINS, TimePlots, metrics_html, poles_html, warnings_html

__all__ = ["TuningApp"]

PROGRESS_AFTER = 0.3  # s of expected wall time
CONTROLS_WIDTH = 330  # px of the controls column
REBUILD_AFTER_MS = 100  # between the busy sign and a rebuild of the controls
RUN_AFTER_MS = 20  # between the busy sign and a run
#: the busy sign stays in the window's top right corner, wherever the page is scrolled
BUSY_STYLE = {"position": "fixed", "top": "8px", "right": "16px", "z-index": "1000"}
#: the runs of every session of this server: the compiled loop releases the GIL, so two
#: sessions simulate at the same time instead of one waiting for the other
RUNS = ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2),
                          thread_name_prefix="twinrotor-app-run")  # fmt: skip

CSS = """
table.metrics, table.poles {border-collapse: collapse; font-size: 13px;}
table.metrics th, table.metrics td, table.poles th, table.poles td
  {border-bottom: 1px solid #ddd; padding: 2px 8px; text-align: right;}
table.metrics tbody th {text-align: left; font-weight: normal;}
p.note {font-size: 11px; color: #555;}
"""


class TuningApp:
    """One browser session of ``twinrotor app``."""

    def __init__(self, measured: MeasuredLog | None = None) -> None:
        self.nominal = Parameters()
        self.current: runs.AppRun | None = None
        self.measured = measured
        self.pins: list[tuple[str, runs.AppRun]] = []
        self._seconds_per_sim_second = 0.002
        self.status = pn.pane.Alert("", alert_type="danger", visible=False,
                                    css_classes=["run-error"], sizing_mode="stretch_width")
        self.warnings = pn.pane.Alert("", alert_type="warning", visible=False,
                                      css_classes=["run-warnings"], sizing_mode="stretch_width")
        self._loop_warning = None
        self._run_id = 0
        self.busy = BusySign(css_classes=["run-busy"], styles=BUSY_STYLE)
        self.shown = pn.pane.HTML("", css_classes=["plots-controller"],
                                  styles={"font-size": "14px"})
        self.timing = pn.pane.HTML("", css_classes=["run-timing"],
                                   styles={"font-size": "11px", "color": "#555"})
        self.metrics = pn.pane.HTML("", css_classes=["metrics-pane"], stylesheets=[CSS],
                                    width=330, styles={"overflow-x": "auto"})  # pins scroll
        self.poles = pn.pane.HTML("", css_classes=["poles-pane"], stylesheets=[CSS])
        self.pole_map = pn.pane.PNG(None, width=WIDTH_PX, height=HEIGHT_PX, visible=False,
                                    css_classes=["pole-map"])  # fmt: skip
        self._locus_gain: runs.LocusGain | None = None
        # off by default: 13 linearizations and a picture after each run are about a second
        # of one core, which the browser's redraw needs on a small machine
        self.locus_toggle = pn.widgets.Checkbox(
            label="pole map with the root locus of the gain moved last", value=False,
            css_classes=["locus-toggle"])  # fmt: skip
        self.locus_toggle.param.watch(lambda _: self._soon(self._toggle_locus), "value")
        self.export = Export()
        self.pin_button = pn.widgets.Button(label="Pin this run", color="primary",
                                            css_classes=["pin-run"])  # fmt: skip
        self.pin_button.on_click(lambda _: self._soon(self.pin))
        self.clear_button = pn.widgets.Button(label="Clear pins", color="light")
        self.clear_button.on_click(lambda _: self._soon(self.clear_pins))
        self.upload = pn.widgets.FileInput(accept=".csv,.parquet", multiple=False,
                                           css_classes=["measured-upload"])  # fmt: skip
        self.upload.param.watch(lambda e: self._soon(self._load_upload), "value")
        self.drop_log = pn.widgets.Button(label="Remove the log", color="light",
                                          css_classes=["measured-remove"])  # fmt: skip
        self.drop_log.on_click(lambda _: self._soon(self._drop_log))
        self.log_status = pn.pane.HTML("", css_classes=["measured-status"],
                                       styles={"font-size": "12px"})  # fmt: skip
        self._doc = pn.state.curdoc
        self._pending: set[str] = set()
        self.plots = TimePlots(self.nominal.u_max)
        self.rig = RigAnimation(self.nominal, self._frame, self._soon)
        self._location = pn.state.location if self._in_server() else None
        self.controls = Controls(self.request_run,
                                 lambda fn: self._busy_then(fn, REBUILD_AFTER_MS),
                                 initial=self._query())  # fmt: skip
        self._last_pole_point: tuple[float, float] | None = None
        self.show_measured(measured)
        self._do_run()

    def _in_server(self) -> bool:
        return self._doc is not None and self._doc.session_context is not None

    def _query(self) -> dict[str, str]:
        """The query of the address the page was opened at (empty outside a server)."""
        if not self._in_server():
            return {}
        args = pn.state.session_args or {}
        return {k: v[-1].decode(errors="replace") for k, v in args.items() if v}

    def _write_url(self) -> None:
        """Put the controls of the run shown into the address bar (a new history entry)."""
        if self._location is not None:
            query = urllib.parse.urlencode(self.controls.url_state(), safe=",")
            self._location.search = "?" + query

    def _soon(self, fn: Callable[[], None], after_ms: int = 0) -> None:
        """Run ``fn`` with the document's lock: on the next tick (or ``after_ms`` later) in a
        server session (once, however often it is asked for before then), at once elsewhere
        (Jupyter, tests)."""
        doc = self._doc
        if doc is None or doc.session_context is None:
            fn()
            return
        key = fn.__qualname__
        if key in self._pending:
            return
        self._pending.add(key)

        def tick() -> None:
            self._pending.discard(key)
            fn()

        if after_ms:
            doc.add_timeout_callback(tick, after_ms)
        else:
            doc.add_next_tick_callback(tick)

    # -- runs ---------------------------------------------------------------------------
    def request_run(self) -> None:
        self._soon(self._start_run)

    def _start_run(self) -> None:
        """Show the busy sign, then run a moment later (so the sign reaches the browser
        before the run blocks the server)."""
        self._busy_then(self._do_run, RUN_AFTER_MS)

    def _busy_then(self, fn: Callable[[], None], after_ms: int = 0) -> None:
        """Show the busy sign, then run ``fn`` on the next tick (or ``after_ms`` later): a run,
        or a rebuild of the controls (a controller switch makes dozens of widgets, whose
        drawing holds up the browser: the pause lets it draw the sign first)."""
        c = self.controls
        duration, dt = float(c.duration.value), c.dt.value
        expected = self._seconds_per_sim_second * duration
        about = f" (about {expected:.1f} s)" if expected > PROGRESS_AFTER else ""
        self.busy.text = f"simulating {duration:g} s of {c.kind.value} at dt = {dt:g} ms{about} …"
        self.busy.busy = True
        self._soon(fn, after_ms)

    def _do_run(self) -> None:
        """Run the current settings in a worker thread (``RUNS``), in a server session; at
        once elsewhere. Only the newest run requested is shown; the busy sign goes then."""
        settings = self.controls.settings()
        self._run_id += 1
        run_id = self._run_id
        if not self._in_server():
            self._finish(run_id, settings, self._compute(settings))
            return
        doc = self._doc

        def done(future: Future) -> None:  # in the worker: hand the result to the session
            doc.add_next_tick_callback(lambda: self._finish(run_id, settings, future.result()))

        RUNS.submit(self._compute, settings).add_done_callback(done)

    @staticmethod
    def _compute(settings: runs.Settings) -> tuple[runs.AppRun | BaseException, float]:
        """(the run or the exception that stopped it, wall time): no widget is touched."""
        start = time.perf_counter()
        try:
            outcome: runs.AppRun | BaseException = runs.run(settings)
        except Exception as exc:
            outcome = exc
        return outcome, time.perf_counter() - start

    def _finish(self, run_id: int, settings: runs.Settings,
                computed: tuple[runs.AppRun | BaseException, float]) -> None:  # fmt: skip
        if run_id != self._run_id:  # a newer run is under way: it will be shown instead
            return
        try:
            self._show_run(settings, *computed)
        finally:
            self.busy.busy = False

    def _show_run(self, settings: runs.Settings, run: runs.AppRun | BaseException,
                  wall: float) -> None:  # fmt: skip
        if isinstance(run, BaseException):
            self._fail(run)
            return
        self._seconds_per_sim_second = max(wall, 1e-3) / settings.duration
        old = None if self.current is None else self.current.settings
        self._locus_gain = runs.locus_gain(settings, old, self._locus_gain)
        self.current = run
        self.status.visible = False
        self.controls.clear_messages()
        self._write_url()
        self.shown.object = (f"<span>plots and metrics: <b data-controller="
                             f"'{settings.controller}'>{settings.controller}</b></span>")
        self.plots.show(run, run.warnings)
        self.rig.show(run)
        self.export.show(run)
        self.metrics.object = metrics_html(run, self.pins, self.measured)
        self._loop_warning = None  # until the poles of this run are known
        self._show_warnings()
        self._last_pole_point = None
        self._update_poles()
        self.timing.object = (
            f"<span>last run: {settings.duration:g} s simulated in "
            f"{1000 * run.result.wall_time:.0f} ms (compiled loop), {1000 * wall:.0f} ms with "
            "the page's preparation</span>"
        )

    def _fail(self, exc: BaseException) -> None:
        kind = type(exc).__name__
        shown = "" if self.current is None else f" ({self.current.settings.controller})"
        self.status.object = (
            f"**This run failed** ({kind}): {exc}  \nThe plots show the last run that "
            f"worked{shown}; change an input to try again."
        )
        self.status.visible = True

    # -- animation time -> cursor and poles ----------------------------------------------
    def _frame(self, k: int) -> None:
        self.plots.cursor(self.rig.time())
        if self.rig.player.direction == 0:  # paused or scrubbing: poles follow
            self._update_poles()

    def _update_poles(self) -> None:
        """The poles at the animation's operating point: at once when known, else computed
        in a worker (the first time a law is linearized it is compiled: seconds)."""
        run = self.current
        if run is None:
            return
        point = runs.frame_point(run, self.rig.player.value)
        if point == self._last_pole_point:
            return
        self._last_pole_point = point
        if point in run.closed_loop or not self._in_server():
            self._show_poles(run, point)
            return
        doc = self._doc

        def show_if_current() -> None:
            if run is self.current and point == self._last_pole_point:
                self._show_poles(run, point)

        def done(_: Future) -> None:
            doc.add_next_tick_callback(show_if_current)

        RUNS.submit(runs.closed_loop_at, run, *point).add_done_callback(done)

    def _show_poles(self, run: runs.AppRun, point: tuple[float, float]) -> None:
        closed = runs.closed_loop_at(run, *point)
        plant = self._poles(run.result.config.params, *point)
        self.poles.object = poles_html(*point, closed, plant)
        self._loop_warning = None if isinstance(closed, str) else loop_warning(closed)
        self._show_warnings()
        self._update_pole_map(run, point, closed)

    def _toggle_locus(self) -> None:
        """Ticked or not: draw (or hide) the map of the poles shown; poles still being
        computed in a worker draw it themselves when they arrive (``_show_poles``)."""
        run, point = self.current, self._last_pole_point
        if run is not None and point in run.closed_loop:
            self._update_pole_map(run, point, run.closed_loop[point])

    def _locus_label(self, gain: runs.LocusGain) -> str:
        name, index = gain
        spec = GAIN_TABLE.get(name)
        label = spec.label if spec else name
        if index is None:
            return f"{label} × 0.25 … × 4"
        component = (spec.components if spec else ("pitch", "yaw"))[index]
        return f"{label} {component} × 0.25 … × 4"

    def _update_pole_map(self, run: runs.AppRun, point: tuple[float, float],
                         closed) -> None:  # fmt: skip
        """The pole map with the root locus of the gain moved last (``runs.locus_at``: 13
        linearizations) at the poles' point, computed and drawn in a worker, skipped there
        when a newer run or point has come meanwhile."""
        if not self.locus_toggle.value:
            self.pole_map.visible = False
            return
        self.pole_map.visible = True
        gain = self._locus_gain

        def current() -> bool:
            return (run is self.current and point == self._last_pole_point
                    and gain == self._locus_gain)  # fmt: skip

        def draw() -> bytes | None:
            if not current():
                return None
            locus = None if gain is None else runs.locus_at(run, *point, gain)
            label = "" if gain is None else self._locus_label(gain)
            return pole_map_png(closed, locus, label)

        if not self._in_server():
            self.pole_map.object = draw()
            return
        doc = self._doc

        def show(future: Future) -> None:
            png = future.result()
            if png is not None and current():
                self.pole_map.object = png

        RUNS.submit(draw).add_done_callback(
            lambda future: doc.add_next_tick_callback(lambda: show(future)))

    def _show_warnings(self) -> None:
        found = [] if self.current is None else list(self.current.warnings)
        if self._loop_warning is not None:
            found.append(self._loop_warning)
        self.warnings.object = warnings_html(found) if found else ""
        self.warnings.visible = bool(found)

    @staticmethod
    def _poles(params: Parameters, psi: float, phi: float):
        try:
            return runs.poles_at(params, psi, phi)
        except (ValueError, ImportError) as exc:  # TrimError is a ValueError
            return str(exc)

    # -- pins ---------------------------------------------------------------------------
    def pin(self) -> None:
        if self.current is None:
            return
        s = self.current.settings
        label = f"pin {len(self.pins) + 1}: {s.controller}"
        self.pins = [*self.pins, (label, self.current)][-MAX_PINS:]
        self._show_pins()

    def clear_pins(self) -> None:
        self.pins = []
        self._show_pins()

    def _show_pins(self) -> None:
        for slot in range(MAX_PINS):
            self.plots.pin(slot, self.pins[slot][1] if slot < len(self.pins) else None)
        self.metrics.object = metrics_html(self.current, self.pins, self.measured)

    # -- a measured log -------------------------------------------------------------------
    def show_measured(self, log: MeasuredLog | None) -> None:
        """Lay ``log`` over the plots and into the metrics (None: take it away)."""
        self.measured = log
        self.plots.show_measured(log)
        self.drop_log.visible = log is not None
        if log is None:
            self.log_status.object = ("<span>none: upload a <code>trajectory.csv</code> from "
                                      "<code>twinrotor run</code> or any CSV with t, psi, phi, "
                                      "…</span>")  # fmt: skip
        else:
            shown = ", ".join(log.signals)
            note = "" if log.metrics else " (no metrics: it lacks a reference or a voltage)"
            self.log_status.object = (
                f"<span data-rows='{log.rows}'><b>{html.escape(Path(log.name).name)}</b>: "
                f"{log.rows} rows, 0–{log.duration:g} s; {html.escape(shown)}{note}</span>")
        if self.current is not None:
            self.metrics.object = metrics_html(self.current, self.pins, log)

    def _drop_log(self) -> None:
        self.show_measured(None)

    def _load_upload(self) -> None:
        content, name = self.upload.value, self.upload.filename or "uploaded log"
        if not content:
            return
        settings = {} if self.current is None else self._metric_settings(self.current)
        try:
            log = read_measured(content, name, **settings)
        except ValueError as exc:
            kept = "" if self.measured is None else " (the log shown is unchanged)"
            self.log_status.object = (f"<span class='measured-error'>{html.escape(str(exc))}"
                                      f"{kept}</span>")  # fmt: skip
            return
        self.show_measured(log)

    @staticmethod
    def _metric_settings(run: runs.AppRun) -> dict[str, float]:
        cfg = run.result.config
        return {"settle_time": cfg.options.settle_time, "band": cfg.options.band,
                "u_max": cfg.params.u_max}

    # -- layout -------------------------------------------------------------------------
    def _top_row(self) -> pn.Row:
        """The rig, then metrics and poles side by side; the poles go under the metrics when
        the window is too narrow for both."""
        metrics = pn.Column("### Metrics", self.metrics,
                            pn.Row(self.pin_button, self.clear_button), width=340)
        poles = pn.Column("### Poles of the linearized loop", self.poles, self.locus_toggle,
                          self.pole_map, width=380)  # fmt: skip
        tables = pn.FlexBox(metrics, poles, flex_wrap="wrap", sizing_mode="stretch_width")
        return pn.Row(self.rig.panel(), tables, sizing_mode="stretch_width")

    def panel(self) -> pn.viewable.Viewable:
        header = pn.pane.HTML(
            "<h2 style='margin:4px 0'>twinrotor: tune the TRMS cascade</h2>"
            "<span style='font-size:12px'>Every change reruns the nonlinear simulation. "
            "Slider labels give units and the paper's value; type a value in the box to set "
            "it exactly.</span>"
        )
        right = pn.Column(
            self.busy,
            self.shown,
            self._top_row(),
            self.status,
            self.warnings,
            *[pn.pane.Bokeh(f, sizing_mode="stretch_width") for f in self.plots.figures],
            self.timing,
            pn.Column("### Measured log", pn.Row(self.upload, self.drop_log), self.log_status),
            self.export.panel(),
            sizing_mode="stretch_width",
        )
        left = pn.Column(self.controls.panel(), width=CONTROLS_WIDTH)
        return pn.Column(header, pn.Row(left, right, sizing_mode="stretch_width"),
                         sizing_mode="stretch_width")
