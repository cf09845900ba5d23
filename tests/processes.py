"""Helpers for tests that start ``python -m twinrotor`` and signal it (real processes)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time


def _default_sigint() -> None:
    # a shell that starts the suite in the background without job control makes SIGINT
    # ignored, and an ignored signal is inherited: give the child Python's usual Ctrl-C
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(args, cwd) -> subprocess.Popen:
    """``python -m twinrotor ARGS`` in ``cwd``, text pipes, Ctrl-C as usual."""
    return subprocess.Popen([sys.executable, "-m", "twinrotor", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)


def wait_for(predicate, timeout=240.0) -> bool:
    """Poll ``predicate`` every 20 ms until it holds (True) or ``timeout`` s pass (False)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return False
