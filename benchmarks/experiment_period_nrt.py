"""Experiment: the closed-loop period (step.py, dispatch.py) without reference counting.

Run:  python benchmarks/experiment_period_nrt.py [--rounds 4] [--batch 1000] [--vector-env 256]

The leaf kernels (model, cascade, references) are compiled with ``_nrt=False``
(``twinrotor.model.jit.leaf_kernel``). The period's own kernels in
``simulation/step.py``, ``control/dispatch.py``, ``online_metrics.accumulate`` and the
gym's ``env_step`` still incref and decref every array they receive or take out of a
tuple. This script copies the package's sources into a temporary folder, gives those
kernels the ``leaf_kernel`` decorator there (a one-line change each; none of them
allocates), and times the 400 s paper run against the unchanged checkout and the C
reference (``bench_ab.ab``), optionally the batch and the vector env. Nothing in
``src/`` is modified.
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import bench_ab  # noqa: E402
import twinrotor  # noqa: E402

LEAVES = {
    "simulation/step.py": ("sense", "delay_and_saturate", "hold", "record_and_advance",
                           "actuate_and_advance", "held_command", "closed_loop_period"),
    "control/dispatch.py": ("controller_step",),
    "simulation/online_metrics.py": ("accumulate",),
    "gym/kernels.py": ("observe", "env_step", "_batch_row"),
}
# controllers that allocate: numba compiles a callee with its caller's NRT setting unless
# the callee sets one, so these say explicitly that they keep reference counting
ALLOCATING = {"control/pid.py": "pid_law", "control/lqr.py": "lqr_law",
              "control/cascade_plus.py": "cascade_plus_law"}


def patched_copy(dest: Path) -> Path:
    """A copy of the installed package's sources with the LEAVES made leaf kernels."""
    src = Path(twinrotor.__file__).parent
    shutil.copytree(src, dest / "twinrotor", ignore=shutil.ignore_patterns("__pycache__"))
    for rel, names in LEAVES.items():
        path = dest / "twinrotor" / rel
        text = path.read_text()
        for name in names:
            text, n = re.subn(rf"@njit\([^)]*\)\ndef {name}\(", f"@leaf_kernel\ndef {name}(",
                              text)
            if n != 1:
                raise RuntimeError(f"{rel}: no decorator found for {name}")
        text = text.replace("from __future__ import annotations\n",
                            "from __future__ import annotations\n\n"
                            "from twinrotor.model.jit import leaf_kernel\n", 1)
        path.write_text(text)
    for rel, name in ALLOCATING.items():
        path = dest / "twinrotor" / rel
        text, n = re.subn(rf"@njit\(cache=True\)\ndef {name}\(",
                          f"@njit(cache=True, _nrt=True)\ndef {name}(", path.read_text())
        if n != 1:
            raise RuntimeError(f"{rel}: no decorator found for {name}")
        path.write_text(text)
    return dest


_BATCH = r"""
import json, sys, time
import numpy as np
from twinrotor.sampling import sample_parameter_vectors
from twinrotor.simulation.batch import simulate_batch
n = int(sys.argv[1])
simulate_batch(n_runs=2, duration=0.01, threads=2)
params = sample_parameter_vectors(np.random.default_rng(1), n, spread=0.1)
t0 = time.perf_counter()
res = simulate_batch(params=params, duration=60.0, threads=2)
print(json.dumps({"wall_s": time.perf_counter() - t0, "ok": int(res.ok.sum()),
                  "final": res.final_states.tolist()}))
"""


def batch(src: Path, n: int) -> dict:
    """``simulate_batch`` of n x 60 s runs, metrics only, 2 threads, with sources ``src``."""
    import json
    import os
    import subprocess

    out = subprocess.run([sys.executable, "-c", _BATCH, str(n)], capture_output=True,
                         text=True, check=False, cwd="/",
                         env={**os.environ, "PYTHONPATH": str(src)})
    if out.returncode:
        raise RuntimeError(out.stderr)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--duration", type=float, default=400.0)
    ap.add_argument("--batch", type=int, default=0,
                    help="also time a batch of this many 60 s runs (2 threads) in both")
    ap.add_argument("--vector-env", type=int, default=0, metavar="N",
                    help="also time the native vector env of N envs, serial and prange")
    args = ap.parse_args(argv)
    import numpy as np

    with tempfile.TemporaryDirectory() as tmp:
        here = Path(twinrotor.__file__).parent.parent
        patched = patched_copy(Path(tmp))
        print("rev = this checkout; this = period kernels without NRT")
        bench_ab.ab(here, patched, args.rounds, args.duration, 1000)
        if args.batch:
            a, b = batch(here, args.batch), batch(patched, args.batch)
            same = np.array_equal(np.array(a["final"]), np.array(b["final"]))
            print(f"batch {args.batch} x 60 s, 2 threads: this checkout {a['wall_s']:.2f} s, "
                  f"without NRT {b['wall_s']:.2f} s ({a['wall_s'] / b['wall_s']:.1f}x); "
                  f"final states bit for bit equal: {same}")
        for parallel in (False, True) if args.vector_env else ():
            a = [bench_ab._gym_child(here, args.vector_env, parallel) for _ in range(3)]
            b = [bench_ab._gym_child(patched, args.vector_env, parallel) for _ in range(3)]
            print(f"vector env N={args.vector_env} {'prange' if parallel else 'serial'}: this "
                  f"checkout best {max(a) / 1e3:.0f} k env steps/s, without NRT best "
                  f"{max(b) / 1e3:.0f} k ({max(b) / max(a):.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
