"""``twinrotor app``: a browser page to tune the controllers and watch the rig.

Panel (HoloViz) serves it (``serve``) and shows it in Jupyter (``view``); both need the
optional extra ``app`` (``pip install '.[app]'`` from a clone). Panel is imported only
when a page is made, so ``import twinrotor.app`` works without it.
"""

from __future__ import annotations

from typing import Any

__all__ = ["serve", "view"]

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def view() -> Any:
    """A fresh app for a Jupyter cell (``twinrotor.app.view()`` as the cell's last line)."""
    import panel as pn

    from twinrotor.app.page import TuningApp

    pn.extension()
    return TuningApp().panel()


def serve(port: int = 5006, host: str = "127.0.0.1", open_browser: bool = True) -> None:
    """Serve the app at http://host:port/ until interrupted (one app per browser tab)."""
    import panel as pn

    from twinrotor.app.page import TuningApp

    origins = [f"{host}:{port}"] + ([f"localhost:{port}"] if host in LOOPBACK else [])
    if host not in LOOPBACK:
        origins = ["*"]
    pn.serve(
        {"/": lambda: TuningApp().panel()},
        port=port, address=host, show=open_browser, title="twinrotor",
        websocket_origin=origins, threaded=False,
    )  # fmt: skip
