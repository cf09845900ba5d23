"""Shared fixtures: the paper scenario run once per session (60 s, the acceptance run)."""

from __future__ import annotations

import numpy as np
import pytest

import twinrotor as tr


@pytest.fixture(scope="session")
def paper_60s() -> tr.Result:
    return tr.simulate(duration=60.0)


@pytest.fixture(scope="session")
def paper_as_printed_60s() -> tr.Result:
    return tr.simulate(duration=60.0, preset="paper-as-printed")


def after(result: tr.Result, t0: float) -> np.ndarray:
    """Boolean mask of the samples at t >= t0."""
    return result.t >= t0
