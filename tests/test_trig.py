"""``model.trig.sin_cos``: the model's sin and cos, within 1 ulp of the C library's."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from twinrotor.model.trig import sin_cos, sin_cos_scalar


@njit(cache=True)
def _both(xs, s, c):
    for i in range(xs.size):
        s[i], c[i] = sin_cos(xs[i])


def _ulps(ours: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(ours - ref) / np.spacing(np.abs(ref))))


@pytest.mark.parametrize("half_width", [1.6, 10.0, 1e5])
def test_within_one_ulp_of_the_c_library(half_width):
    rng = np.random.default_rng(7)
    xs = rng.uniform(-half_width, half_width, 200_000)
    # near multiples of pi/2, where the reduction cancels most digits
    k = np.round(xs[:2000] / (math.pi / 2))
    xs[:2000] = k * (math.pi / 2) + rng.normal(0.0, 1e-9, 2000)
    s, c = np.empty_like(xs), np.empty_like(xs)
    _both(xs, s, c)
    ref_s = np.array([math.sin(x) for x in xs])
    ref_c = np.array([math.cos(x) for x in xs])
    assert _ulps(s, ref_s) <= 1.0
    assert _ulps(c, ref_c) <= 1.0
    # mostly the very same double: a 1-ulp difference is a tie broken the other way
    assert np.mean(s == ref_s) > 0.9 and np.mean(c == ref_c) > 0.9
    assert np.max(np.abs(s * s + c * c - 1.0)) < 4e-16


def test_exact_values_and_signed_zero():
    assert sin_cos(0.0) == (0.0, 1.0)
    s, c = sin_cos(-0.0)
    assert s == 0.0 and math.copysign(1.0, s) == -1.0 and c == 1.0
    for x in (math.pi / 6, math.pi / 4, 1.0, -1.25, 3.0, -100.0):
        s, c = sin_cos(x)
        assert s == pytest.approx(math.sin(x), rel=3e-16, abs=1e-300)
        assert c == pytest.approx(math.cos(x), rel=3e-16, abs=1e-300)


def test_every_quadrant_has_its_signs():
    for q in range(-8, 9):
        x = q * math.pi / 2 + 0.3
        s, c = sin_cos(x)
        assert (s > 0) == (math.sin(x) > 0) and (c > 0) == (math.cos(x) > 0), q


def test_below_pi_over_4_the_shortcut_equals_the_reduction_bit_for_bit(monkeypatch):
    """|x| < 0.78 skips the reduction (fn = 0 makes it x itself, tail 0): the compiled
    shortcut must give the doubles that the reduction gives (run here as Python, the
    shortcut switched off), signed zeros included."""
    from twinrotor.model import trig

    rng = np.random.default_rng(3)
    xs = np.concatenate([rng.uniform(-0.78, 0.78, 3000), [0.0, -0.0, 1e-300, -0.7799999]])
    s, c = np.empty_like(xs), np.empty_like(xs)
    _both(xs, s, c)
    monkeypatch.setattr(trig, "_NO_REDUCTION", -1.0)
    reduced = np.array([trig.sin_cos.py_func(x) for x in xs])
    np.testing.assert_array_equal(s, reduced[:, 0])
    np.testing.assert_array_equal(c, reduced[:, 1])
    assert math.copysign(1.0, s[-3]) == -1.0  # sin(-0.0) = -0.0


@njit(cache=True)
def _both_scalar(xs, s, c):
    for i in range(xs.size):
        s[i], c[i] = sin_cos_scalar(xs[i])


def test_the_scalar_version_gives_sin_cos_doubles_on_both_sides_of_its_threshold():
    """``sin_cos_scalar`` is ``sin_cos`` with a branch: the same doubles everywhere, also
    just above 0.78 where the reduction starts to matter (a threshold moved past pi/4
    would give the wrong quadrant there)."""
    rng = np.random.default_rng(11)
    xs = np.concatenate([rng.uniform(-1.6, 1.6, 20_000), rng.uniform(0.77, 0.8, 2000),
                         -rng.uniform(0.77, 0.8, 2000), [0.78, -0.78, math.pi / 4]])
    s, c = np.empty_like(xs), np.empty_like(xs)
    s_ref, c_ref = np.empty_like(xs), np.empty_like(xs)
    _both_scalar(xs, s, c)
    _both(xs, s_ref, c_ref)
    np.testing.assert_array_equal(s, s_ref)
    np.testing.assert_array_equal(c, c_ref)
