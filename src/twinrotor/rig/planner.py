"""cascade-robust's predictive stage beside a real-time loop.

The compiled law, told that its caller computes its re-plans (``EXTERNAL``), only *asks*
for one at each segment's start (its inputs into the request slots of ``cstate``) and
holds the last plan meanwhile; it adopts the plan once it is marked ready and
``plan_latency`` has passed (``control.cascade_robust``). :class:`Planner` runs each
request in a worker thread, on a copy of ``cstate``, through the same compiled
``compute_request`` a simulation calls in place (it releases the GIL), and hands the result
back between two periods, in the loop's thread: the loop never waits for a plan, and
``cstate`` is only ever touched by the loop.
"""

from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from twinrotor.control import cascade_robust as cr
from twinrotor.control.dispatch import CASCADE_ROBUST
from twinrotor.simulation.blas import ONE_BLAS_THREAD

PENDING = slice(cr.PEND_ACC, cr.STATE_SLOTS)  # what a computed request hands back


class Planner:
    """The re-plans of ``controller`` = (kind, gains, p, cstate), computed beside the loop
    when it is cascade-robust with its predictive stage on (else :attr:`active` is False
    and every call does nothing)."""

    def __init__(self, controller, dt: float) -> None:
        kind, self.gains, self.p, self.cstate = controller
        self.active = kind.kind == CASCADE_ROBUST and self.gains[cr.HORIZON] > 0.0
        self.latency = round(self.gains[cr.PLAN_LATENCY] / dt) if self.active else 0
        self.job: Future | None = None
        self.asked = 0.0
        self.times: list[float] = []
        self.late = 0
        if not self.active:
            return
        self.cstate[cr.EXTERNAL] = 1.0
        # a re-plan's linear algebra on one BLAS thread: OpenBLAS's own threads would fight
        # the loop and the rig for the cores (measured: 53 ms a plan beside a busy thread
        # with two BLAS threads, 31 ms with one, 24-27 ms alone)
        ONE_BLAS_THREAD.acquire()  # released in close()
        warm = self.cstate.copy()  # compile (or load) it now, not at the first request
        warm[cr.REQ_FIRST] = 1.0
        cr.compute_request(warm, self.gains, self.p)
        self.pool = ThreadPoolExecutor(1, thread_name_prefix="twinrotor-planner")

    def _compute(self, state: np.ndarray) -> np.ndarray:
        cr.compute_request(state, self.gains, self.p)
        return state

    def before(self) -> None:
        """Before the law's period: a finished plan into ``cstate``, marked ready."""
        if self.job is None or not self.job.done():
            return
        state = self.job.result()
        self.job = None
        self.times.append(time.perf_counter() - self.asked)
        self.cstate[PENDING] = state[PENDING]
        self.cstate[cr.PLAN_STATE] = cr.PLAN_READY
        if self.cstate[cr.PLAN_AGE] > self.latency:
            self.late += 1

    def after(self) -> None:
        """After the law's period: a new request to the worker."""
        if (self.active and self.job is None
                and self.cstate[cr.PLAN_STATE] == cr.PLAN_REQUESTED):
            self.asked = time.perf_counter()
            self.job = self.pool.submit(self._compute, self.cstate.copy())

    def close(self) -> None:
        if self.active:
            self.pool.shutdown(wait=False, cancel_futures=True)
            ONE_BLAS_THREAD.release()

    def stats(self) -> dict:
        """Plans computed beside the loop, their time (p50, max) and how many arrived after
        ``plan_latency``; empty when the stage is off."""
        if not self.active:
            return {}
        times = np.array(self.times) if self.times else np.zeros(1)
        return {"plans": len(self.times), "plan_time_p50_s": float(np.median(times)),
                "plan_time_max_s": float(times.max()), "plans_late": self.late,
                "plan_latency_s": float(self.gains[cr.PLAN_LATENCY])}
