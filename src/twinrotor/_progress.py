"""Telling the user what a slow first step is doing (compiling the kernels)."""

from __future__ import annotations

import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["COMPILING", "notice_if_slow"]

COMPILING = ("twinrotor: compiling the kernels (the first run after an install or a source "
             "change: about 10 s for a simulate, up to a minute for compare or montecarlo; "
             "later runs load them from the cache) ...")


@contextmanager
def notice_if_slow(message: str = COMPILING, after: float = 1.0, enabled: bool = True
                   ) -> Iterator[None]:
    """Print ``message`` on stderr if the block is still running after ``after`` s."""
    timer = threading.Timer(after, lambda: print(message, file=sys.stderr, flush=True))
    timer.daemon = True
    if enabled:
        timer.start()
    try:
        yield
    finally:
        timer.cancel()
