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


#: the largest message a page may send the server (an uploaded log, base64-encoded)
MAX_MESSAGE_BYTES = 256 * 2**20


def serve(port: int = 5006, host: str = "127.0.0.1", open_browser: bool = True,
          log: Any = None) -> None:  # fmt: skip
    """Serve the app at http://host:port/ until interrupted (one app per browser tab).
    ``log``: a measured log every page shows over its plots: a ``twinrotor run`` folder,
    a CSV or Parquet file (read by ``twinrotor.app.measured.read_measured``, whose
    ValueError names a log it cannot read), or a ``MeasuredLog`` already read."""
    import panel as pn

    from twinrotor.app.measured import MeasuredLog, read_measured
    from twinrotor.app.page import TuningApp

    measured = log if log is None or isinstance(log, MeasuredLog) else read_measured(log)

    origins = [f"{host}:{port}"] + ([f"localhost:{port}"] if host in LOOPBACK else [])
    if host not in LOOPBACK:
        origins = ["*"]
    pn.serve(
        {"/": lambda: TuningApp(measured).panel()},
        port=port, address=host, show=open_browser, title="twinrotor",
        websocket_origin=origins, threaded=False, websocket_max_message_size=MAX_MESSAGE_BYTES,
    )  # fmt: skip
