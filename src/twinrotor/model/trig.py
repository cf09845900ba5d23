"""sin and cos of one angle, in straight-line code that LLVM can vectorize.

The model needs sin psi and cos psi at every evaluation of Eq. 45 and of the cascade's
Eqs. 59-61. numba turns ``math.sin`` into a call of the C library's ``sin``, and a loop
that calls a function is never vectorized (LLVM vectorizes such calls only through
Intel's SVML, which the PyPI builds of llvmlite do not carry). The batch runs several
closed loops side by side in SIMD lanes (``simulation.lanes``), so the model's angles go
through ``sin_cos`` instead: the same algorithm as the C library's (fdlibm / FreeBSD msun:
Cody-Waite reduction by pi/2 in three parts, then the minimax polynomials of
``__kernel_sin`` and ``__kernel_cos`` on [-pi/4, pi/4], with the quadrant chosen by
selects, not branches). The result is within 1 ulp of the exact value, and differs from
``math.sin`` / ``math.cos`` by at most 1 ulp (``tests/test_trig.py`` checks this against
the C library, and sin^2 + cos^2 = 1).

The reduction is exact for |x| < 2^20 pi/2 (about 1.6e6 rad); the model's pitch lives
between its stops (|psi| < 1.3 rad) and a state beyond 1e9 stops the run as diverged.
"""

from __future__ import annotations

import math

from twinrotor.model.jit import inline_kernel, leaf_kernel

# fdlibm e_rem_pio2.c: 2/pi, and pi/2 in three 33-bit parts with their tails
_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_2T = 2.02226624879595063154e-21
# k_sin.c and k_cos.c (FreeBSD msun): |error| < 2^-58.78 and 2^-58 on [-pi/4, pi/4]
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_NO_REDUCTION = 0.78  # |x| below pi/4: x is its own reduced argument (fn = 0, y1 = 0)


@leaf_kernel
def sin_cos(x: float) -> tuple[float, float]:
    """(sin x, cos x), each within 1 ulp, without a call or a branch (module docstring)."""
    fn = math.floor(x * _INV_PIO2 + 0.5)  # nearest multiple of pi/2
    t = x - fn * _PIO2_1  # exact for |fn| < 2^20
    w = fn * _PIO2_2
    r = t - w
    w = fn * _PIO2_2T - ((t - r) - w)
    y0 = r - w  # x - fn pi/2 to ~118 bits, as (y0, y1)
    y1 = (r - y0) - w
    ks, kc = _kernels(y0, y1)
    q = fn - 4.0 * math.floor(0.25 * fn)  # quadrant 0..3; selects, not short-circuits
    odd = abs(q - 2.0) == 1.0  # 1 or 3
    s = kc if odd else ks
    c = ks if odd else kc
    return (-s if q >= 2.0 else s), (-c if abs(q - 1.5) < 1.0 else c)  # cos < 0 in 1, 2


@leaf_kernel
def sin_cos_scalar(x: float) -> tuple[float, float]:
    """``sin_cos`` with a branch around the reduction where it is the identity (|x| <
    0.78 < pi/4: fn = 0, so y0 = x and y1 = 0): the same doubles, sooner, in scalar code
    (the pitch of the paper run stays below pi/4). Not for the batch's SIMD lanes, where
    the branch stops LLVM's vectorizer (1.4x the lanes' time, measured)."""
    if abs(x) < _NO_REDUCTION:
        return _kernels(x, 0.0)
    return sin_cos(x)


@inline_kernel
def _kernels(y0: float, y1: float) -> tuple[float, float]:
    """fdlibm's __kernel_sin and __kernel_cos of y0 + y1 (|y0| <= pi/4, y1 its tail)."""
    z = y0 * y0
    zz = z * z
    v = z * y0
    rs = _S2 + z * (_S3 + z * _S4) + z * zz * (_S5 + z * _S6)
    ks = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * _S1)
    rc = z * (_C1 + z * (_C2 + z * _C3)) + zz * zz * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    a = 1.0 - hz
    kc = a + (((1.0 - a) - hz) + (z * rc - y0 * y1))
    return ks, kc
