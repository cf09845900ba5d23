"""Downloads of the run (config.toml, trajectory CSV) and the command that repeats it.

The config is ``result.config.to_toml()``, the resolved configuration the run used, named
by a hash of its text; the command line names that same file, so what a student pastes
into a terminal next to the download reproduces the page's metrics.
"""

from __future__ import annotations

import io

import panel as pn

from twinrotor.app.runs import AppRun, command_line, export_name, trajectory_csv

__all__ = ["Export"]

_COPY_JS = """
navigator.clipboard.writeText(cmd.value).then(
  () => { btn.label = 'Copied'; setTimeout(() => { btn.label = 'Copy as command'; }, 1500); },
  () => { btn.label = 'Select the text and copy it'; });
"""


class Export:
    """Two download buttons, the command line and a button that copies it."""

    def __init__(self) -> None:
        self.run: AppRun | None = None
        self.config = pn.widgets.FileDownload(
            callback=self._config, filename="twinrotor.toml", label="Download config.toml",
            color="success", css_classes=["download-config"], embed=False,
        )  # fmt: skip
        self.csv = pn.widgets.FileDownload(
            callback=self._csv, filename="trajectory.csv", label="Download trajectory CSV",
            color="success", css_classes=["download-csv"], embed=False,
        )  # fmt: skip
        self.command = pn.widgets.TextInput(label="Command", value="", width=420,
                                            css_classes=["command-line"])  # fmt: skip
        self.copy = pn.widgets.Button(label="Copy as command", css_classes=["copy-command"])
        self.copy.js_on_click(args={"cmd": self.command, "btn": self.copy}, code=_COPY_JS)

    def show(self, run: AppRun) -> None:
        self.run = run
        toml = run.toml
        self.config.filename = export_name(toml)
        self.csv.filename = export_name(toml).replace(".toml", "-trajectory.csv")
        self.command.value = command_line(toml)

    def _config(self) -> io.BytesIO:
        return io.BytesIO(b"" if self.run is None else self.run.toml.encode())

    def _csv(self) -> io.BytesIO:
        return io.BytesIO(b"" if self.run is None else trajectory_csv(self.run.result))

    def panel(self) -> pn.Column:
        return pn.Column(
            "### Export",
            pn.Row(self.config, self.csv),
            pn.Row(self.command, self.copy),
        )
