"""What every subcommand shares: the errors shown as one line, the default output folder.

Imported by the subcommand modules and by ``twinrotor.cli``; imports none of them.
"""

from __future__ import annotations

import time
from pathlib import Path

from twinrotor.config import ConfigError
from twinrotor.control.base import ControllerError
from twinrotor.parameters import ParameterError

__all__ = ["USER_ERRORS", "default_out"]

USER_ERRORS: tuple[type[BaseException], ...] = (
    ConfigError, ParameterError, ControllerError, ValueError, FileExistsError, OSError,
)  # fmt: skip


def default_out(command: str) -> Path:
    return Path("twinrotor-out") / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"
