"""The time plots (Bokeh), the metrics table, the poles tables and the warnings of the page.

The five plots share one ColumnDataSource (``name="curves"``) holding the decimated
curves of the current run, and one x range; a vertical line follows the animation's
time. Pinned runs live in sources ``pin0`` ... (up to :data:`MAX_PINS`), drawn dashed; a
measured log (``measured``) in the source ``measured``, drawn in its own colours.
"""

from __future__ import annotations

import html
from collections.abc import Sequence

import numpy as np
from bokeh.models import BoxAnnotation, ColumnDataSource, Range1d, Span
from bokeh.plotting import figure

from twinrotor.app.measured import MEASURED, MeasuredLog
from twinrotor.app.run_checks import RunWarning
from twinrotor.app.runs import CURVES, METRIC_ROWS, AppRun
from twinrotor.closed_loop import ClosedLoopPoles

__all__ = ["MAX_PINS", "TimePlots", "metrics_html", "poles_html", "warnings_html"]

MAX_PINS = 5
PIN_COLORS = ("#7f7f7f", "#9467bd", "#8c564b", "#e377c2", "#bcbd22")
PINNED = ("psi", "phi", "e_psi", "e_phi")
BLUE, RED = "#1f77b4", "#d62728"
#: the measured log's colour for each colour of the run's lines
MEASURED_COLORS = {BLUE: "#2ca02c", RED: "#17becf"}


def _empty(names) -> dict[str, list]:
    data: dict[str, list] = {}
    for n in names:
        data[n], data["t_" + n] = [], []
    return data


class TimePlots:
    """ψ, φ against references; the errors; the voltages in their band; rotor speeds."""

    def __init__(self, u_max: float) -> None:
        self.source = ColumnDataSource(_empty(CURVES), name="curves")
        self.pins = [ColumnDataSource(_empty(PINNED), name=f"pin{i}") for i in range(MAX_PINS)]
        self.measured = ColumnDataSource(_empty(MEASURED), name="measured")
        self.measured_lines: list = []  # its renderers and legend items, shown with a log
        self.x_range = Range1d(0.0, 60.0)
        self.cursors: list[Span] = []
        spec = (
            ("ψ pitch [rad]", (("psi", BLUE, "ψ"), ("psi_ref", "black", "ψ*"))),
            ("φ yaw [rad]", (("phi", RED, "φ"), ("phi_ref", "black", "φ*"))),
            ("errors q* − q [rad]", (("e_psi", BLUE, "e_ψ"), ("e_phi", RED, "e_φ"))),
            ("voltages [V]", (("u_m", BLUE, "u_m"), ("u_t", RED, "u_t"))),
            ("rotor speeds [rad/s]", (("omega_m", BLUE, "ω_m"), ("omega_t", RED, "ω_t"))),
        )
        self.figures = []
        self.titles = [title for title, _ in spec]
        self.columns = {title: [col for col, _, _ in lines] for title, lines in spec}
        for title, lines in spec:
            fig = figure(
                height=190, sizing_mode="stretch_width", x_range=self.x_range, title=title,
                tools="xpan,xwheel_zoom,box_zoom,reset,save", toolbar_location="right",
                output_backend="canvas",
            )  # fmt: skip
            for col, color, label in lines:
                dash = "dashed" if col.endswith("_ref") else "solid"
                fig.line(f"t_{col}", col, source=self.source, color=color, line_width=1.5,
                         line_dash=dash, legend_label=label)  # fmt: skip
                if col in PINNED:
                    for i, pin in enumerate(self.pins):
                        fig.line(f"t_{col}", col, source=pin, color=PIN_COLORS[i],
                                 line_dash="dotdash", line_width=1.2)
                if col in MEASURED:
                    line = fig.line(f"t_{col}", col, source=self.measured, line_width=1.5,
                                    color=MEASURED_COLORS[color], legend_label=f"{label} measured",
                                    visible=False)  # fmt: skip
                    self.measured_lines += [line, *[item for item in fig.legend.items
                                                    if line in item.renderers]]
            if title.startswith("voltages"):
                fig.add_layout(BoxAnnotation(bottom=-u_max, top=u_max, fill_color="green",
                                             fill_alpha=0.07))  # fmt: skip
                for level in (-u_max, u_max):
                    fig.add_layout(Span(location=level, dimension="width", line_color="green",
                                        line_dash="dashed", line_width=1))  # fmt: skip
            cursor = Span(location=0.0, dimension="height", line_color="orange", line_width=2,
                          name=f"cursor{len(self.cursors)}")  # fmt: skip
            fig.add_layout(cursor)
            self.cursors.append(cursor)
            fig.legend.location = "top_right"
            fig.legend.orientation = "horizontal"
            fig.legend.label_text_font_size = "9pt"
            fig.legend.click_policy = "hide"
            fig.legend.background_fill_alpha = 0.6
            fig.xaxis.axis_label = "t [s]" if title.startswith("rotor") else None
            self.figures.append(fig)
        self.show_measured(None)

    def show(self, run: AppRun, found: Sequence[RunWarning] = ()) -> None:
        self.source.data = {k: np.asarray(v) for k, v in run.curves.items()}
        self.x_range.start, self.x_range.end = 0.0, run.result.config.duration
        self.mark(found)

    def mark(self, found: Sequence[RunWarning]) -> None:
        """Each plot's title, with a warning about its signals appended."""
        for fig, title in zip(self.figures, self.titles, strict=True):
            notes = [w.text for w in found
                     if any(w.signal in (col, "e_" + col) for col in self.columns[title])]
            fig.title.text = title + "".join(f"   ⚠ {n}" for n in notes)
            fig.title.text_color = "#b35900" if notes else "#444444"

    def pin(self, slot: int, run: AppRun | None) -> None:
        if run is None:
            self.pins[slot].data = _empty(PINNED)
            return
        self.pins[slot].data = {k: v for k, v in run.curves.items()
                                if k in PINNED or k[2:] in PINNED}  # fmt: skip

    def show_measured(self, log: MeasuredLog | None) -> None:
        """Lay ``log`` over the plots (None: take it away). A signal it lacks stays empty."""
        for shown in self.measured_lines:
            shown.visible = log is not None
        if log is None:
            self.measured.data = _empty(MEASURED)
            return
        n = len(next(iter(log.curves.values())))
        nothing = np.full(n, np.nan)
        data = {}
        for name in MEASURED:
            data[name] = log.curves.get(name, nothing)
            data["t_" + name] = log.curves.get("t_" + name, nothing)
        self.measured.data = data

    def cursor(self, t: float) -> None:
        for span in self.cursors:
            span.location = t


def _cell(value: float, scale: float) -> str:
    shown = "—" if not np.isfinite(value) else f"{value * scale:.4g}"
    return f'<td data-value="{value!r}">{shown}</td>'


def metrics_html(run: AppRun | None, pins: list[tuple[str, AppRun]],
                 measured: MeasuredLog | None = None) -> str:  # fmt: skip
    """The metrics table: this run, the measured log (when it holds what they need), then
    the pinned runs; raw values in ``data-value``."""
    if run is None:
        return "<p>no run yet</p>"
    settle = run.result.config.options.settle_time
    logged = measured.metrics if measured is not None else None
    head = ('<th class="measured" style="color:#2ca02c">measured</th>' if logged else "") + "".join(
        f'<th style="color:{PIN_COLORS[i]}">{html.escape(label)}</th>'
        for i, (label, _) in enumerate(pins)
    )
    rows = []
    for key, label, unit, scale in METRIC_ROWS:
        cells = _cell(run.metrics[key], scale) + (_cell(logged[key], scale) if logged else "")
        cells += "".join(_cell(p.metrics[key], scale) for _, p in pins)
        rows.append(f'<tr data-metric="{key}"><th>{html.escape(label)}</th>'
                    f"<td>{html.escape(unit)}</td>{cells}</tr>")  # fmt: skip
    return (
        '<table class="metrics"><thead><tr><th>metric</th><th>unit</th><th>this run</th>'
        f"{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
        f"<p class='note'>settled: t ≥ {settle:g} s; settling time: last entry into "
        f"|e| ≤ {run.result.config.options.band:g} rad; energy ∫u² dt</p>"
    )


def _pole_rows(poles: np.ndarray) -> str:
    rows = []
    for s in poles:
        wn = abs(s)
        zeta = -s.real / wn if wn > 0 else float("nan")
        imag = f"{s.imag:+.4f}j" if s.imag else ""
        rows.append(f"<tr><td>{s.real:+.4f}{imag}</td><td>{wn:.4f}</td><td>{zeta:.3f}</td></tr>")
    return "".join(rows)


def _pole_table(title: str, which: str, poles: np.ndarray) -> str:
    return (f'<table class="poles" data-which="{which}"><thead><tr><th>{title}: pole'
            "</th><th>ω_n</th><th>ζ</th></tr></thead>"
            f"<tbody>{_pole_rows(poles)}</tbody></table>")  # fmt: skip


def poles_html(psi: float, phi: float, closed: ClosedLoopPoles | str,
               plant: np.ndarray | str) -> str:  # fmt: skip
    """The closed-loop poles of the sampled loop at the trim (psi, phi) (they move with the
    gains), then the plant's open-loop poles. A string instead of poles is the message of
    the trim or the linearization that could not be made."""
    out = [f"<p>at the trim ψ* = {psi:+.3f} rad, φ* = {phi:+.3f} rad (the reference at the "
           "animation's time), in 1/s</p>"]  # fmt: skip
    if isinstance(closed, str):
        out.append(f"<p><b>closed loop</b>: {html.escape(closed)}</p>")
    else:
        verdict = ("stable" if closed.stable else
                   f"<b class='unstable'>unstable</b> (|z| = {closed.spectral_radius:.4f})")
        out.append(f'<p class="loop-verdict" data-stable="{str(closed.stable).lower()}">'
                   f"closed loop, sampled every {1000 * closed.dt:g} ms: {verdict}; "
                   "s = ln(z)/dt, the state measured exactly</p>")  # fmt: skip
        out.append(_pole_table("closed loop", "closed loop", closed.s))
        if closed.deadbeat:
            out.append(f"<p class='note'>and {closed.deadbeat} deadbeat modes of the "
                       "controller's memories (z = 0)</p>")  # fmt: skip
    if isinstance(plant, str):
        out.append(f"<p><b>plant, open loop</b>: {html.escape(plant)}</p>")
    else:
        out.append(_pole_table("plant, open loop", "plant", plant))
    return "".join(out)


def warnings_html(found: list[RunWarning]) -> str:
    """The warnings of the run shown, one line each (``data-kind`` names the check)."""
    items = "".join(f'<li data-kind="{w.kind}" data-signal="{w.signal}">{html.escape(w.text)}'
                    "</li>" for w in found)  # fmt: skip
    return f"<b>Check this run:</b><ul style='margin:2px 0'>{items}</ul>"
