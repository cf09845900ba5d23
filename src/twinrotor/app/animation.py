"""The rig, animated: side view (pitch) and top view (yaw), driven by a Player widget.

The drawing is the Gymnasium env's (``twinrotor.gym.render.rig_geometry``), here with
Bokeh glyphs. One frame every ``runs.FRAME_DT`` s of simulated time; the player's frame
moves the time cursor of the plots too (``on_frame``).

The player's clock ticks in the browser, one frame per tick; when the browser cannot draw
that fast (five plots with software rendering), it falls behind. So playback is held to
the wall clock: from the frame and the time at which play started, each drawn frame
checks where the animation should be at the speed chosen and jumps there when it lags by
more than a frame (frames are skipped, the time shown stays true).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import panel as pn
from bokeh.models import ColumnDataSource, Range1d
from bokeh.plotting import figure

from twinrotor import Parameters
from twinrotor.app.runs import FRAME_DT, AppRun
from twinrotor.gym.render import rig_geometry, rig_reach

__all__ = ["RigAnimation"]

# artist name -> (color, width) as in the env's render
_STYLE = {
    "beam": ("black", 4), "cw": ("#4d4d4d", 3), "main": ("#1f77b4", 6),
    "tail": ("#d62728", 3), "thrust": ("#ff7f0e", 2),
}  # fmt: skip
_SIDE = ("side_beam", "side_cw", "side_main", "side_tail", "side_thrust")
_TOP = ("top_beam", "top_main", "top_tail", "top_thrust")
SPEEDS = {"1× real time": 1, "2×": 2, "5×": 5, "10×": 10}


def _multi(parts: tuple[str, ...], geo: dict) -> dict[str, list]:
    data: dict[str, list] = {"xs": [], "ys": [], "color": [], "width": []}
    for name in parts:
        xs, ys = geo[name]
        color, width = _STYLE[name.split("_", 1)[1]]
        data["xs"].append(np.asarray(xs))
        data["ys"].append(np.asarray(ys))
        data["color"].append("#2ca02c" if name == "top_thrust" else color)
        data["width"].append(width)
    return data


class RigAnimation:
    """Two Bokeh views of the rig, a player (play/pause/scrub) and a readout line."""

    def __init__(self, params: Parameters, on_frame: Callable[[int], None],
                 soon: Callable[[Callable[[], None]], None]) -> None:  # fmt: skip
        self._p = params
        self._on_frame = on_frame
        self._soon = soon  # runs a Bokeh update with the document's lock
        self.run: AppRun | None = None
        reach = rig_reach(params)
        self.sources = {}
        self.figures = []
        for view, title in (("side", "side view: pitch ψ"), ("top", "top view: yaw φ")):
            fig = figure(
                width=260, height=260, title=title, toolbar_location=None, match_aspect=True,
                x_range=Range1d(-reach, reach), y_range=Range1d(-reach, reach),
            )  # fmt: skip
            fig.axis.visible = False
            fig.grid.visible = False
            ref = ColumnDataSource({"x": [], "y": []}, name=f"rig_{view}_ref")
            parts = ColumnDataSource({"xs": [], "ys": [], "color": [], "width": []},
                                     name=f"rig_{view}")  # fmt: skip
            fig.line("x", "y", source=ref, color="#999999", line_dash="dashed", line_width=2)
            fig.multi_line("xs", "ys", source=parts, line_color="color", line_width="width")
            fig.scatter([0.0], [0.0], size=6, color="black")
            self.sources[view], self.sources[view + "_ref"] = parts, ref
            self.figures.append(fig)
        self.player = pn.widgets.Player(
            label="frame", start=0, end=1, value=0, interval=int(FRAME_DT * 1000),
            loop_policy="once", show_loop_controls=False, width=400,
            css_classes=["rig-player"],
        )  # fmt: skip
        self.speed = pn.widgets.Select(label="speed", options=SPEEDS, value=1, width=120)
        self.speed.param.watch(lambda e: setattr(self.player, "step", e.new), "value")
        self.readout = pn.pane.HTML("", css_classes=["rig-readout"], width=540,
                                    styles={"font-family": "monospace", "font-size": "12px"})
        self.player.param.watch(lambda _: self._soon(self.draw_current), "value")
        self._anchor: tuple[float, int] | None = None  # (wall time, frame) of the start
        self.player.param.watch(lambda _: self._reanchor(), "direction")
        self.speed.param.watch(lambda _: self._reanchor(), "value")

    def _reanchor(self) -> None:
        """Play, reverse, pause or a new speed: the wall clock starts again from here."""
        playing = self.player.direction != 0
        self._anchor = (time.monotonic(), self.player.value) if playing else None

    def _catch_up(self) -> None:
        """While playing, jump to the frame the wall clock says (if more than one ahead)."""
        d = self.player.direction
        if self._anchor is None or d == 0 or self.run is None:
            return
        t0, k0 = self._anchor
        due = k0 + d * int(self.speed.value * (time.monotonic() - t0) / FRAME_DT)
        due = min(max(due, 0), self.player.end)
        if d * (due - self.player.value) > 1:
            self.player.value = due  # the watcher draws it

    def show(self, run: AppRun) -> None:
        """A new run: keep the frame's time if the run is long enough, else the last frame."""
        t_old = self.time()
        self.run = run
        n = len(run.frames["t"])
        frame = min(round(t_old / FRAME_DT), n - 1)
        self.player.end = n - 1
        self.player.value = frame
        self._reanchor()
        self.draw_current()

    def time(self) -> float:
        return 0.0 if self.run is None else float(self.run.frames["t"][self.player.value])

    def draw_current(self) -> None:
        """Draw the player's frame."""
        if self.run is None:
            return
        k = self.player.value
        f = {name: v[min(k, len(v) - 1)] for name, v in self.run.frames.items()}
        x = np.array([f["psi"], f["phi"], f["dpsi"], f["dphi"], f["omega_m"], f["omega_t"]])
        ref = np.array([f["psi_ref"], f["phi_ref"]])
        geo = rig_geometry(self._p, x, ref)
        self.sources["side"].data = _multi(_SIDE, geo)
        self.sources["top"].data = _multi(_TOP, geo)
        for view in ("side", "top"):
            xs, ys = geo[f"{view}_ref"]
            self.sources[view + "_ref"].data = {"x": xs, "y": ys}
        self.readout.object = (
            f'<span data-frame="{k}" data-t="{float(f["t"])!r}">t = {f["t"]:6.2f} s · '
            f"ψ = {f['psi']:+.3f} (ψ* {f['psi_ref']:+.3f}) · φ = {f['phi']:+.3f} "
            f"(φ* {f['phi_ref']:+.3f}) rad · u = ({f['u_m']:+.2f}, {f['u_t']:+.2f}) V · "
            f"ω = ({f['omega_m']:+.0f}, {f['omega_t']:+.0f}) rad/s</span>"
        )
        self._on_frame(k)
        self._catch_up()

    def panel(self) -> pn.Column:
        return pn.Column(
            pn.Row(*[pn.pane.Bokeh(f, width=270, height=270) for f in self.figures]),
            pn.Row(self.player, self.speed),
            self.readout,
            width=560,
        )
