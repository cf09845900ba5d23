"""The page's inputs: one slider with a typed field per number, built from the designs.

A :class:`NumberField` is a slider and a text box for one value with a range. A typed
value outside the range (or not a number) is refused: the box goes back to the value in
use and the field says why, in red, right below it, until a later change has run. A
setting the design declares as an integer is an integer field (the config loader refuses
4.0 for it). A staged design's settings (cascade-robust's sub-tables) are folded, one
card per stage. :class:`Controls` assembles the fields of the
controller (from ``app.gains``), the reference, the run, the plant's error and the
sensors, and turns them into :class:`~twinrotor.app.runs.Settings`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import ClassVar

import panel as pn

from twinrotor.app.busy import SWITCH_CLASS
from twinrotor.app.gains import FLAG_LABELS, controller_fields, feedback_controllers
from twinrotor.app.runs import INDIVIDUAL_PARAMETERS, Settings

__all__ = ["Controls", "NumberField", "is_log_scaled"]

#: titles of the folded cards of a staged design's settings (cascade-robust's sub-tables)
STAGE_TITLES = {
    "observers": "Observers (advanced)",
    "outer_loop": "Outer loop (advanced)",
    "reaction": "Reaction torques (advanced)",
    "predictive": "Predictive stage (advanced)",
}

#: the rate estimators of ``[estimator] kind`` (label -> kind)
ESTIMATORS = {"exact rates (simulation only)": "exact",
              "derivative (filtered difference of the angles)": "derivative",
              "kalman (steady-state, per axis)": "kalman"}  # fmt: skip
#: (``[disturbance]`` key, label, lo, hi), N m
DISTURBANCE_FIELDS = (
    ("torque_psi", "constant torque on pitch [N m]", -0.05, 0.05),
    ("torque_phi", "constant torque on yaw [N m]", -0.05, 0.05),
    ("torque_std", "random torque std, each period [N m]", 0.0, 0.02),
)
#: (``[initial]`` key, label, lo, hi, unit)
INITIAL_FIELDS = (
    ("psi", "ψ(0) [rad]", -1.0, 1.2, "rad"), ("phi", "φ(0) [rad]", -2.8, 2.8, "rad"),
    ("dpsi", "ψ̇(0) [rad/s]", -3.0, 3.0, "rad/s"), ("dphi", "φ̇(0) [rad/s]", -3.0, 3.0, "rad/s"),
    ("omega_m", "ω_m(0) [rad/s]", -500.0, 500.0, "rad/s"),
    ("omega_t", "ω_t(0) [rad/s]", -500.0, 500.0, "rad/s"),
)  # fmt: skip

LOG_SPAN = 100.0  # hi / lo from which a slider is log-scaled
LOG_STEPS = 1000  # positions of a log-scaled slider

ERROR_STYLE = {"color": "#b00020", "font-size": "12px", "margin-top": "-6px"}


def _step(lo: float, hi: float, integer: bool) -> float:
    if integer:
        return 1.0
    return 10.0 ** math.floor(math.log10((hi - lo) / 2000.0))


def _fmt(value: float) -> str:
    return f"{value:.6g}"


def is_log_scaled(lo: float, hi: float, integer: bool = False) -> bool:
    """A range of positive values spanning two decades or more gets a log-scaled slider."""
    return not integer and lo > 0 and hi / lo >= LOG_SPAN


def _choice(value: str | None, options, default):
    """``value`` if it names one of ``options`` (as its text), else ``default``."""
    by_text = {str(o): o for o in options}
    return by_text.get(value, default) if value is not None else default


def _text(value: float | bool) -> str:
    """A number's or a check box's value as query text."""
    return str(int(value)) if isinstance(value, bool) else _fmt(value)


class NumberField:
    """A value in [lo, hi] set by a slider or typed; ``on_change()`` runs after a change."""

    def __init__(self, label: str, value: float, lo: float, hi: float, unit: str = "",
                 on_change: Callable[[], None] | None = None, integer: bool = False,
                 name: str = "") -> None:  # fmt: skip
        self.lo, self.hi, self.unit, self.integer = lo, hi, unit, integer
        self.value = int(value) if integer else float(value)
        self.default = self.value
        self._on_change = on_change
        self._reverting = False
        self.log = is_log_scaled(lo, hi, integer)
        if self.log:  # the slider moves log10 of the value
            start, end = math.log10(lo), math.log10(hi)
            step = (end - start) / LOG_STEPS
        else:
            step = _step(lo, hi, integer)
            start, end = math.floor(lo / step) * step, hi
        self.slider = pn.widgets.FloatSlider(
            label=label, start=start, end=end, step=step, value=self._position(self.value),
            show_value=False, sizing_mode="stretch_width", css_classes=[f"slider-{name}"],
        )  # fmt: skip
        self.text = pn.widgets.TextInput(value=_fmt(value), width=90, css_classes=[f"text-{name}"])
        self.message = pn.pane.HTML("", styles=ERROR_STYLE, visible=False,
                                    css_classes=[f"msg-{name}"])  # fmt: skip
        self.slider.param.watch(self._slid, "value_throttled")
        self.text.param.watch(self._typed, "value")
        self.panel = pn.Column(
            pn.Row(self.slider, self.text, sizing_mode="stretch_width"),
            self.message, sizing_mode="stretch_width", margin=(0, 0),
        )  # fmt: skip

    def _set(self, value: float) -> None:
        value = round(value) if self.integer else float(value)
        self.message.visible = False
        if value == self.value:
            return
        self.value = value
        if self._on_change is not None:
            self._on_change()

    def _position(self, value: float) -> float:
        """The slider's position for ``value``."""
        return math.log10(value) if self.log else float(value)

    def _slid(self, event) -> None:
        value = event.new
        if self.log:  # three significant digits, inside the range
            value = min(max(float(f"{10.0**value:.3g}"), self.lo), self.hi)
        self.text.value = _fmt(value)
        self._set(value)

    def _typed(self, event) -> None:
        if self._reverting:
            return
        try:
            value = float(event.new)
        except ValueError:
            self._refuse(f"refused: {event.new!r} is not a number; kept {_fmt(self.value)}")
            return
        if not (self.lo <= value <= self.hi) or (self.integer and value != int(value)):
            what = "an integer in" if self.integer else "in"
            self._refuse(f"refused: {event.new} is not {what} [{_fmt(self.lo)}, "
                         f"{_fmt(self.hi)}] {self.unit}".rstrip()
                         + f"; kept {_fmt(self.value)}")  # fmt: skip
            return
        self.slider.value = self._position(value)
        self._set(value)

    def _refuse(self, text: str) -> None:
        """Say why, and put the value in use back in the box (the slider never moved)."""
        self.message.object = text
        self.message.visible = True
        self._reverting = True
        try:
            self.text.value = _fmt(self.value)
        finally:
            self._reverting = False

    def clear_message(self) -> None:
        """Hide a refusal's message (once a later change has run)."""
        self.message.visible = False


class Controls:
    """Every input of the page; ``settings()`` reads them, ``on_change()`` fires on edits."""

    def __init__(self, on_change: Callable[[], None],
                 defer: Callable[[Callable[[], None]], None] | None = None,
                 initial: Mapping[str, str] | None = None) -> None:  # fmt: skip
        """``defer(fn)`` runs a rebuild of widgets (``fn``) later, after the page has
        shown that it is busy; by default at once. ``initial`` is a page address's query
        (:meth:`url_state`): the controls start with its values."""
        initial = dict(initial or {})
        # an exercise's fixed fields: query names (``lock=kp_m,controller``), greyed out
        self.locked = {name for name in initial.get("lock", "").split(",") if name}
        self._on_change = on_change
        self._defer = defer or (lambda fn: fn())
        kinds = feedback_controllers()
        self.kind = pn.widgets.Select(
            label="Controller", options=kinds, css_classes=[SWITCH_CLASS],
            value=_choice(initial.get("controller"), kinds, "cascade"),
        )  # fmt: skip
        self.kind.param.watch(lambda _: self._defer(self._rebuild_gains), "value")
        self.gains_box = pn.Column(sizing_mode="stretch_width", css_classes=["gains-box"])
        self.reset = pn.widgets.Button(label="Reset to the paper's gains", color="light")
        self.reset.on_click(lambda _: self._defer(self._rebuild_gains))
        references = list(self._REFERENCE_FIELDS)
        self.reference = pn.widgets.Select(
            label="Reference", options=references, css_classes=["select-reference"],
            value=_choice(initial.get("reference"), references, "paper"),
        )  # fmt: skip
        self.reference.param.watch(lambda _: self._defer(self._rebuild_reference), "value")
        self.reference_box = pn.Column(sizing_mode="stretch_width")
        self.duration = NumberField("Duration [s]", 60, 1, 400, "s", self._changed, True,
                                    name="duration")  # fmt: skip
        self.dt = pn.widgets.Select(
            label="Controller period [ms]", value=1.0,
            options=[0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0],
            css_classes=["select-dt"],
        )  # fmt: skip
        self.dt.param.watch(lambda _: self._changed(), "value")
        self.spread = NumberField("Global spread of the plant [%]", 0, 0, 50, "%",
                                  self._changed, name="spread")  # fmt: skip
        self.seed = NumberField("Seed", 0, 0, 9999, "", self._changed, True, name="seed")
        self.errors = {
            n: NumberField(f"{n} error [%]", 0, -50, 50, "%", self._changed, name=f"err-{n}")
            for n in INDIVIDUAL_PARAMETERS
        }
        self.noise_psi = NumberField("ψ noise std [mrad]", 0, 0, 20, "mrad", self._changed,
                                     name="noise-psi")  # fmt: skip
        self.noise_phi = NumberField("φ noise std [mrad]", 0, 0, 20, "mrad", self._changed,
                                     name="noise-phi")  # fmt: skip
        self.encoder = pn.widgets.Select(
            label="Encoder resolution [counts/rev]", value=0,
            options={"ideal": 0, "4096": 4096, "2048": 2048, "1024": 1024, "512": 512,
                     "256": 256, "128": 128},
        )  # fmt: skip
        self.encoder.param.watch(lambda _: self._changed(), "value")
        self.estimator = pn.widgets.Select(
            label="Rate estimator", options=ESTIMATORS, css_classes=["select-estimator"],
            value=_choice(initial.get("estimator"), ESTIMATORS.values(), "exact"),
        )  # fmt: skip
        self.estimator.param.watch(lambda _: self._estimator_changed(), "value")
        self.cutoff = NumberField("Derivative cutoff [Hz]", 7, 0.1, 100, "Hz", self._changed,
                                  name="est-cutoff")  # fmt: skip
        self.accel_std = NumberField("Kalman acceleration std [rad/s²]", 1, 0.01, 100,
                                     "rad/s²", self._changed, name="est-accel_std")
        self.delay = NumberField("Input delay [controller periods]", 0, 0, 200, "periods",
                                 self._changed, True, name="delay")  # fmt: skip
        self.disturbance = {
            key: NumberField(label, 0, lo, hi, "N m", self._changed, name=f"dist-{key}")
            for key, label, lo, hi in DISTURBANCE_FIELDS
        }  # fmt: skip
        self.initial_state = {
            key: NumberField(label, 0, lo, hi, unit, self._changed, name=f"init-{key}")
            for key, label, lo, hi, unit in INITIAL_FIELDS
        }  # fmt: skip
        self.gains_kind = self.kind.value
        self.gain_fields: dict[str, list[NumberField] | list[pn.widgets.Checkbox]] = {}
        self.reference_fields: dict[str, NumberField] = {}
        self._quiet = True
        self._rebuild_gains()
        self._rebuild_reference()
        self._apply(initial)
        self._show_estimator_fields()
        self.locked &= {*self._LOCKABLE_SELECTS, *self._named()}  # a typo locks nothing
        self._apply_locks()
        self._quiet = False

    def _changed(self) -> None:
        if not self._quiet:
            self._on_change()

    # -- controller ---------------------------------------------------------------------
    def _rebuild_gains(self) -> None:
        self.gains_kind = self.kind.value  # the controller the gain widgets belong to
        self.gain_fields = {}
        self._flag_defaults: dict[str, list[bool]] = {}  # a check box has no default of its own
        rows: list = []
        groups: dict[str, list] = {}
        for f in controller_fields(self.kind.value):
            if f.kind in ("pair", "scalar"):
                s = f.spec
                parts = []
                for i, comp in enumerate(s.components):
                    unit = f" [{s.unit}]" if s.unit else ""
                    label = f"{s.label} {comp}{unit} · paper {_fmt(f.default[i])}"
                    label = label.replace("  ", " ")
                    parts.append(NumberField(label, f.default[i], s.lo, s.hi, s.unit,
                                             self._changed, f.integer,
                                             name=f"{f.name}-{i}"))  # fmt: skip
                self.gain_fields[f.name] = parts
                widgets = [p.panel for p in parts]
            else:
                name = FLAG_LABELS.get(f.name, f.name)
                labels = [name] if f.kind == "flag" else [f"{name} pitch", f"{name} yaw"]
                values = [f.default] if f.kind == "flag" else list(f.default)
                boxes = [pn.widgets.Checkbox(label=f"{lab} · paper {v}", value=v,
                                             css_classes=[f"check-{f.name}"])
                         for lab, v in zip(labels, values, strict=True)]  # fmt: skip
                for box in boxes:
                    box.param.watch(lambda _: self._changed(), "value")
                self.gain_fields[f.name] = boxes
                self._flag_defaults[f.name] = values
                widgets = boxes
            if f.group:
                groups.setdefault(f.group, []).extend(widgets)
            else:
                rows += widgets
        rows += [pn.Card(*widgets, title=STAGE_TITLES.get(stage, stage), collapsed=True,
                         sizing_mode="stretch_width", margin=(4, 0),
                         css_classes=[f"stage-{stage}"])
                 for stage, widgets in groups.items()]  # fmt: skip
        self.gains_box.objects = rows
        self._apply_locks()
        self._changed()

    def clear_messages(self) -> None:
        """Hide every refusal message (a later change has run)."""
        for f in self.number_fields():
            f.clear_message()

    def number_fields(self) -> list[NumberField]:
        fields = [self.duration, self.spread, self.seed, *self.errors.values(),
                  self.noise_psi, self.noise_phi, *self.reference_fields.values(),
                  self.cutoff, self.accel_std, self.delay, *self.disturbance.values(),
                  *self.initial_state.values()]
        for widgets in self.gain_fields.values():
            fields += [w for w in widgets if isinstance(w, NumberField)]
        return fields

    def gains(self) -> dict[str, object]:
        out: dict[str, object] = {}
        for f in controller_fields(self.gains_kind):
            widgets = self.gain_fields[f.name]
            values = [w.value for w in widgets]
            out[f.name] = values[0] if f.kind in ("flag", "scalar") else values
        return out

    # -- reference ----------------------------------------------------------------------
    _REFERENCE_FIELDS: ClassVar[dict[str, list[tuple]]] = {
        "paper": [],
        "constant": [("psi", "ψ*", 0.4, -1.0, 1.2, "rad"), ("phi", "φ*", 0.5, -2.8, 2.8, "rad")],
        "step": [
            ("psi_start", "ψ start", 0.0, -1.0, 1.2, "rad"),
            ("psi_end", "ψ end", 0.4, -1.0, 1.2, "rad"),
            ("psi_time", "ψ step time", 1.0, 0.0, 400.0, "s"),
            ("phi_start", "φ start", 0.0, -2.8, 2.8, "rad"),
            ("phi_end", "φ end", 0.5, -2.8, 2.8, "rad"),
            ("phi_time", "φ step time", 5.0, 0.0, 400.0, "s"),
            ("rise", "rise time (both)", 1.0, 0.01, 20.0, "s"),
        ],
        "multisine": [
            ("psi_offset", "ψ offset", 0.4, -1.0, 1.2, "rad"),
            ("psi_amp", "ψ amplitude", 0.2, 0.0, 1.0, "rad"),
            ("psi_freq", "ψ frequency", 0.2, 0.0, 5.0, "rad/s"),
            ("phi_offset", "φ offset", 0.0, -2.8, 2.8, "rad"),
            ("phi_amp", "φ amplitude", 0.5, 0.0, 2.5, "rad"),
            ("phi_freq", "φ frequency", 0.1, 0.0, 5.0, "rad/s"),
        ],
    }

    def _rebuild_reference(self) -> None:
        self.reference_kind = self.reference.value  # the kind the fields belong to
        self.reference_fields = {
            key: NumberField(f"{label} [{unit}]", v, lo, hi, unit, self._changed,
                             name=f"ref-{key}")
            for key, label, v, lo, hi, unit in self._REFERENCE_FIELDS[self.reference.value]
        }  # fmt: skip
        self.reference_box.objects = [f.panel for f in self.reference_fields.values()]
        self._apply_locks()
        self._changed()

    def reference_args(self) -> dict[str, object]:
        v = {k: f.value for k, f in self.reference_fields.items()}
        kind = self.reference_kind
        if kind == "step":
            rise = v.pop("rise")
            return v | {"psi_rise": rise, "phi_rise": rise}
        if kind == "multisine":
            return {
                "psi_offset": v["psi_offset"], "phi_offset": v["phi_offset"],
                "psi_sines": [[v["psi_amp"], v["psi_freq"]]] if v["psi_amp"] else [],
                "phi_sines": [[v["phi_amp"], v["phi_freq"]]] if v["phi_amp"] else [],
            }  # fmt: skip
        return v

    # -- the page's address -------------------------------------------------------------
    def _named(self) -> dict[str, list]:
        """Every number and check box by its query name: a gain's config key, ``ref.`` and
        ``err.`` before a reference's key and a plant error's parameter."""
        named: dict[str, list] = {
            "duration": [self.duration], "spread": [self.spread], "seed": [self.seed],
            "noise_psi": [self.noise_psi], "noise_phi": [self.noise_phi],
        }  # fmt: skip
        named |= {f"err.{n}": [f] for n, f in self.errors.items()}
        named |= {f"ref.{k}": [f] for k, f in self.reference_fields.items()}
        named |= {"est.cutoff": [self.cutoff], "est.accel_std": [self.accel_std],
                  "delay": [self.delay]}  # fmt: skip
        named |= {f"dist.{k}": [f] for k, f in self.disturbance.items()}
        named |= {f"init.{k}": [f] for k, f in self.initial_state.items()}
        return named | self.gain_fields

    def url_state(self) -> dict[str, str]:
        """The controls as a page address's query: the controller, and every setting that
        differs from its default (a pair as ``pitch,yaw``, a check box as 1 or 0)."""
        state = {"controller": self.gains_kind}
        if self.reference_kind != "paper":
            state["reference"] = self.reference_kind
        if self.dt.value != 1.0:
            state["dt"] = _fmt(self.dt.value)
        if self.encoder.value:
            state["encoder"] = str(self.encoder.value)
        if self.estimator.value != "exact":
            state["estimator"] = self.estimator.value
        for key, widgets in self._named().items():
            now = [_text(w.value) for w in widgets]
            defaults = self._flag_defaults.get(key) or [w.default for w in widgets]
            if now != [_text(v) for v in defaults]:
                state[key] = ",".join(now)
        if self.locked:
            state["lock"] = ",".join(sorted(self.locked))
        return state

    _LOCKABLE_SELECTS = ("controller", "reference", "dt", "encoder", "estimator")

    def _apply_locks(self) -> None:
        """Grey out the locked fields (``lock`` of the query): a lecturer's exercise link
        fixes them, the student changes the rest."""
        selects = {"controller": self.kind, "reference": self.reference, "dt": self.dt,
                   "encoder": self.encoder, "estimator": self.estimator}  # fmt: skip
        for name, select in selects.items():
            select.disabled = name in self.locked
        for key, widgets in self._named().items():
            for w in widgets:
                if isinstance(w, NumberField):
                    w.slider.disabled = w.text.disabled = key in self.locked
                else:
                    w.disabled = key in self.locked
        # the reset would put locked gains back to the paper's
        self.reset.disabled = "controller" in self.locked or any(
            key in self.locked for key in self.gain_fields)

    def _apply(self, query: Mapping[str, str]) -> None:
        """Set the controls from a query (:meth:`url_state`); a number goes through its
        box, so a value out of range is refused there with its message."""
        self.dt.value = float(_choice(query.get("dt"), [_fmt(v) for v in self.dt.options], "1"))
        self.encoder.value = _choice(query.get("encoder"), self.encoder.options.values(), 0)
        for key, widgets in self._named().items():
            parts = query.get(key, "").split(",")
            if key not in query or len(parts) != len(widgets):
                continue
            for w, part in zip(widgets, parts, strict=True):
                if isinstance(w, NumberField):
                    w.text.value = part
                else:
                    w.value = part == "1"

    # -- rate estimator -----------------------------------------------------------------
    def _estimator_changed(self) -> None:
        self._show_estimator_fields()
        self._changed()

    def _show_estimator_fields(self) -> None:
        self.cutoff.panel.visible = self.estimator.value == "derivative"
        self.accel_std.panel.visible = self.estimator.value == "kalman"

    def estimator_args(self) -> dict[str, float]:
        """The ``[estimator]`` settings of the kind chosen (none for the exact rates)."""
        if self.estimator.value == "derivative":
            return {"cutoff": self.cutoff.value}
        if self.estimator.value == "kalman":
            return {"accel_std": self.accel_std.value}
        return {}

    # -- all ----------------------------------------------------------------------------
    def settings(self) -> Settings:
        errors = {n: f.value / 100.0 for n, f in self.errors.items() if f.value}
        return Settings(
            controller=self.gains_kind, gains=self.gains(),
            reference=self.reference_kind, reference_args=self.reference_args(),
            duration=float(self.duration.value), dt=self.dt.value / 1000.0,
            spread=self.spread.value / 100.0, seed=int(self.seed.value), errors=errors,
            noise_psi=self.noise_psi.value / 1000.0, noise_phi=self.noise_phi.value / 1000.0,
            encoder_counts=int(self.encoder.value), estimator=self.estimator.value,
            estimator_args=self.estimator_args(), delay_periods=int(self.delay.value),
            disturbance={k: f.value for k, f in self.disturbance.items() if f.value},
            initial={k: f.value for k, f in self.initial_state.items() if f.value},
        )  # fmt: skip

    def panel(self) -> pn.Column:
        card = dict(sizing_mode="stretch_width", margin=(4, 0))
        return pn.Column(
            pn.Card(self.kind, self.gains_box, self.reset, title="Controller", **card),
            pn.Card(self.reference, self.reference_box, title="Reference", **card),
            pn.Card(self.duration.panel, self.dt, title="Run", **card),
            pn.Card(self.spread.panel, self.seed.panel,
                    *[f.panel for f in self.errors.values()],
                    title="Plant vs the controller's model", collapsed=True, **card),
            pn.Card(self.noise_psi.panel, self.noise_phi.panel, self.encoder, self.estimator,
                    self.cutoff.panel, self.accel_std.panel,
                    title="Sensors and rate estimator", collapsed=True, **card),
            pn.Card(self.delay.panel, *[f.panel for f in self.disturbance.values()],
                    title="Delay and disturbance", collapsed=True, **card),
            pn.Card(*[f.panel for f in self.initial_state.values()],
                    title="Initial state", collapsed=True, **card),
            sizing_mode="stretch_width",
        )  # fmt: skip
