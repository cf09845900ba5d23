"""OpenBLAS on one thread while the compiled loops call it.

cascade-robust's predictive stage solves its re-plans with BLAS and LAPACK (``np.linalg``
and ``@`` in ``control.horizon``), called from the compiled loop's own threads. OpenBLAS
would add threads of its own to each call, too small a problem to gain from them, which
then fight the loop's threads for the cores. One BLAS thread also makes a run's numbers
independent of how many BLAS threads there are: a run in a batch equals the run alone.
"""

from __future__ import annotations

import importlib
import threading
from typing import Any

from twinrotor.control import dispatch
from twinrotor.control.base import ControllerDesign


def plans_ahead(design: ControllerDesign) -> bool:
    """Whether ``design`` re-plans over a horizon (cascade-robust with its predictive stage
    on), the one law whose compiled loop calls BLAS."""
    return design.kind == dispatch.CASCADE_ROBUST and getattr(design, "horizon", 0.0) > 0.0


class OneBlasThread:
    """OpenBLAS on one thread while any batch, run that plans or real-time planner of the
    process is running (the first to start sets the limit, the last to end restores it:
    batches may run side by side). Measured: a re-plan took 22 ms with two processes
    re-planning at once on the two cores, against 6-7 ms alone or with one BLAS thread
    each."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.users = 0
        self.limits: Any = None

    def acquire(self) -> None:
        """One more user: the first sets the limit."""
        with self.lock:
            if self.users == 0:
                from threadpoolctl import threadpool_limits

                for name in ("scipy.linalg.cython_blas", "scipy.linalg.cython_lapack"):
                    importlib.import_module(name)  # numba's BLAS: loaded, so it is limited

                self.limits = threadpool_limits(1, user_api="blas")
            self.users += 1

    def release(self) -> None:
        """One user fewer: the last restores the limits found by the first."""
        with self.lock:
            self.users -= 1
            if self.users == 0:
                self.limits.restore_original_limits()
                self.limits = None

    def __enter__(self) -> None:
        self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


ONE_BLAS_THREAD = OneBlasThread()


__all__ = ["ONE_BLAS_THREAD", "OneBlasThread", "plans_ahead"]
