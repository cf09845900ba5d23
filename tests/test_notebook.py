"""The tutorial notebook, ``examples/tutorial.ipynb``, executed top to bottom in a fresh kernel.

nbclient runs it cell by cell in a temporary working directory, with matplotlib's inline
backend (non-interactive: figures become PNG outputs), a timeout per cell and a bound on
the whole run (guards against a hang, not a speed test: once numba's kernels are cached the
notebook takes about a minute on two shared cores). Any cell that raises fails the test.
Then one extra cell, run in the same kernel, hands over what the notebook computed, and
the test checks it against expectations computed here, independently: Eq. 63's closed
form, numpy's eigenvalues, SciPy's Riccati solution, a finite difference of the model.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import scipy.linalg

import twinrotor as tr
from twinrotor.parameters import PARAMETER_NAMES

nbformat = pytest.importorskip("nbformat", reason="the notebook test needs the 'docs' extra")
nbclient = pytest.importorskip("nbclient", reason="the notebook test needs the 'docs' extra")

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "tutorial.ipynb"
CELL_TIMEOUT = 300.0  # s; the first run after an install compiles kernels inside a cell
TOTAL_BOUND = 600.0  # s, over all cells
BACKEND = "module://matplotlib_inline.backend_inline"

# Run in the notebook's kernel after its last cell: writes what the test checks into the
# kernel's working directory (the test's temporary folder), nothing else.
HANDOVER = """
import json as _json, os as _os, sys as _sys, matplotlib as _mpl
_files_before = sorted(_os.listdir("."))
_os.makedirs("handover")
mc.table.to_parquet("handover/mc.parquet")
mc_robust.table.to_parquet("handover/mc_robust.parquet")
table.to_parquet("handover/compare.parquet")
np.savez("handover/arrays.npz", mc_t=mc.t, mc_errors=mc.errors,
         mc_robust_t=mc_robust.t, mc_robust_errors=mc_robust.errors,
         A=A, B=B, poles=poles, K=K, S=S, closed_poles=closed_poles, Q=Q, R=R,
         x_trim=point.state, u_trim=point.voltage,
         **{"env_" + k: v for k, v in mc.envelope.items()})
print(_json.dumps({
    "executable": _sys.executable, "backend": _mpl.get_backend(),
    "files_before": _files_before,
    "paper": paper.metrics, "retuned": retuned.metrics,
    "settle_time": paper.config.options.settle_time, "band": paper.config.options.band,
    "paper_settled_max": paper_settled_max,
    "stiffer_kp_m": list(stiffer.kp_m),
    "scenario": {"name": scenario.name, "tau": list(scenario.tau),
                 "q": scenario.reference.evaluate(0.0)[:2].tolist()},
    "mc_settings": {"band": mc.settings.band, "after": mc.settings.after},
    "mc_summary_fraction": mc.summary["fraction_in_band"],
    "mc_robust_summary_fraction": mc_robust.summary["fraction_in_band"],
}))
"""


@pytest.fixture(scope="module")
def executed(tmp_path_factory) -> dict:
    """Execute the notebook once; return its cells, the handed-over values and timings."""
    work = tmp_path_factory.mktemp("notebook")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    n_cells = len(nb.cells)
    nb.cells.append(nbformat.v4.new_code_cell(HANDOVER))
    client = nbclient.NotebookClient(
        nb, timeout=CELL_TIMEOUT, kernel_name="python3", allow_errors=False,
        resources={"metadata": {"path": str(work)}},
    )  # fmt: skip
    mp = pytest.MonkeyPatch()
    mp.setenv("MPLBACKEND", BACKEND)
    seconds = []
    try:
        with client.setup_kernel():
            start = time.perf_counter()
            for index, cell in enumerate(nb.cells):
                t0 = time.perf_counter()
                client.execute_cell(cell, index)
                seconds.append(time.perf_counter() - t0)
                elapsed = time.perf_counter() - start
                if elapsed > TOTAL_BOUND:
                    pytest.fail(f"the notebook passed its bound of {TOTAL_BOUND:g} s at cell "
                                f"{index} ({elapsed:.0f} s)")
    finally:
        mp.undo()
    out = nb.cells[-1].outputs
    text = "".join(o.get("text", "") for o in out if o.output_type == "stream")
    print(f"tutorial.ipynb: {sum(seconds[:n_cells]):.1f} s for {n_cells} cells")
    return {
        "cells": nb.cells[:n_cells], "values": json.loads(text.strip().splitlines()[-1]),
        "dir": work / "handover", "work": work, "seconds": seconds[:n_cells],
    }


def test_committed_notebook_has_no_outputs() -> None:
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code
    assert all(c.outputs == [] and c.execution_count is None for c in code)


@pytest.mark.slow
def test_notebook_runs_in_its_own_kernel_and_writes_nothing(executed) -> None:
    v = executed["values"]
    assert v["executable"] == sys.executable  # this install, not another one on PATH
    assert v["backend"] == BACKEND
    assert v["files_before"] == []  # the notebook wrote nothing into its working directory
    assert all(s < CELL_TIMEOUT for s in executed["seconds"])


@pytest.mark.slow
def test_every_figure_cell_shows_a_figure(executed) -> None:
    figure_cells = [c for c in executed["cells"]
                    if c.cell_type == "code" and "plt.show()" in c.source]
    assert len(figure_cells) >= 5
    for cell in figure_cells:
        images = [o for o in cell.outputs if "image/png" in o.get("data", {})]
        assert len(images) >= cell.source.count("plt.show()"), cell.source[:80]


@pytest.mark.slow
def test_paper_run_stays_in_the_band(executed) -> None:
    v = executed["values"]
    assert v["settle_time"] == 10.0
    assert v["band"] == 0.01
    assert v["paper"]["e_psi_max_settled"] < 1e-3  # the project's acceptance (README)
    assert v["paper"]["e_phi_max_settled"] < 5e-3
    assert v["paper_settled_max"] < 0.01
    assert v["paper_settled_max"] == max(v["paper"]["e_psi_max_settled"],
                                         v["paper"]["e_phi_max_settled"])


@pytest.mark.slow
def test_doubling_the_yaw_gain_halves_the_yaw_error(executed) -> None:
    """Eq. 63: the residual error scales as (K_P^m)^-1, so doubling yaw K_P^m about halves
    the yaw error (what the notebook's text says), and pitch hardly moves."""
    v = executed["values"]
    assert v["stiffer_kp_m"] == [13.2, 2 * 2.205]
    ratio_phi = v["retuned"]["e_phi_max_settled"] / v["paper"]["e_phi_max_settled"]
    ratio_psi = v["retuned"]["e_psi_max_settled"] / v["paper"]["e_psi_max_settled"]
    assert 0.4 < ratio_phi < 0.6
    assert abs(ratio_psi - 1.0) < 0.05


@pytest.mark.slow
def test_compare_table_matches_eq63(executed) -> None:
    v = executed["values"]
    df = pd.read_parquet(executed["dir"] / "compare.parquet").set_index("controller")
    assert sorted(df.index) == sorted(n for n in tr.CONTROLLERS if n != "program")
    assert (df["status"] == 0).all()
    assert v["scenario"]["name"] == "disturbance"
    q, tau = np.array(v["scenario"]["q"]), np.array(v["scenario"]["tau"])
    assert q.tolist() == [0.3, 0.0]
    e_ss = np.linalg.solve(tr.mass_matrix(q), tau) / np.array([13.2, 2.205])  # Eqs. 63, 70
    assert [df.loc["cascade", "ss_psi"], df.loc["cascade", "ss_phi"]] == pytest.approx(
        e_ss, rel=0.02)
    for name in ("cascade-plus", "cascade-robust", "lqr", "pid"):  # integral action
        assert abs(df.loc[name, "ss_psi"]) < 0.05 * e_ss[0]
        assert abs(df.loc[name, "ss_phi"]) < 0.05 * e_ss[1]


@pytest.mark.slow
def test_monte_carlo_has_fifty_runs_and_its_envelope(executed) -> None:
    v, d = executed["values"], executed["dir"]
    arrays = np.load(d / "arrays.npz")
    band, after = v["mc_settings"]["band"], v["mc_settings"]["after"]
    cascade = pd.read_parquet(d / "mc.parquet")
    robust = pd.read_parquet(d / "mc_robust.parquet")
    assert len(cascade) == len(robust) == 50
    drawn = [n for n in PARAMETER_NAMES if n in cascade.columns] + ["x0_psi", "x0_phi"]
    assert len(drawn) > 40  # every physical parameter of Tables 1-5 is drawn
    pd.testing.assert_frame_equal(cascade[drawn], robust[drawn])  # the same 50 plants
    for label, table in (("mc", cascade), ("mc_robust", robust)):
        t, err = arrays[f"{label}_t"], arrays[f"{label}_errors"]
        assert err.shape == (50, len(t), 2)
        assert (table["status"] == 0).all()
        # the envelope keeps a subset of the controller samples the in-loop judgement
        # sees (t_k = k dt, k < n); its last row is the final state at t = duration
        judged = (t >= after) & (t < t[-1])
        late = np.nanmax(np.abs(err[:, judged, :]), axis=(1, 2)).astype(float)
        assert np.all(late <= table["e_max_after"].to_numpy() * (1 + 1e-6) + 1e-9)
        assert not np.any(table["in_band"].to_numpy() & (late >= band))
        assert v[f"{label}_summary_fraction"] == pytest.approx(table["in_band"].mean())
    err = arrays["mc_errors"]
    for a, axis in enumerate(("psi", "phi")):
        np.testing.assert_allclose(arrays[f"env_e_{axis}_median"],
                                   np.nanmedian(err[:, :, a], axis=0), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(arrays[f"env_e_{axis}_max"], np.nanmax(err[:, :, a], axis=0),
                                   rtol=1e-6, atol=1e-9)
    # README (1000 plants, 60 s): 0.5 % of the paper's cascade and 94.5 % of cascade-robust
    # stay in the band at +-10 %; on these 50 the robust law must do far better
    assert robust["in_band"].mean() >= cascade["in_band"].mean() + 0.5


def _finite_difference(x0: np.ndarray, u0: np.ndarray, params) -> tuple[np.ndarray, np.ndarray]:
    def f(x, u):
        return tr.dynamics(x, u, params)

    A, B = np.empty((6, 6)), np.empty((6, 2))
    for i in range(6):
        h = 1e-6 * max(1.0, abs(x0[i]))
        e = np.zeros(6)
        e[i] = h
        A[:, i] = (f(x0 + e, u0) - f(x0 - e, u0)) / (2 * h)
    for j in range(2):
        h = 1e-6
        e = np.zeros(2)
        e[j] = h
        B[:, j] = (f(x0, u0 + e) - f(x0, u0 - e)) / (2 * h)
    return A, B


@pytest.mark.slow
def test_linearization_and_lqr(executed) -> None:
    arrays = np.load(executed["dir"] / "arrays.npz")
    A, B, x0, u0 = arrays["A"], arrays["B"], arrays["x_trim"], arrays["u_trim"]
    assert x0[:4].tolist() == [0.4, 0.0, 0.0, 0.0]
    assert np.max(np.abs(tr.dynamics(x0, u0))) < 1e-9  # the trim is an equilibrium
    # Coulomb friction left out at rest (the notebook says so): difference the smooth model
    smooth = tr.Parameters.preset("paper", f_cpsi=0.0, f_cphi=0.0)
    A_fd, B_fd = _finite_difference(x0, u0, smooth)
    np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(A_fd)))
    np.testing.assert_allclose(B, B_fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(B_fd)))
    np.testing.assert_allclose(np.sort_complex(arrays["poles"]),
                               np.sort_complex(np.linalg.eigvals(A)), rtol=1e-9, atol=1e-12)
    assert np.all(np.linalg.eigvals(A).real < 0)
    Q, R = arrays["Q"], arrays["R"]
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    np.testing.assert_allclose(arrays["S"], P, rtol=1e-6)
    np.testing.assert_allclose(arrays["K"], np.linalg.solve(R, B.T @ P), rtol=1e-6, atol=1e-9)
    closed = np.sort_complex(np.linalg.eigvals(A - B @ arrays["K"]))
    np.testing.assert_allclose(np.sort_complex(arrays["closed_poles"]), closed, rtol=1e-6)
    assert np.all(closed.real < 0)
