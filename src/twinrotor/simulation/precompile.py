"""Compile the run loop's larger callees in a second process, while this one compiles the
loop itself: a first run on an empty kernel cache uses both cores instead of one.

numba compiles in one thread. On an empty cache a first ``simulate`` compiles ~40
kernels one after the other, and about half of that time goes to the kernels that the
run loop (``kernel.span_loop``) calls as separate functions: the rate estimator, the
controller law, the model terms at the sample (``model.plant.terms_of``), the RK4 step
and the metric accumulators. Each is cached on its own.
A helper process (:func:`start_helper`) calls them once with the argument types that
the loop passes them, so their compiled code is in numba's on-disk cache when the
loop's own compilation reaches them. They are then loaded instead of compiled. Results
cannot change: the helper only fills the cache, the same kernels with the same types.
If the helper is late, this process compiles the kernel itself, as it would without
a helper. The CLI's ``simulate``, ``compare`` (the law of every design compared) and
``montecarlo`` (local runs; Dask workers compile for themselves) start one. For a batch
in SIMD lanes (``simulation.lanes``, most Monte Carlo studies) the helper compiles the
lanes' RK4 phase and control phase instead (``compile_lane_phases``).

``tests/test_precompile.py`` checks that a run after the helper loads these kernels
instead of compiling them, which would fail if their types in the loop drifted from
the helper's. ``benchmarks/bench_cold_start.py --no-helper`` measures the gain.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numba
import numpy as np

from twinrotor.control.dispatch import CASCADE, CASCADE_PLUS, CASCADE_ROBUST, LQR, PID
from twinrotor.simulation.lanes import LANES, lanes_apply

# the built-in compiled laws; a program's (a table of voltages) is small
_KINDS = (CASCADE, PID, LQR, CASCADE_PLUS, CASCADE_ROBUST)


def cache_is_cold(lanes: bool = False) -> bool:
    """True when the run loop of *these* source files (the batch's lanes with ``lanes``)
    has never been compiled into the kernel cache.

    numba keeps each source folder's kernels in a subfolder of their own, named after
    the folder's path, so a checkout and a pip install of the same sources share the
    cache folder (``_jit``) but not the kernels: only the run loop's own subfolder says
    whether this install is cold.
    """
    if not numba.config.CACHE_DIR:
        return False
    if lanes:
        from twinrotor.simulation.lanes import _run_group as loop
    else:
        from twinrotor.simulation.kernel import span_loop as loop
    pattern = f"{loop.__module__.rsplit('.', 1)[-1]}.{loop.__name__}-*.nbi"
    try:
        folder = Path(loop._cache._cache_path)  # where numba looks for this loop
    except AttributeError:  # another numba: any install's loop counts, as before
        return not any(Path(numba.config.CACHE_DIR).rglob(pattern))
    return not any(folder.glob(pattern))


def helper_spec(cfg: Any, controllers: Sequence[Any] = (), batch: int = 0
                ) -> dict[str, Any] | None:
    """What the helper needs to know of a run config and of the other controller designs
    the command will run (None: nothing to compile ahead). ``batch``: the runs per call of
    ``simulate_batch`` if the command runs batches (0: it does not); from ``LANES`` runs
    on these take the SIMD lanes where they apply."""
    first_of_kind = {}  # one design per kind: the law compiles once per kind
    for c in (cfg.controller, *controllers):
        if c.kind in _KINDS:
            first_of_kind.setdefault(int(c.kind), c)
    laws = [{"kind": kind, "gains": c.gains_vector().tolist(),
             "controller_params": c.params_vector().tolist(),
             "controller_state": c.initial_state().tolist()}
            for kind, c in first_of_kind.items()]
    if not laws:
        return None
    return {
        "laws": laws,
        "params": cfg.params.to_vector().tolist(),
        "options": cfg.options.to_vector().tolist(),
        "dt": float(cfg.dt),
        "substeps": int(cfg.substeps),
        "lanes": bool(batch >= LANES and lanes_apply(cfg.options.to_vector()[None, :])),
    }


def start_helper(cfg: Any, controllers: Sequence[Any] = (), batch: int = 0
                 ) -> subprocess.Popen | None:
    """Start the helper process for ``cfg`` (and the laws of ``controllers``, designs the
    command runs too; ``batch`` as for ``helper_spec``) if the cache is cold and there is a
    second core; None otherwise, if it cannot be started, for ``cfg`` None, or with the
    environment variable ``TWINROTOR_COMPILE_HELPER=0``."""
    if cfg is None or os.environ.get("TWINROTOR_COMPILE_HELPER") == "0":
        return None
    spec = helper_spec(cfg, controllers, batch)
    if spec is None or (os.cpu_count() or 1) < 2 or not cache_is_cold(spec["lanes"]):
        return None
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "twinrotor.simulation.precompile"],
            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        proc.stdin.write(json.dumps(spec).encode())
        proc.stdin.close()
    except OSError:
        return None
    return proc


@contextlib.contextmanager
def compile_in_parallel(cfg: Any, controllers: Sequence[Any] = (), batch: int = 0
                        ) -> Iterator[None]:
    """Run the block (this process' compilation) with the helper working alongside;
    the helper is stopped when the block ends (what it has not done by then, this
    process has compiled itself)."""
    proc = start_helper(cfg, controllers, batch)
    try:
        yield
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()


def compile_lane_phases(spec: dict[str, Any]) -> None:
    """The batch's lanes (``simulation.lanes``): its RK4 phase (the largest) and its control
    phase for each law, with the argument types of ``_run_group``, at its vector width."""
    from twinrotor.control.dispatch import Law
    from twinrotor.simulation import lanes

    w = np.zeros(lanes.W_SIZE * lanes.LANES)
    with lanes.wide_vectors():
        r = np.zeros((lanes.R_GAINS + 1) * lanes.LANES)
        lanes._advance(float(spec["dt"]) / spec["substeps"], np.int64(spec["substeps"]), r, w)
        for law in spec["laws"]:
            n_gains = len(law["gains"])
            r = np.zeros((lanes.R_GAINS + n_gains) * lanes.LANES)
            lanes._control(np.int64(0), float(spec["dt"]), np.int64(1), Law(law["kind"]),
                           np.int64(n_gains), r, w)


def compile_callees(spec: dict[str, Any]) -> None:
    """Call the run loop's separately compiled callees once, with the loop's argument
    types (C-contiguous float64 arrays, int64 counters, float64 scalars).

    The order is the one that saves this process most: the loop's compilation, which
    starts about 3 s earlier (this process first imports twinrotor), reaches the rate
    estimator (1 s to compile), the law (2.5 s for the cascade), the RK4 step (3 s) and
    the accumulators (1 s) at about the same time; the largest come first, the
    estimator, which the loop reaches first, last."""
    from twinrotor.control.cascade import cascade_law_sharing
    from twinrotor.control.dispatch import DIAG_SIZE, LAWS
    from twinrotor.model.plant import rk4_step_from, terms_of
    from twinrotor.simulation import estimators
    from twinrotor.simulation.layout import N_METRICS, N_SIGNALS
    from twinrotor.simulation.online_metrics import N_ACC, accumulate, finish_metrics

    def vector(values: list[float]) -> np.ndarray:
        return np.array(values, dtype=np.float64)

    p, opts = vector(spec["params"]), vector(spec["options"])
    dt = float(spec["dt"])
    x = np.array([0.1, 0.0, 0.0, 0.0, 100.0, 50.0])
    diag = np.full(DIAG_SIZE, np.nan)
    terms = terms_of(x, p)
    rk4_step_from(x.copy(), terms, True, 0.0, 0.0, p, 0.0, 0.0, dt / spec["substeps"],
                  np.int64(0))
    for law in spec["laws"]:
        args = (x.copy(), np.zeros(6), vector(law["gains"]), vector(law["controller_params"]))
        if law["kind"] == CASCADE:  # the loop hands the cascade the plant's terms
            cascade_law_sharing(*args, diag, terms, True)
        else:
            LAWS[law["kind"]](0.0, *args, vector(law["controller_state"]), dt, diag)
    acc, row = np.zeros(N_ACC), np.zeros(N_SIGNALS)
    accumulate(acc, np.int64(0), row, 2.5, 20.0, 0.01)
    finish_metrics(acc, np.int64(1), dt, np.empty(N_METRICS))
    estimators.estimate_rates(np.int64(0), x.copy(), dt, opts, diag,
                              np.zeros(estimators.EST_SIZE))


if __name__ == "__main__":
    _spec = json.load(sys.stdin)
    (compile_lane_phases if _spec.get("lanes") else compile_callees)(_spec)
