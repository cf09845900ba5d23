"""The paper's figures drawn in two processes are the figures drawn in one."""

from __future__ import annotations

import os
import sys

import matplotlib
import pytest

import twinrotor
from twinrotor import plotting

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux") or (os.cpu_count() or 1) < 2,
                                reason="the forked drawing needs Linux and two cores")


@pytest.fixture(scope="module")
def result():
    matplotlib.use("Agg")
    return twinrotor.simulate(duration=5.0)


def test_two_workers_write_the_same_files_in_the_same_order(tmp_path, result):
    one, two = tmp_path / "one", tmp_path / "two"
    one.mkdir()
    two.mkdir()
    serial = plotting.save_paper_figures(result, one, formats=("png", "pdf"))
    forked = plotting.save_paper_figures(result, two, formats=("png", "pdf"), workers=2)
    assert [p.name for p in forked] == [p.name for p in serial]
    assert len(serial) == 2 * len(plotting.PAPER_FIGURES)
    for a, b in zip(serial, forked, strict=True):
        if a.suffix == ".png":  # PDFs carry their creation date
            assert a.read_bytes() == b.read_bytes(), a.name
        assert b.stat().st_size > 1000


def test_an_error_in_the_other_process_is_raised(tmp_path, result, monkeypatch):
    def broken(result, ax=None):
        raise RuntimeError("figure 7 failed")

    # the second figure is one the forked process draws
    monkeypatch.setitem(plotting.PAPER_FIGURES, "fig07_e_q", broken)
    with pytest.raises(RuntimeError, match="figure 7 failed"):
        plotting.save_paper_figures(result, tmp_path, workers=2)
