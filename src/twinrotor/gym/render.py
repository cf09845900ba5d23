"""Drawing of the TRMS for ``render()``: side view (pitch) and top view (yaw).

Matplotlib is imported here only, and this module only when a frame is first rendered.
The side view shows the beam at pitch psi (main rotor on the right, up for psi > 0),
the counterweight, the main rotor edge-on and the tail rotor face-on; the top view shows
the beam at yaw phi (foreshortened by cos psi), the main rotor face-on and the tail rotor
edge-on. The reference pose (psi*, phi*) is drawn dashed; arrows show the rotor thrust
direction and size (proportional to omega |omega|). Lengths are the paper's (Table 3).
"""

from __future__ import annotations

import math

import numpy as np

from twinrotor.parameters import Parameters

__all__ = ["Renderer", "rig_geometry", "rig_reach"]

_NON_INTERACTIVE = {"agg", "pdf", "ps", "svg", "pgf", "cairo", "template"}


class Renderer:
    """A reusable figure whose artists are updated for each frame."""

    def __init__(self, params: Parameters, human: bool = False, size: tuple[int, int] = (640, 320)):
        import matplotlib

        self._p = params
        self._human = human
        dpi = 80
        figsize = (size[0] / dpi, size[1] / dpi)
        if human:
            import matplotlib.pyplot as plt

            self._plt = plt
            self.fig = plt.figure(figsize=figsize, dpi=dpi)
            self._show = plt.get_backend().lower() not in _NON_INTERACTIVE
            if self._show:
                plt.ion()
                plt.show(block=False)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=figsize, dpi=dpi)
            FigureCanvasAgg(self.fig)
        del matplotlib
        self._build()

    def _build(self) -> None:
        reach = rig_reach(self._p)
        self.ax_side, self.ax_top = self.fig.subplots(1, 2)
        for ax, title in ((self.ax_side, "side view: pitch ψ"), (self.ax_top, "top view: yaw φ")):
            ax.set_xlim(-reach, reach)
            ax.set_ylim(-reach, reach)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(title, fontsize=10)
            ax.plot([0], [0], "ko", ms=4)
        kw_ref = {"color": "0.6", "ls": "--", "lw": 1.5}
        self.side_ref = self.ax_side.plot([], [], **kw_ref)[0]
        self.top_ref = self.ax_top.plot([], [], **kw_ref)[0]
        self.side_beam = self.ax_side.plot([], [], color="k", lw=3)[0]
        self.side_cw = self.ax_side.plot([], [], color="0.3", lw=2, marker="o", markevery=[1])[0]
        self.side_main = self.ax_side.plot([], [], color="tab:blue", lw=5)[0]
        self.side_tail = self.ax_side.plot([], [], color="tab:red", lw=2)[0]
        self.top_beam = self.ax_top.plot([], [], color="k", lw=3)[0]
        self.top_main = self.ax_top.plot([], [], color="tab:blue", lw=2)[0]
        self.top_tail = self.ax_top.plot([], [], color="tab:red", lw=5)[0]
        self.side_thrust = self.ax_side.plot([], [], color="tab:blue", lw=1.5)[0]
        self.top_thrust = self.ax_top.plot([], [], color="tab:red", lw=1.5)[0]
        self.side_beam.set_label("beam")
        self.side_ref.set_label("reference pose")
        self.side_main.set_label("main rotor")
        self.side_tail.set_label("tail rotor")
        self.ax_side.legend(loc="upper left", fontsize=7, frameon=False)
        self.text = self.fig.text(0.01, 0.01, "", fontsize=8, family="monospace")
        self.fig.subplots_adjust(left=0.02, right=0.98, top=0.9, bottom=0.1, wspace=0.05)

    def draw(self, x: np.ndarray, ref: np.ndarray, u: np.ndarray, t: float) -> np.ndarray:
        """Update the artists for state ``x`` and reference ``ref``; return RGB (H, W, 3)."""
        psi, phi, w_m, w_t = float(x[0]), float(x[1]), float(x[4]), float(x[5])
        for name, (xs, ys) in rig_geometry(self._p, x, ref).items():
            getattr(self, name).set_data(xs, ys)
        self.text.set_text(
            f"t={t:7.2f} s  ψ={psi:+.3f} (ψ*={float(ref[0]):+.3f})  φ={phi:+.3f} "
            f"(φ*={float(ref[1]):+.3f}) rad  ω=({w_m:+.0f}, {w_t:+.0f}) rad/s  "
            f"u=({float(u[0]):+.2f}, {float(u[1]):+.2f}) V"
        )
        self.fig.canvas.draw()
        if self._human and self._show:
            self.fig.canvas.flush_events()
            self._plt.pause(1e-3)
        rgba = np.asarray(self.fig.canvas.buffer_rgba())
        return np.ascontiguousarray(rgba[..., :3])

    def close(self) -> None:
        if self._human:
            self._plt.close(self.fig)


def rig_reach(p: Parameters) -> float:
    """Half-width (m) of a view that holds the whole rig in any pose."""
    return 1.15 * max(p.l_m + p.r_ms, p.l_t + p.r_ts, p.l_cb)


def rig_geometry(
    p: Parameters, x: np.ndarray, ref: np.ndarray
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Line coordinates (xs, ys) in m of every part of both views, by artist name.

    ``side_*``: beam, counterweight, main rotor (edge-on), tail rotor (face-on), main
    thrust arrow, reference beam; ``top_*``: the same seen from above at yaw phi, the
    beam foreshortened by cos psi. Thrust arrows grow as omega |omega|.
    """
    psi, phi, w_m, w_t = float(x[0]), float(x[1]), float(x[4]), float(x[5])
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    # side view: beam direction (cos psi, sin psi), counterweight along (sin, -cos)
    c, s = math.cos(psi), math.sin(psi)
    main = np.array([p.l_m * c, p.l_m * s])
    tail = np.array([-p.l_t * c, -p.l_t * s])
    out["side_beam"] = np.array([tail[0], main[0]]), np.array([tail[1], main[1]])
    out["side_cw"] = np.array([0.0, p.l_cb * s]), np.array([0.0, -p.l_cb * c])
    along = np.array([c, s])
    normal = np.array([-s, c])
    out["side_main"] = tuple(np.column_stack([main - p.r_ms * along, main + p.r_ms * along]))
    ang = np.linspace(0.0, 2.0 * math.pi, 40)
    out["side_tail"] = tail[0] + p.r_ts * np.cos(ang), tail[1] + p.r_ts * np.sin(ang)
    thrust_m = 0.15 * w_m * abs(w_m) / 350.0**2
    out["side_thrust"] = tuple(np.column_stack([main, main + thrust_m * normal]))
    rc, rs = math.cos(float(ref[0])), math.sin(float(ref[0]))
    out["side_ref"] = np.array([-p.l_t * rc, p.l_m * rc]), np.array([-p.l_t * rs, p.l_m * rs])
    # top view: beam direction (cos phi, sin phi) foreshortened by cos psi
    cf, sf = math.cos(phi), math.sin(phi)
    main_t = p.l_m * c * np.array([cf, sf])
    tail_t = -p.l_t * c * np.array([cf, sf])
    out["top_beam"] = np.array([tail_t[0], main_t[0]]), np.array([tail_t[1], main_t[1]])
    out["top_main"] = main_t[0] + p.r_ms * np.cos(ang), main_t[1] + p.r_ms * np.sin(ang)
    side = np.array([-sf, cf])
    out["top_tail"] = tuple(np.column_stack([tail_t - p.r_ts * side, tail_t + p.r_ts * side]))
    thrust_t = 0.15 * w_t * abs(w_t) / 700.0**2
    out["top_thrust"] = tuple(np.column_stack([tail_t, tail_t + thrust_t * side]))
    pc, pf, ps = math.cos(float(ref[0])), math.cos(float(ref[1])), math.sin(float(ref[1]))
    out["top_ref"] = (
        np.array([-p.l_t * pc * pf, p.l_m * pc * pf]),
        np.array([-p.l_t * pc * ps, p.l_m * pc * ps]),
    )
    return out
