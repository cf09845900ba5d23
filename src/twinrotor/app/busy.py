"""The busy sign: a small component in the window's corner that says a run is under way.

The server shows it (``busy = True``) before every run and hides it when the newest run
has been drawn. A controller switch is the slow case (the new controller's widgets are
built first, then the run), and a round trip to the server under load takes longer than
the sign is allowed to wait (0.3 s): so the browser shows the sign by itself, in the same
event that changes the controller's select (``SWITCH_CLASS``), without asking the server
and without writing any model the server owns. The server's ``busy = False`` at the end
of the run hides it again.
"""

from __future__ import annotations

from typing import ClassVar

import param
from panel.custom import JSComponent

__all__ = ["SWITCH_CLASS", "BusySign"]

#: the css class of the select whose change shows the sign at once, in the browser
SWITCH_CLASS = "select-controller"

_STYLE = """
:host { position: fixed; top: 8px; right: 16px; z-index: 1000; }
.busy-box { display: none; align-items: center; gap: 8px; background: #fff8e1;
  border: 1px solid #f0c36d; border-radius: 4px; padding: 4px 10px; font-size: 13px;
  box-shadow: 0 1px 4px rgba(0,0,0,0.2); white-space: nowrap; }
.busy-box[data-shown] { display: flex; }
.busy-spin { width: 12px; height: 12px; border: 2px solid #f0c36d;
  border-top-color: #8a6d1e; border-radius: 50%; animation: busy-turn 0.8s linear infinite; }
@keyframes busy-turn { to { transform: rotate(360deg); } }
"""


class BusySign(JSComponent):
    """``busy`` shows or hides the sign, ``text`` is what it says (plain text)."""

    busy = param.Boolean(default=False, doc="whether a run is under way")
    text = param.String(default="", doc="what the sign says while it is shown")

    _stylesheets: ClassVar[list[str]] = [_STYLE]

    _esm = """
export function render({ model, el }) {
  const sign = document.createElement("div");
  sign.className = "busy-box";
  sign.setAttribute("role", "status");
  const spin = document.createElement("span");
  spin.className = "busy-spin";
  const label = document.createElement("span");
  label.className = "busy-text";
  sign.append(spin, label);
  const show = (on, text) => {
    label.textContent = text;
    sign.toggleAttribute("data-shown", on);
  };
  show(model.busy, model.text);
  model.on("busy", () => show(model.busy, model.text));
  model.on("text", () => { label.textContent = model.text; });
  // a controller switch: shown here and now; the server hides it after the run
  const switched = (event) => {
    const path = event.composedPath();
    const select = path.find((n) => n instanceof HTMLSelectElement);
    const inSwitch = path.some((n) => n.classList && n.classList.contains("SWITCH_CLASS"));
    if (select && inSwitch) show(true, "switching to " + select.value + " …");
  };
  document.addEventListener("input", switched, true);
  model.on("remove", () => document.removeEventListener("input", switched, true));
  el.append(sign);
}
""".replace("SWITCH_CLASS", SWITCH_CLASS)
